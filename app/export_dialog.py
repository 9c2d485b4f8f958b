"""Export dialog: render the session's current result to an mp4 off the GUI thread.

The dialog snapshots the current :class:`~memorytalker.inference.InferenceResult` (with the
overrides in effect), the audio and the camera, then runs
:func:`memorytalker.export.export_video` in a worker thread with a
:class:`~memorytalker.progress.CallbackProgress`; the progress bar follows it and Cancel sets
its cancel event (the export then removes its partial output). A ``run.json`` sidecar is
written next to the video so the figure can be re-made.
"""

from __future__ import annotations

import logging
import os
import threading
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import QObject, Signal
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDialog, QDialogButtonBox, QFileDialog,
                               QFormLayout, QHBoxLayout, QLabel, QLineEdit, QProgressBar,
                               QPushButton, QSpinBox, QVBoxLayout, QWidget)

from memorytalker.errors import MemoryTalkerError

log = logging.getLogger(__name__)


class _Signals(QObject):
    progress = Signal(int, int, str)
    finished = Signal(object, str)   # (path or None, message)


class ExportDialog(QDialog):
    """Options + progress + cancel for one video export of ``session``'s current result."""

    def __init__(self, session: Any, parent: QWidget | None = None, *, folder: str = ".",
                 camera: str = "front") -> None:
        super().__init__(parent)
        self.setWindowTitle("Export video")
        self.session = session
        self.output_path: Path | None = None
        self.error: str | None = None
        self._thread: threading.Thread | None = None
        self._progress = None
        self._signals = _Signals()
        self._signals.progress.connect(self._on_progress)
        self._signals.finished.connect(self._on_finished)

        stem = Path(session.audio_path).stem if session.audio_path else "clip"
        form = QFormLayout()
        row = QHBoxLayout()
        self.path_edit = QLineEdit(str(Path(folder) / f"{stem}.mp4"), self)
        browse = QPushButton("...", self)
        browse.clicked.connect(self._browse)
        row.addWidget(self.path_edit, 1)
        row.addWidget(browse)
        form.addRow("output", row)
        self.width_spin = QSpinBox(self)
        self.width_spin.setRange(64, 3840)
        self.width_spin.setSingleStep(2)
        self.width_spin.setValue(720)
        self.height_spin = QSpinBox(self)
        self.height_spin.setRange(64, 2160)
        self.height_spin.setSingleStep(2)
        self.height_spin.setValue(640)
        size = QHBoxLayout()
        size.addWidget(self.width_spin)
        size.addWidget(QLabel("x"))
        size.addWidget(self.height_spin)
        form.addRow("size (px)", size)
        self.camera_combo = QComboBox(self)
        from memorytalker.render import CAMERA_PRESETS

        for name, preset in CAMERA_PRESETS.items():
            self.camera_combo.addItem(preset.title, name)
        i = self.camera_combo.findData(camera)
        self.camera_combo.setCurrentIndex(max(0, i))
        form.addRow("camera", self.camera_combo)
        self.strip_box = QCheckBox("key address + style strip under the face", self)
        form.addRow("internals", self.strip_box)
        self.disp_box = QCheckBox("colour by displacement", self)
        form.addRow("", self.disp_box)
        self.bar = QProgressBar(self)
        self.bar.setRange(0, 1)
        self.bar.setValue(0)
        self.status = QLabel("", self)
        self.buttons = QDialogButtonBox(self)
        self.export_btn = self.buttons.addButton("Export", QDialogButtonBox.ButtonRole.AcceptRole)
        self.cancel_btn = self.buttons.addButton(QDialogButtonBox.StandardButton.Cancel)
        self.export_btn.clicked.connect(self.start)
        self.cancel_btn.clicked.connect(self.cancel)
        lay = QVBoxLayout(self)
        lay.addLayout(form)
        lay.addWidget(self.bar)
        lay.addWidget(self.status)
        lay.addWidget(self.buttons)

    def _browse(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Export video", self.path_edit.text(),
                                              "Video (*.mp4 *.mov *.mkv)")
        if path:
            self.path_edit.setText(path)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Start the export in a worker thread (no-op while one runs)."""
        if self.running:
            return
        from memorytalker.progress import CallbackProgress

        s = self.session
        result, wav, engine = s.result, s.audio, s.engine
        if result is None or engine is None:
            self.status.setText("nothing to export")
            return
        out = Path(self.path_edit.text()).expanduser()
        tri = getattr(engine, "triangles", None)
        opts: dict[str, Any] = dict(width=self.width_spin.value(), height=self.height_spin.value(),
                                    camera=self.camera_combo.currentData(),
                                    internals_strip=self.strip_box.isChecked(),
                                    scalars=self.disp_box.isChecked())
        if opts["camera"] == "mouth":
            try:
                from memorytalker.face import load_face_asset

                asset = load_face_asset()
                if asset.neutral.shape == result.template.shape:
                    opts["mouth_center"] = np.asarray(result.template)[asset.lip_indices].mean(0)
            except Exception:  # noqa: BLE001
                pass
        # no X render window off the GUI thread: the export renders through EGL
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
        self._progress = CallbackProgress(self._signals.progress.emit, min_interval=0.1)
        progress = self._progress
        signals = self._signals
        audio_path = s.audio_path

        def work() -> None:
            from memorytalker import export

            try:
                if tri is None:
                    raise MemoryTalkerError("the checkpoint has no mesh triangles to render")
                path = export.export_video(result, out, np.asarray(tri), audio=wav,
                                           progress=progress, **opts)
                sidecar = path.with_suffix(".run.json")
                from memorytalker.audio import sha256_of_audio

                export.write_run_json(
                    sidecar, checkpoint_sha256=engine.checkpoint_sha256,
                    audio_sha256=sha256_of_audio(wav) if wav is not None else None,
                    overrides=result.overrides, fps=result.fps,
                    extra={"command": "studio export", "audio": str(audio_path),
                           "checkpoint": str(engine.checkpoint_path), "outputs": [str(path)],
                           **{k: v for k, v in opts.items() if k != "mouth_center"}})
                signals.finished.emit(path, f"wrote {path}")
            except MemoryTalkerError as err:
                signals.finished.emit(None, str(err))
            except Exception as err:  # noqa: BLE001 - shown, never crashes the app
                log.exception("export failed")
                signals.finished.emit(None, f"export failed: {type(err).__name__}: {err}")

        self.export_btn.setEnabled(False)
        self.status.setText("rendering...")
        self._thread = threading.Thread(target=work, name="studio-export", daemon=True)
        self._thread.start()

    def cancel(self) -> None:
        """Cancel a running export (its partial output is removed), or close the dialog."""
        if self.running and self._progress is not None:
            self._progress.cancel()
            self.status.setText("cancelling...")
        else:
            self.reject()

    def _on_progress(self, done: int, total: int, label: str) -> None:
        self.bar.setRange(0, max(1, total))
        self.bar.setValue(done)
        self.status.setText(f"{label}: {done}/{total}")

    def _on_finished(self, path, message: str) -> None:
        self.export_btn.setEnabled(True)
        self.status.setText(message)
        if path is not None:
            self.output_path = Path(path)
            log.info("%s", message)
            parent = self.parent()
            if parent is not None and hasattr(parent, "statusBar"):
                parent.statusBar().showMessage(message, 10000)
            self.accept()
        else:
            self.error = message
            log.warning("export: %s", message)

    def reject(self) -> None:
        if self.running and self._progress is not None:
            self._progress.cancel()
            self._thread.join(10.0)
        super().reject()
