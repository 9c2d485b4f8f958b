"""Skip a widget's per-frame updates while nothing of it would be seen, and catch up after.

While the comparison window (or another of the studio's tool windows) plays on top of the main
window, the main window's 3D view and time panels would otherwise redraw every frame behind it
(the 3D view ~6 ms, the pyqtgraph panels ~3 ms per frame, on a 33 ms budget). Each such widget
owns a :class:`FrameGate` and asks it :meth:`FrameGate.skip` at the top of its frame handler; the
gate calls the widget's catch-up function once the widget can be seen again, so it then shows
the session's current frame.
"""

from __future__ import annotations

from collections.abc import Callable

from PySide6.QtCore import QEvent, QObject, QPoint, QRect, QTimer
from PySide6.QtWidgets import QApplication, QWidget

UNCOVER_CHECK_MS = 200       # how often a skipped widget looks whether it shows again


def covered_by_tool_window(widget: QWidget) -> bool:
    """True when the active window is one of ``widget``'s window's own tool windows (the
    comparison, the speaker map: top-level children, which a window manager keeps above their
    parent) and covers the whole of ``widget``, so nothing of a new frame would be seen."""
    me = widget.window()
    tool = QApplication.activeWindow()
    owner = tool.parentWidget() if tool is not None else None
    if me is widget or tool is None or tool is me or owner is None or owner.window() is not me:
        return False
    return tool.frameGeometry().contains(QRect(widget.mapToGlobal(QPoint(0, 0)), widget.size()))


class FrameGate(QObject):
    """Whether ``widget``'s per-frame update can be skipped, and the catch-up after a skip.

    Usage, first thing in the widget's frame handler: ``if self.gate.skip(): return``.
    A skip while a tool window covers the widget is caught up when it no longer does (checked
    :data:`UNCOVER_CHECK_MS` apart: the tool window moved, closed, or the widget's window became
    active) or when the widget is shown again after being hidden; with ``when_hidden`` the
    updates are also skipped while the widget is not visible (a dock tabbed behind another),
    caught up when it is shown.

    Args:
        widget: the widget whose frame updates are gated.
        catch_up: called with no arguments to show the current frame after skips.
        when_hidden: also skip while ``widget`` is not visible.
    Attributes:
        stale: a frame was skipped and not yet caught up.
        skipped: count of skipped frame updates (benchmarks, tests).
    """

    def __init__(self, widget: QWidget, catch_up: Callable[[], None], *,
                 when_hidden: bool = False) -> None:
        super().__init__(widget)
        self.widget = widget
        self._catch_up = catch_up
        self.when_hidden = when_hidden
        self.stale = False
        self.skipped = 0
        self._timer = QTimer(self, interval=UNCOVER_CHECK_MS)
        self._timer.timeout.connect(self._check)
        widget.installEventFilter(self)      # a skip caught up when the widget is shown

    def skip(self) -> bool:
        """True (and remembered, for the catch-up) when this frame need not be drawn now."""
        if self.when_hidden and not self.widget.isVisible():
            self._skipped()                  # caught up by the Show event
            return True
        if self._unseen():
            self._skipped()
            self._timer.start()
            return True
        if self.stale:
            self.cancel()                    # the caller draws the current frame now
        return False

    def cancel(self) -> None:
        """Forget a pending catch-up (the widget drew by other means, or is closing)."""
        self.stale = False
        self._timer.stop()

    def _unseen(self) -> bool:
        """Covered by a tool window, or (``when_hidden``) nothing of it inside its window (a
        dock's tab behind another, which Qt may keep "visible" off the window's area)."""
        return (covered_by_tool_window(self.widget)
                or (self.when_hidden and self.widget.visibleRegion().isEmpty()))

    def _skipped(self) -> None:
        self.stale = True
        self.skipped += 1

    def _check(self) -> None:
        if not self.stale or not self.widget.isVisible():
            self._timer.stop()               # hidden: a show (when_hidden) or the next frame draws
        elif not self._unseen():
            self._release()

    def _release(self) -> None:
        self.cancel()
        self._catch_up()

    def eventFilter(self, obj, ev) -> bool:  # noqa: N802
        if obj is self.widget and ev.type() == QEvent.Type.Show and self.stale:
            self._release()
        return False


def gate_frames(widget: QWidget, session, show: Callable[[int], None], *,
                when_hidden: bool = False) -> Callable[[int], None]:
    """The handler to subscribe to ``session``'s "frame" events in place of ``show(frame)``:
    it skips ``show`` while ``widget`` cannot be seen (see :class:`FrameGate`, kept as
    ``widget.frame_gate``) and then calls ``show(session.frame)`` once it can."""
    gate = FrameGate(widget, lambda: show(int(session.frame)), when_hidden=when_hidden)
    widget.frame_gate = gate  # type: ignore[attr-defined]  # kept on the widget (its documented place)

    def on_frame(frame: int) -> None:
        if not gate.skip():
            show(frame)

    return on_frame
