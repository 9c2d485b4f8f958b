"""A text read-out that changes every frame without re-laying out its window.

``QLabel.setText`` calls ``updateGeometry()``, and unless the label's size is fixed Qt then
posts a layout request up to the top-level window: with the main window's docks that relayout
cost ~1-2 ms per frame of playback (``bench/gui.py``; ``QLayout::activate`` in a profile).
:class:`FrameReadout` keeps its size hint fixed (from a sample of the widest text it is meant
to show), so :meth:`FrameReadout.setText` only repaints it; longer text is elided (one line)
or wrapped within its lines.
"""

from __future__ import annotations

from PySide6.QtCore import QEvent, QRect, QSize, Qt
from PySide6.QtGui import QPainter, QPalette
from PySide6.QtWidgets import QSizePolicy, QWidget

__all__ = ["FrameReadout"]


class FrameReadout(QWidget):
    """A label for per-frame text (the transport's time, a pane's error read-out, ...).

    Args:
        sample: text as wide as the widest expected line (sets the size hint).
        parent: the Qt parent.
        lines: the lines it is tall; text that does not fit is word-wrapped within them
            (``lines > 1``) or elided at the right (one line).
    Methods ``text()`` / ``setText(str)`` as for a ``QLabel``; fonts, style sheets, colours
    and tooltips apply as to any widget.
    """

    def __init__(self, sample: str, parent: QWidget | None = None, *, lines: int = 1) -> None:
        super().__init__(parent)
        self._text = ""
        self._sample = sample
        self._lines = max(1, int(lines))
        self.setSizePolicy(QSizePolicy.Policy.Preferred, QSizePolicy.Policy.Fixed)

    def text(self) -> str:
        return self._text

    def setText(self, text: str) -> None:  # noqa: N802 - the QLabel name
        text = str(text)
        if text != self._text:
            self._text = text
            self.update()                 # a repaint; the size hint does not depend on it

    def sizeHint(self) -> QSize:  # noqa: N802
        fm = self.fontMetrics()
        return QSize(fm.horizontalAdvance(self._sample) + 6, fm.lineSpacing() * self._lines + 4)

    def minimumSizeHint(self) -> QSize:  # noqa: N802
        fm = self.fontMetrics()
        return QSize(fm.horizontalAdvance("0" * 8), self.sizeHint().height())

    def changeEvent(self, ev) -> None:  # noqa: N802
        if ev.type() in (QEvent.Type.FontChange, QEvent.Type.StyleChange):
            self.updateGeometry()         # a new font: a new size hint (not per frame)
        super().changeEvent(ev)

    def paintEvent(self, ev) -> None:  # noqa: N802
        p = QPainter(self)
        p.setPen(self.palette().color(QPalette.ColorRole.WindowText))
        r = self.contentsRect().adjusted(3, 2, -3, -2)
        if self._lines == 1:
            text = self.fontMetrics().elidedText(self._text, Qt.TextElideMode.ElideRight, r.width())
            p.drawText(r, int(Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignVCenter), text)
        else:
            p.drawText(QRect(r), int(Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignVCenter
                                     | Qt.TextFlag.TextWordWrap), self._text)
        p.end()
