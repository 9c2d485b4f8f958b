"""The transport bar under the 3D view: buttons bound to the window's playback actions, the
scrub slider (frames), the time / frame read-out, playback speed and the A/V offset (ms)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from PySide6.QtCore import Qt
from PySide6.QtGui import QFont, QResizeEvent
from PySide6.QtWidgets import QComboBox, QHBoxLayout, QLabel, QSlider, QSpinBox, QToolButton, QVBoxLayout, QWidget

from memorytalker.studio.transport import AV_OFFSET_LIMIT_MS, SPEEDS
from memorytalker.utils.timeline import frame_text
from memorytalker_studio.help import help_button, install_help
from memorytalker_studio.panels.base import SessionWidget, keyboard_reachable
from memorytalker_studio.readout import FrameReadout

if TYPE_CHECKING:
    from memorytalker.studio.session import Session
    from memorytalker_studio.actions import ActionRegistry


class TransportBar(SessionWidget):
    """Buttons (bound to the window's actions), scrub slider, time/frame readout, speed,
    A/V offset. Too narrow for a usable slider in the row (a 1024 px screen, 200 %
    scaling), the slider gets a row of its own above the buttons."""

    SLIDER_MIN = 160
    """Pixels below which the slider moves to its own row."""

    session: Session

    def __init__(self, session: Session, actions: ActionRegistry, parent: QWidget | None = None) -> None:
        super().__init__(session, parent)
        rows = QVBoxLayout(self)
        rows.setContentsMargins(6, 2, 6, 2)
        rows.setSpacing(0)
        self._slider_row = QHBoxLayout()
        rows.addLayout(self._slider_row)
        row = QHBoxLayout()
        rows.addLayout(row)
        self._row = row
        for aid in ("transport.home", "transport.back", "transport.play", "transport.stop",
                    "transport.forward", "transport.end", "transport.loop", "transport.every_frame"):
            b = QToolButton(self)
            b.setDefaultAction(actions[aid])
            keyboard_reachable(b, actions[aid].text())
            b.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextOnly)
            row.addWidget(b)
        self.slider = QSlider(Qt.Orientation.Horizontal, self)
        keyboard_reachable(self.slider, "playhead (frame)")
        self.slider.setRange(0, 0)
        self.slider.valueChanged.connect(self._slider_moved)
        row.addWidget(self.slider, 1)
        self.readout = FrameReadout(" 000.000 / 000.00 s   frame 00000 / 00000 ", self)
        self.readout.setText("--")
        self.readout.setFont(QFont("DejaVu Sans Mono", 9))
        self.readout.setToolTip("time / clip length, frame index / frame count "
                                "(frames are numbered from 0)")
        row.addWidget(self.readout)
        row.addWidget(QLabel("speed", self))
        self.speed = QComboBox(self)
        keyboard_reachable(self.speed, "playback speed")
        for s in SPEEDS:
            self.speed.addItem(f"{s:g}x" + ("" if s == 1.0 else " (silent)"), s)
        self.speed.setCurrentIndex(SPEEDS.index(1.0))
        self.speed.setToolTip("playback speed; audio plays only at 1x, other speeds step silently")
        self.speed.currentIndexChanged.connect(lambda i: session.set_speed(self.speed.itemData(i)))
        row.addWidget(self.speed)
        row.addWidget(QLabel("A/V offset", self))
        self.offset = QSpinBox(self)
        self.offset.setRange(-int(AV_OFFSET_LIMIT_MS), int(AV_OFFSET_LIMIT_MS))
        self.offset.setSingleStep(10)
        self.offset.setSuffix(" ms")
        self.offset.setToolTip("positive: the face lags the audio")
        self.offset.setAccessibleName("A/V offset (ms)")
        self.offset.valueChanged.connect(lambda v: session.set_av_offset(v))
        row.addWidget(self.offset)
        row.addWidget(help_button("transport", self))
        install_help(self, "transport")
        self.on("result", lambda r: self._on_result())
        self.on_frame(self._on_frame)
        self.on("speed", self._on_speed)
        self.on("offset", lambda ms: self._set_quiet(self.offset, int(round(ms))))
        self._on_result()

    @property
    def slider_own_row(self) -> bool:
        """True while the slider has a row of its own (the bar is narrow)."""
        return self._slider_row.indexOf(self.slider) >= 0

    def resizeEvent(self, ev: QResizeEvent) -> None:  # noqa: N802
        super().resizeEvent(ev)
        # the row's minimum without the slider, + the slider's room
        others = sum(w.sizeHint().width() + self._row.spacing() for w in self._row_widgets()
                     if w is not self.slider)
        narrow = self.width() - 12 < others + self.SLIDER_MIN
        if narrow != self.slider_own_row:
            (self._row if narrow else self._slider_row).removeWidget(self.slider)
            if narrow:
                self._slider_row.addWidget(self.slider)
            else:
                self._row.insertWidget(8, self.slider, 1)

    def _row_widgets(self) -> list[QWidget]:
        """The widgets in the button row, in order."""
        items = (self._row.itemAt(i) for i in range(self._row.count()))
        return [w for item in items if item is not None and (w := item.widget()) is not None]

    @staticmethod
    def _set_quiet(w: QSlider | QSpinBox, value: int) -> None:
        w.blockSignals(True)
        w.setValue(value)
        w.blockSignals(False)

    def _on_speed(self, speed: float) -> None:
        i = self.speed.findData(speed)
        if i >= 0:
            self.speed.blockSignals(True)
            self.speed.setCurrentIndex(i)
            self.speed.blockSignals(False)

    def _slider_moved(self, v: int) -> None:
        if v != self.session.frame:
            self.session.seek(v)

    def _on_result(self) -> None:
        n = self.session.n_frames
        self.slider.blockSignals(True)
        self.slider.setRange(0, max(0, n - 1))
        self.slider.setPageStep(max(1, int(self.session.fps)))
        self.slider.blockSignals(False)
        self._on_frame(self.session.frame)

    def _on_frame(self, frame: int) -> None:
        s = self.session
        self._set_quiet(self.slider, frame)
        n = s.n_frames
        if n == 0:
            self.readout.setText("no clip")
            return
        self.readout.setText(f"{frame / s.fps:7.3f} / {n / s.fps:.2f} s   {frame_text(frame, n)}")
