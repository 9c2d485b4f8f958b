"""Help > Checkpoint Info: what the loaded model is and whether its motion is plausible.

The facts come from :meth:`memorytalker.model.inference.Engine.describe` (variant, stage,
epochs, validation LVE, training data, ...); the motion check from
:func:`memorytalker.model.inference.implausible_motion` on the current clip.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from PySide6.QtWidgets import QDialog, QDialogButtonBox, QLabel, QTableWidget, QTableWidgetItem, QVBoxLayout

from memorytalker.model.inference import PLAUSIBLE_MOTION_MM, PLAUSIBLE_SKULL_MM, max_displacement_mm

if TYPE_CHECKING:
    from memorytalker.studio.session import Session


class CheckpointInfoDialog(QDialog):
    """A table of the checkpoint's facts and a line about this clip's motion.

    Attributes:
        rows: the ``(fact, value)`` rows shown; motion: the motion line's text.
    """

    def __init__(self, session: Session, parent: Any = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("Checkpoint info")
        engine = session.engine
        if engine is None:                   # the window opens it with a checkpoint loaded
            raise ValueError("the checkpoint info needs a loaded checkpoint")
        self.rows = engine.describe()
        lay = QVBoxLayout(self)
        table = QTableWidget(len(self.rows), 2, self)
        table.setHorizontalHeaderLabels(["fact", "value"])
        for i, (k, v) in enumerate(self.rows):
            table.setItem(i, 0, QTableWidgetItem(k))
            table.setItem(i, 1, QTableWidgetItem(v))
        table.verticalHeader().setVisible(False)
        table.resizeColumnsToContents()
        table.horizontalHeader().setStretchLastSection(True)
        lay.addWidget(table, 1)
        r = session.result
        if r is None:
            self.motion = "no clip decoded yet: open an audio clip to check the motion"
        else:
            frame = min(session.frame, r.n_frames - 1)
            top = max_displacement_mm(r.vertices, r.template, at_frame=frame)
            verdict = session.motion_warning or (
                f"plausible: under {PLAUSIBLE_MOTION_MM:.0f} mm, and the forehead and the back "
                f"of the head within {PLAUSIBLE_SKULL_MM:.0f} mm")
            self.motion = (f"this clip (the frames around the playhead): vertices move up to "
                           f"{top:.1f} mm from the neutral face; {verdict}")
        self.motion_label = QLabel(self.motion, self)
        self.motion_label.setWordWrap(True)
        if session.motion_warning:
            self.motion_label.setStyleSheet("color: #b00000; font-weight: bold;")
        lay.addWidget(self.motion_label)
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Close, self)
        buttons.rejected.connect(self.reject)
        lay.addWidget(buttons)
        self.resize(720, 460)
