"""Export dialog: one clip (video, ARKit curves, glTF) or several side by side, off the GUI thread.

:class:`ExportDialog` serves both the main window's "Export" (Ctrl+E; the session's current
result, with the overrides in effect) and the comparison window's "Export comparison" (the
panes side by side). It takes the items to render as ``(name, InferenceResult)`` pairs, read
when the export starts, and runs the export in a worker thread: a video through
:func:`memorytalker.media.export.export_video` with a
:class:`~memorytalker.utils.progress.CallbackProgress` (the progress bar follows it and Cancel
sets its cancel event; the export then removes its partial output); for one clip also the
ARKit curves (:func:`memorytalker.media.arkit.export_arkit`: Live Link Face CSV or JSON) or a
glTF binary (:func:`memorytalker.media.gltf.export_glb`, audio as a wav beside it), the same
functions ``memorytalker export --arkit / -o OUT.glb`` calls. A single-clip export also writes
a ``run.json`` sidecar (with the fit errors) so the figure can be re-made.
"""

from __future__ import annotations

import logging
import os
import threading
from pathlib import Path
from typing import Any, Callable, Sequence, Union

import numpy as np
from PySide6.QtCore import QObject, QTimer, Signal
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDialog, QDialogButtonBox, QDoubleSpinBox,
                               QFileDialog, QFormLayout, QHBoxLayout, QLabel, QLineEdit,
                               QProgressBar, QPushButton, QSpinBox, QVBoxLayout, QWidget)

from app.file_types import VIDEO_FILTER
from memorytalker.errors import MemoryTalkerError

log = logging.getLogger(__name__)

ExportItem = tuple[str, Any]
"""``(name, result)``: the pane label and an InferenceResult (or any result with
``vertices`` (T, V, 3) m, ``template`` (V, 3) m and ``fps``)."""
ExportItems = Union[Sequence[ExportItem], Callable[[], Sequence[ExportItem]]]

#: Single-clip formats: (key, title, suffix).
FORMATS = (("video", "Video (mp4, with sound)", ".mp4"),
           ("arkit_csv", "ARKit curves: Live Link Face CSV", ".csv"),
           ("arkit_json", "ARKit curves: JSON with the fit error", ".json"),
           ("glb", "glTF 2.0 binary (.glb + .wav)", ".glb"))


class _Signals(QObject):
    progress = Signal(int, int, str)
    finished = Signal(object, str)   # (path or None, message)


class ExportDialog(QDialog):
    """Options + progress + cancel for one video export.

    Args:
        session: the main Session: its ``audio`` ((N,) float32, 16 kHz) becomes the sound
            track, its ``engine`` gives the mesh triangles (unless ``triangles`` is given) and
            the checkpoint named in the ``run.json`` sidecar.
        parent: the parent widget (its status bar, if any, shows the result).
        items: the clips to render, ``[(name, result), ...]`` in pane order, or a callable
            returning them when the export starts. ``None``: the session's current result,
            named after its audio file.
        folder: the default output folder.
        file_name: the default output file name (``<audio stem>.mp4`` if ``None``).
        camera: the initial camera preset name (see ``memorytalker.media.render.CAMERA_PRESETS``).
        pane_size: the initial ``(width, height)`` of a pane in pixels.
        side_by_side: several panes with their names drawn above them (size limited to
            1920 x 1080 per pane, no internals options, no sidecar); ``None``: true when
            ``items`` is a list of more than one item.
        triangles: a callable returning the (F, 3) triangles to render with (default: the
            session engine's).
        title: the window title.
        pending: a callable, True while ``items`` are being recomputed (comparison panes
            following a new clip): the export waits, as it does for the session's decode.
    """

    def __init__(self, session: Any, parent: QWidget | None = None, *,
                 items: ExportItems | None = None, folder: str = ".",
                 file_name: str | None = None, camera: str = "front",
                 pane_size: tuple[int, int] = (720, 640), side_by_side: bool | None = None,
                 triangles: Callable[[], np.ndarray | None] | None = None,
                 title: str = "Export video", pending: Callable[[], bool] | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle(title)
        self.session = session
        self.items = items
        self.side_by_side = (side_by_side if side_by_side is not None
                             else not callable(items) and items is not None and len(items) > 1)
        self._triangles = triangles
        self._title = title
        self._tag = "comparison export" if self.side_by_side else "export"
        self.output_path: Path | None = None
        self.error: str | None = None
        self._thread: threading.Thread | None = None
        self._progress = None
        self._waiting = False                 # start() waits for a pending decode
        self.pending = pending
        self._signals = _Signals()
        self._signals.progress.connect(self._on_progress)
        self._signals.finished.connect(self._on_finished)

        if file_name is None:
            audio_path = getattr(session, "audio_path", None)
            file_name = f"{Path(audio_path).stem if audio_path else 'clip'}.mp4"
        max_w, max_h = (1920, 1080) if self.side_by_side else (3840, 2160)
        form = QFormLayout()
        self.format_combo: QComboBox | None = None
        if not self.side_by_side:
            self.format_combo = QComboBox(self)
            for key, title, _ in FORMATS:
                self.format_combo.addItem(title, key)
            self.format_combo.currentIndexChanged.connect(self._format_changed)
            form.addRow("format", self.format_combo)
        row = QHBoxLayout()
        self.path_edit = QLineEdit(str(Path(folder) / file_name), self)
        browse = QPushButton("...", self)
        browse.clicked.connect(self._browse)
        row.addWidget(self.path_edit, 1)
        row.addWidget(browse)
        form.addRow("output", row)
        self.width_spin = self._size_spin(max_w, pane_size[0])
        self.height_spin = self._size_spin(max_h, pane_size[1])
        size = QHBoxLayout()
        size.addWidget(self.width_spin)
        size.addWidget(QLabel("x"))
        size.addWidget(self.height_spin)
        form.addRow("pane size (px)" if self.side_by_side else "size (px)", size)
        self.camera_combo = QComboBox(self)
        from memorytalker.media.render import CAMERA_PRESETS

        for name, preset in CAMERA_PRESETS.items():
            self.camera_combo.addItem(preset.title, name)
        self.camera_combo.setCurrentIndex(max(0, self.camera_combo.findData(camera)))
        form.addRow("camera", self.camera_combo)
        self.strip_box: QCheckBox | None = None
        self.disp_box: QCheckBox | None = None
        if not self.side_by_side:
            self.strip_box = QCheckBox("key address + style strip under the face", self)
            form.addRow("internals", self.strip_box)
            self.disp_box = QCheckBox("colour by displacement", self)
            form.addRow("", self.disp_box)
            self.smooth_spin = QDoubleSpinBox(self)
            self.smooth_spin.setRange(0.0, 10.0)
            self.smooth_spin.setDecimals(3)
            self.smooth_spin.setSingleStep(0.01)
            self.smooth_spin.setToolTip("temporal smoothness of the ARKit solve (0: each frame exact)")
            form.addRow("ARKit smoothness", self.smooth_spin)
            self.basis_combo = QComboBox(self)
            for key, title in (("auto", "ARKit shapes when the mesh has them, else PCA"),
                               ("arkit", "the 52 ARKit shapes"), ("pca", "a per-clip PCA basis")):
                self.basis_combo.addItem(title, key)
            form.addRow("glTF morph targets", self.basis_combo)
            self._format_changed()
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

    @property
    def format(self) -> str:
        """The chosen format key (``FORMATS``); a side-by-side export is always video."""
        return "video" if self.format_combo is None else str(self.format_combo.currentData())

    def set_format(self, key: str) -> None:
        self.format_combo.setCurrentIndex(self.format_combo.findData(key))

    def _format_changed(self, _index: int = 0) -> None:
        fmt = self.format
        suffix = {k: sfx for k, _, sfx in FORMATS}[fmt]
        path = Path(self.path_edit.text())
        self.path_edit.setText(str(path.with_suffix(suffix)))
        video = fmt == "video"
        for w in (self.width_spin, self.height_spin, self.camera_combo, self.strip_box, self.disp_box):
            w.setEnabled(video)
        self.smooth_spin.setEnabled(fmt != "video")
        self.basis_combo.setEnabled(fmt == "glb")

    def _size_spin(self, maximum: int, value: int) -> QSpinBox:
        spin = QSpinBox(self)
        spin.setRange(64, maximum)
        spin.setSingleStep(2)
        spin.setValue(value)
        return spin

    def _browse(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, self._title, self.path_edit.text(),
                                              {"video": VIDEO_FILTER, "arkit_csv": "CSV (*.csv)",
                                               "arkit_json": "JSON (*.json)",
                                               "glb": "glTF binary (*.glb)"}[self.format])
        if path:
            self.path_edit.setText(path)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def target(self) -> str:
        """The output path as typed."""
        return self.path_edit.text()

    def cancel_and_wait(self, timeout_s: float = 30.0) -> None:
        """Cancel a running export and wait until it has removed its partial output."""
        if self.running and self._progress is not None:
            self._progress.cancel()
            self._thread.join(timeout_s)

    def _current_items(self) -> list[ExportItem]:
        if self.items is None:
            s = self.session
            stem = Path(s.audio_path).stem if s.audio_path else "clip"
            return [] if s.result is None else [(stem, s.result)]
        return list(self.items() if callable(self.items) else self.items)

    def _options(self) -> dict[str, Any]:
        """Keyword options for ``export_video`` from the widgets."""
        opts: dict[str, Any] = dict(width=self.width_spin.value(), height=self.height_spin.value(),
                                    camera=self.camera_combo.currentData())
        if self.side_by_side:
            return opts
        opts.update(internals_strip=self.strip_box.isChecked(), scalars=self.disp_box.isChecked())
        return opts

    def start(self) -> None:
        """Start the export in a worker thread (no-op while one runs). The output path is
        checked first; while the session still decodes a style change (or comparison panes
        are being updated) the export waits for it, so it renders what the user set."""
        if self.running or self._waiting:
            return
        from memorytalker.utils.files import check_output_path
        from memorytalker.utils.progress import CallbackProgress

        s = self.session
        try:
            check_output_path(self.path_edit.text())
        except MemoryTalkerError as err:
            self._refuse(str(err))
            return
        if self._pending():
            self._waiting = True
            self.export_btn.setEnabled(False)
            self.status.setText("waiting for the pending decode to finish...")
            QTimer.singleShot(50, self._start_when_ready)
            return
        engine = getattr(s, "engine", None)
        items = self._current_items()
        if not items or (self._triangles is None and engine is None):
            self.status.setText("nothing to export")
            return
        names = [name for name, _ in items]
        results = [result for _, result in items]
        if self._triangles is not None:
            tri = self._triangles()
        else:
            tri = getattr(engine, "triangles", None)
        out = Path(self.path_edit.text()).expanduser()
        fmt = self.format
        opts = self._options() if fmt == "video" else {}
        if self.side_by_side:
            opts["labels"] = names
        smoothness = 0.0 if self.side_by_side else float(self.smooth_spin.value())
        basis = "auto" if self.side_by_side else str(self.basis_combo.currentData())
        payload: Any = results if self.side_by_side else results[0]
        wav = getattr(s, "audio", None)
        audio_path = getattr(s, "audio_path", None)
        template_path = getattr(s, "template_path", None)
        run_json = not self.side_by_side
        # no X render window off the GUI thread: the export renders through EGL
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
        self._progress = CallbackProgress(self._signals.progress.emit, min_interval=0.1)
        progress, signals, tag = self._progress, self._signals, self._tag

        def work() -> None:
            from memorytalker.media import export

            try:
                note = ""
                if fmt in ("arkit_csv", "arkit_json"):
                    from memorytalker.media.arkit import export_arkit

                    fit = export_arkit(payload, out, smoothness=smoothness)
                    path, note = out, fit.summary()
                    opts.update(arkit=fit.report())
                elif tri is None:
                    raise MemoryTalkerError("the checkpoint has no mesh triangles to render")
                elif fmt == "glb":
                    from memorytalker.media.gltf import export_glb

                    report = export_glb(payload, out, np.asarray(tri), audio=wav, basis=basis,
                                        smoothness=smoothness)
                    path, note = report.path, report.summary()
                    opts.update(glb={"basis": report.kind, "targets": report.n_targets,
                                     "error_mm": dict(report.error_mm)})
                else:
                    path = export.export_video(payload, out, np.asarray(tri), audio=wav,
                                               progress=progress, **opts)
                if run_json:
                    first = results[0]
                    export.write_run_json(path.with_suffix(".run.json"), **export.run_record(
                        engine=engine, audio_paths=[audio_path], overrides=first.overrides,
                        fps=first.fps, command="studio export", outputs=[path],
                        template_path=template_path, **opts))
                signals.finished.emit(path, f"wrote {path}" + (f" ({note})" if note else ""))
            except MemoryTalkerError as err:
                signals.finished.emit(None, str(err))
            except Exception as err:  # noqa: BLE001 - shown, never crashes the app
                log.exception("%s failed", tag)
                signals.finished.emit(None, f"export failed: {type(err).__name__}: {err}")

        log.info("exporting %d clip(s) (%s) to %s, audio of %s", len(results), ", ".join(names),
                 out, audio_path)
        self.export_btn.setEnabled(False)
        self.status.setText("rendering...")
        self._thread = threading.Thread(
            target=work, name="compare-export" if self.side_by_side else "studio-export",
            daemon=True)
        self._thread.start()

    def _pending(self) -> bool:
        """A decode (or, for a comparison, a pane update) that the export must wait for."""
        if getattr(self.session, "decode_pending", False):
            return True
        return bool(self.pending and self.pending())

    def _start_when_ready(self) -> None:
        if not self._waiting:
            return                          # cancelled meanwhile
        if self._pending():
            QTimer.singleShot(50, self._start_when_ready)
            return
        self._waiting = False
        self.export_btn.setEnabled(True)
        self.start()

    def _refuse(self, message: str) -> None:
        self.error = message
        self.status.setText(f"error: {message}")
        log.warning("%s: %s", self._tag, message)

    def cancel(self) -> None:
        """Cancel a running export (its partial output is removed), or close the dialog."""
        if self._waiting:
            self._waiting = False
            self.export_btn.setEnabled(True)
            self.status.setText("cancelled")
            return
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
        if self._thread is not None:     # the worker's last statement emitted this: done
            self._thread.join(5.0)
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
            log.warning("%s: %s", self._tag, message)

    def reject(self) -> None:
        self._waiting = False
        self.cancel_and_wait()
        super().reject()
