"""The bases of the studio's panels: :class:`SessionWidget` (follows a session's events and
lets go of them on ``detach``) and :class:`Panel` (a session widget with plots: the hover
read-out signal, the slot names); :func:`keyboard_reachable` for their controls."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget

from memorytalker_studio.covered import gate_frames
from memorytalker_studio.plotkit import unsubscribe_all

if TYPE_CHECKING:
    from memorytalker.studio.compare import ComparisonPane
    from memorytalker.studio.session import Session


def keyboard_reachable(widget: QWidget, name: str) -> None:
    """Tab reaches ``widget`` (a click does not move the focus there, so the studio's
    shortcuts keep working after a click) and screen readers call it ``name``."""
    widget.setFocusPolicy(Qt.FocusPolicy.TabFocus)
    widget.setAccessibleName(name)


class SessionWidget(QWidget):
    """Base: subscribes to session events (:meth:`on`, :meth:`on_frame`) and unsubscribes on
    :meth:`detach`."""

    def __init__(self, session: Session | ComparisonPane, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.session = session
        self._unsub: list[Callable[[], None]] = []

    def on(self, event: str, fn: Callable[[Any], None]) -> None:
        self._unsub.append(self.session.subscribe(event, fn))

    def on_frame(self, show: Callable[[int], None], *, when_hidden: bool = False) -> None:
        """Call ``show(frame)`` on the session's frame events, skipped while this panel cannot
        be seen and caught up after (:func:`memorytalker_studio.covered.gate_frames`)."""
        self.on("frame", gate_frames(self, self.session, show, when_hidden=when_hidden))

    def detach(self) -> None:
        unsubscribe_all(self._unsub)


class Panel(SessionWidget):
    """Base of the panels with plots: a :class:`SessionWidget` with a hover read-out.

    Signals:
        readout(str): the hover read-out line ("" when the mouse leaves a plot).
    """

    readout = Signal(str)

    def __init__(self, session: Session | ComparisonPane, parent: QWidget | None = None) -> None:
        super().__init__(session, parent)
        self.readout_label: QLabel | None = None

    def _own_readout(self, layout: QVBoxLayout) -> None:
        """Show the read-out in a line of this panel (outside a dock with a title bar)."""
        label = QLabel(" ", self)
        label.setStyleSheet("color: #444; font-size: 11px;")
        layout.addWidget(label)
        self.readout.connect(lambda t: label.setText(t or " "))
        self.readout_label = label

    def slot_labels(self, n: int) -> list[str]:
        e = getattr(self.session, "engine", None)
        labels = list(getattr(e, "slot_labels", []) or [])
        return labels if len(labels) == n else [str(i) for i in range(n)]
