"""Export dialog: write the clip as the studio shows it, in every format the CLI writes.

:class:`ExportDialog` serves both the main window's "Export" (Ctrl+E; the session's current
result, with the overrides and template in effect) and the comparison window's "Export
comparison" (the panes side by side). Its options form one
:class:`memorytalker.media.export.ExportPlan` (mp4 with sound, PNG frames, FaceFormer .npy,
per-frame OBJ/PLY, internals .npz, ARKit curves as Live Link Face CSV (with its first
timecode), NVIDIA Audio2Face JSON or JSON, glTF 2.0 .glb with a .wav beside it, and always a
run.json sidecar; the sound is the recording's own, rate and channels), written by
:func:`memorytalker.media.export.write_exports`, the writer of ``memorytalker export``, in
a worker thread with a :class:`~memorytalker.utils.progress.CallbackProgress`; the progress
bar follows it and Cancel sets its cancel event (an output being written is then removed).

The dialog shows the equivalent command (:func:`memorytalker.media.export.export_command`):
run in a terminal it writes the same files. A comparison export takes its sound track from
the pane chosen in "audio", can label the panes and draw a labelled internals strip (axes,
slot names, pane colours) under each; its command gives every pane with its own audio,
checkpoint, template and overrides (``--pane``, from ``Comparison.export_panes``) and its
run.json records every pane (``Comparison.pane_records``). On success the written paths are
listed in a message (and the status bar).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from PySide6.QtCore import QObject, QTimer, Signal
from PySide6.QtWidgets import (
    QApplication,
    QCheckBox,
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QMessageBox,
    QPlainTextEdit,
    QProgressBar,
    QPushButton,
    QScrollArea,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from memorytalker.errors import MemoryTalkerError
from memorytalker.media import export
from memorytalker.media.audio import load_audio
from memorytalker.media.export import ExportPlan, export_command, shell_join
from memorytalker.media.render import CAMERA_PRESETS
from memorytalker.model.decode_options import DecodeOptions
from memorytalker.utils.files import check_not_an_input
from memorytalker.utils.progress import CallbackProgress
from memorytalker_studio.file_types import path_row
from memorytalker_studio.help import help_button

if TYPE_CHECKING:
    from memorytalker.studio.compare import Comparison
    from memorytalker.studio.session import Session

log = logging.getLogger(__name__)

ExportItem = tuple[str, Any]
"""``(name, result)``: the pane label and an InferenceResult (or any result with
``vertices`` (T, V, 3) m, ``template`` (V, 3) m and ``fps``)."""
ExportItems = Sequence[ExportItem] | Callable[[], Sequence[ExportItem]]
AudioChoice = tuple[str, Any, Any]
"""``(label, path or None, (N,) float32 16 kHz samples or None)``: a sound track to use."""

# (key, plan field, what it writes, how the path is made from the folder and the name)
FORMATS: tuple[tuple[str, str, str, str], ...] = (
    ("video", "video", "video with sound (.mp4, H.264 + AAC)", "{stem}.mp4"),
    ("png_dir", "png_dir", "PNG frames (a folder, one image per frame)", "{stem}_png"),
    ("npy", "npy", "FaceFormer vertices (.npy, T x 3V float32)", "{stem}.npy"),
    ("obj_dir", "obj_dir", "OBJ meshes (a folder, one per frame)", "{stem}_obj"),
    ("ply_dir", "ply_dir", "PLY meshes (a folder, one per frame)", "{stem}_ply"),
    ("npz", "npz", "internals (.npz: key address, style weights, memory, ...)", "{stem}.npz"),
    ("arkit_csv", "arkit", "ARKit curves: Live Link Face CSV (52 blendshape weights)", "{stem}.csv"),
    ("arkit_a2f", "arkit", "ARKit curves: NVIDIA Audio2Face blendshape JSON", "{stem}.a2f.json"),
    ("arkit_json", "arkit", "ARKit curves: JSON with the fit error", "{stem}.json"),
    ("glb", "glb", "glTF 2.0 binary (.glb morph targets + animation, .wav beside it)", "{stem}.glb"),
)
COMPARISON_FORMATS = ("video", "png_dir")
_ONE_OF = ("arkit_csv", "arkit_a2f", "arkit_json")     # one ARKit file per export

class _Signals(QObject):
    progress = Signal(int, int, str)
    finished = Signal(object, str)   # (written paths or None, message)


class ExportDialog(QDialog):
    """Options + command + progress + cancel for one export.

    Args:
        session: the main Session: its ``audio`` ((N,) float32, 16 kHz) becomes the sound
            track, its ``engine`` gives the mesh triangles and the checkpoint named in the
            ``run.json`` sidecar and the command, its ``template_path`` the template.
        parent: the parent widget (its status bar, if any, shows the result).
        items: the clips to render, ``[(name, result), ...]`` in pane order, or a callable
            returning them when the export starts. ``None``: the session's current result,
            named after its audio file.
        folder: the default output folder.
        file_name: the default video file name (``<audio stem>.mp4`` if ``None``); the other
            outputs take its stem.
        camera: the initial camera preset name (see ``memorytalker.media.render.CAMERA_PRESETS``).
        pane_size: the initial ``(width, height)`` of a pane in pixels.
        side_by_side: several panes with their names drawn above them (size limited to
            1920 x 1080 per pane; video or PNG frames); ``None``: true when ``items`` is a
            list of more than one item.
        triangles: a callable returning the (F, 3) triangles to render with, or a list of
            them, one per item (each pane on its own mesh); default: the session engine's.
        audio_choices: the sound tracks a comparison can use, ``[(label, path, samples)]``
            (the first is the default; a "no sound" choice is added).
        title: the window title.
        pending: a callable, True while ``items`` are being recomputed (comparison panes
            following a new clip): the export waits, as it does for the session's decode.
        comparison: the :class:`memorytalker.studio.compare.Comparison` a side-by-side
            export shows (its panes' command and run.json records).
    Attributes:
        output_path: the first written file (None before); written: every written path;
        error: the last error message (None: none).
    """

    def __init__(self, session: Session, parent: QWidget | None = None, *,
                 items: ExportItems | None = None, folder: str = ".",
                 file_name: str | None = None, camera: str = "front",
                 pane_size: tuple[int, int] = (720, 640), side_by_side: bool | None = None,
                 triangles: Callable[[], np.ndarray | list[np.ndarray | None] | None] | None = None,
                 audio_choices: Sequence[AudioChoice] | None = None,
                 title: str = "Export", pending: Callable[[], bool] | None = None,
                 comparison: Comparison | None = None) -> None:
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
        self.written: list[Path] = []
        self.error: str | None = None
        self._thread: threading.Thread | None = None
        self._busy = False
        self._progress: CallbackProgress | None = None
        self._waiting = False                 # start() waits for a pending decode
        self._confirmed: set[Path] = set()    # existing outputs the user agreed to replace
        self.pending = pending
        self.comparison = comparison
        self._no_command = "the audio is not a file"
        self._signals = _Signals()
        self._signals.progress.connect(self._on_progress)
        self._signals.finished.connect(self._on_finished)

        if file_name is None:
            audio_path = getattr(session, "audio_path", None)
            file_name = f"{Path(audio_path).stem if audio_path else 'clip'}.mp4"
        max_w, max_h = (1920, 1080) if self.side_by_side else (3840, 2160)
        # the options scroll when the screen is shorter than the dialog (about 830 px tall
        # with every format: more than a 1280x800 laptop); progress and buttons stay shown
        outer = self._outer = QVBoxLayout(self)
        self.body = QWidget(self)
        lay = QVBoxLayout(self.body)
        lay.setContentsMargins(0, 0, 0, 0)
        self.scroll_area = QScrollArea(self)
        self.scroll_area.setWidgetResizable(True)
        self.scroll_area.setFrameShape(QScrollArea.Shape.NoFrame)
        form = QFormLayout()
        # relative names are written in the dialog's folder (the last export's), never in
        # whatever folder the studio was started from
        self.folder = Path(folder).expanduser().resolve()
        self._stem = Path(file_name).stem or "clip"
        self.path_edit = QLineEdit(str(self.folder / file_name), self)
        self.path_edit.setToolTip("the folder and name of the outputs (each with its own suffix "
                                  "or folder name, listed below); a folder: the outputs go in it, "
                                  f"named after the clip; a relative name: in {self.folder}")
        form.addRow("output", path_row(self.path_edit, self._browse, help_button("export", self)))
        self.folder_label = QLabel("", self)
        self.folder_label.setStyleSheet("color: #555;")
        self.folder_label.setWordWrap(True)
        form.addRow("", self.folder_label)
        lay.addLayout(form)

        box = QGroupBox("write", self)
        grid = QGridLayout(box)
        self.format_boxes: dict[str, QCheckBox] = {}
        self.format_paths: dict[str, QLabel] = {}
        kinds = COMPARISON_FORMATS if self.side_by_side else tuple(f[0] for f in FORMATS)
        for i, (key, _field, text, _pattern) in enumerate(f for f in FORMATS if f[0] in kinds):
            cb = QCheckBox(text, box)
            cb.setChecked(key == "video")
            cb.toggled.connect(lambda on, key=key: self._format_toggled(key, on))
            grid.addWidget(cb, i, 0)
            path = QLabel("", box)
            path.setStyleSheet("color: #555;")
            grid.addWidget(path, i, 1)
            self.format_boxes[key] = cb
            self.format_paths[key] = path
        n = len(self.format_boxes)
        run_box = QCheckBox("run.json sidecar (always: checkpoint and audio hashes, overrides, "
                            "fps, version)", box)
        run_box.setChecked(True)
        run_box.setEnabled(False)
        grid.addWidget(run_box, n, 0)
        self.run_json_label = QLabel("", box)
        self.run_json_label.setStyleSheet("color: #555;")
        grid.addWidget(self.run_json_label, n, 1)
        lay.addWidget(box)

        render = QGroupBox("frames (video and PNG)", self)
        rform = QFormLayout(render)
        self.width_spin = self._size_spin(max_w, pane_size[0])
        self.height_spin = self._size_spin(max_h, pane_size[1])
        size = QHBoxLayout()
        size.addWidget(self.width_spin)
        size.addWidget(QLabel("x"))
        size.addWidget(self.height_spin)
        size.addStretch(1)
        rform.addRow("pane size (px)" if self.side_by_side else "size (px)", size)
        self.camera_combo = QComboBox(self)
        for name, preset in CAMERA_PRESETS.items():
            self.camera_combo.addItem(preset.title, name)
        self.camera_combo.setCurrentIndex(max(0, self.camera_combo.findData(camera)))
        rform.addRow("camera", self.camera_combo)
        self.strip_box = QCheckBox("labelled internals strip under each pane (key address "
                                   "with slot names and time axis, style weights, pane colour)"
                                   if self.side_by_side else
                                   "labelled internals strip under the face (key address, "
                                   "style weights)", self)
        self.strip_box.setToolTip("a fifth of the pane's height (48 px at least); labels need "
                                  "72 px, i.e. panes 360 px tall or more")
        rform.addRow("internals", self.strip_box)
        self.labels_box = QCheckBox("name each pane" if self.side_by_side else "name the clip", self)
        self.labels_box.setChecked(self.side_by_side)
        rform.addRow("labels", self.labels_box)
        self.disp_box = QCheckBox("colour by displacement (0-5 mm)", self)
        rform.addRow("", self.disp_box)
        self.audio_combo: QComboBox | None = None
        if self.side_by_side:
            self.audio_combo = QComboBox(self)
            for label, path, wav in list(audio_choices or []):
                self.audio_combo.addItem(label, (path, wav))
            self.audio_combo.addItem("no sound", (None, None))
            self.audio_combo.setToolTip("the sound track of the video: the audio of one pane")
            rform.addRow("audio", self.audio_combo)
        self.render_box = render
        lay.addWidget(render)
        self.fit_box = QGroupBox("ARKit curves and glTF", self)
        fform = QFormLayout(self.fit_box)
        self.smooth_spin = QDoubleSpinBox(self)
        self.smooth_spin.setRange(0.0, 10.0)
        self.smooth_spin.setDecimals(3)
        self.smooth_spin.setSingleStep(0.01)
        self.smooth_spin.setToolTip("temporal smoothness of the ARKit solve (0: each frame exact)")
        fform.addRow("ARKit smoothness", self.smooth_spin)
        self.basis_combo = QComboBox(self)
        for key, text in (("auto", "ARKit shapes when the mesh has them, else PCA"),
                          ("arkit", "the 52 ARKit shapes"), ("pca", "a per-clip PCA basis")):
            self.basis_combo.addItem(text, key)
        fform.addRow("glTF morph targets", self.basis_combo)
        self.timecode_edit = QLineEdit(self)
        self.timecode_edit.setPlaceholderText("00:00:00:00")
        self.timecode_edit.setToolTip("the first frame's timecode in the Live Link Face CSV, "
                                      "HH:MM:SS:FF (a time of day; FF: frames at 30 fps, 60 for "
                                      "clips above 30 fps); empty: midnight")
        fform.addRow("CSV timecode start", self.timecode_edit)
        self.fit_box.setVisible(not self.side_by_side)
        lay.addWidget(self.fit_box)

        cbox = QGroupBox("the same export from a terminal", self)
        cl = QVBoxLayout(cbox)
        self.command_edit = QPlainTextEdit(cbox)
        self.command_edit.setReadOnly(True)
        self.command_edit.setMaximumHeight(100 if self.side_by_side else 76)
        self.command_edit.setStyleSheet("font-family: monospace; font-size: 11px;")
        cl.addWidget(self.command_edit)
        copy = QPushButton("Copy command", cbox)
        copy.clicked.connect(lambda: QApplication.clipboard().setText(self.command_text()))
        cl.addWidget(copy)
        lay.addWidget(cbox)

        self.bar = QProgressBar(self)
        self.bar.setRange(0, 1)
        self.bar.setValue(0)
        self.status = QLabel("", self)
        self.status.setWordWrap(True)
        self.buttons = QDialogButtonBox(self)
        self.export_btn = self.buttons.addButton("Export", QDialogButtonBox.ButtonRole.AcceptRole)
        self.cancel_btn = self.buttons.addButton(QDialogButtonBox.StandardButton.Cancel)
        self.export_btn.clicked.connect(self.start)
        self.cancel_btn.clicked.connect(self.cancel)
        self.scroll_area.setWidget(self.body)
        outer.addWidget(self.scroll_area, 1)
        outer.addWidget(self.bar)
        outer.addWidget(self.status)
        outer.addWidget(self.buttons)
        self.path_edit.textChanged.connect(lambda _t: self._update())
        for spin in (self.width_spin, self.height_spin):
            spin.valueChanged.connect(lambda _v: self._update())
        self.camera_combo.currentIndexChanged.connect(lambda _i: self._update())
        self.smooth_spin.valueChanged.connect(lambda _v: self._update())
        self.basis_combo.currentIndexChanged.connect(lambda _i: self._update())
        self.timecode_edit.textChanged.connect(lambda _t: self._update())
        for cb in (self.strip_box, self.labels_box, self.disp_box):
            cb.toggled.connect(lambda _on: self._update())
        if self.audio_combo is not None:
            self.audio_combo.currentIndexChanged.connect(lambda _i: self._update())
        self._update()

    def showEvent(self, ev) -> None:  # noqa: N802
        super().showEvent(ev)
        self.fit_screen()

    def fit_screen(self) -> None:
        """All options shown where the screen has room, else as tall as the screen's free
        area (the options then scroll)."""
        bar = self.scroll_area.verticalScrollBar().sizeHint().width()
        m = self._outer.contentsMargins()
        rest = sum(w.sizeHint().height() + self._outer.spacing()
                   for w in (self.bar, self.status, self.buttons) if not w.isHidden())
        want_w = self.body.sizeHint().width() + bar + m.left() + m.right()
        want_h = self.body.sizeHint().height() + rest + m.top() + m.bottom()
        screen = self.screen()
        if screen is None:
            self.resize(want_w, want_h)
            return
        free = screen.availableGeometry()
        want_w = min(want_w, free.width())
        want_h = min(want_h, free.height() - 40)           # the title bar
        self.resize(want_w, want_h)
        # centred on the window that opened it, inside the screen
        owner = self.parentWidget()
        centre = owner.frameGeometry().center() if owner is not None else free.center()
        x = min(max(centre.x() - want_w // 2, free.left()), free.right() + 1 - want_w)
        y = min(max(centre.y() - want_h // 2, free.top()), free.bottom() + 1 - want_h - 40)
        self.move(x, max(free.top(), y))

    def _size_spin(self, maximum: int, value: int) -> QSpinBox:
        spin = QSpinBox(self)
        spin.setRange(64, maximum)
        spin.setSingleStep(2)
        spin.setValue(value)
        return spin

    def _browse(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, self._title, self.path_edit.text(),
                                              "All files (*)")
        if path:
            self.path_edit.setText(path)

    # -- the plan --------------------------------------------------------------------------
    def set_format(self, *keys: str) -> None:
        """Tick exactly the formats ``keys`` (``FORMATS`` keys: video, png_dir, npy, obj_dir,
        ply_dir, npz, arkit_csv, arkit_a2f, arkit_json, glb)."""
        unknown = set(keys) - set(self.format_boxes)
        if unknown:
            raise ValueError(f"unknown export formats {sorted(unknown)}; one of {list(self.format_boxes)}")
        for key, cb in self.format_boxes.items():
            cb.setChecked(key in keys)

    def _format_toggled(self, key: str, on: bool) -> None:
        if on and key in _ONE_OF:                  # CSV or JSON: the plan has one ARKit file
            for other in _ONE_OF:
                if other != key and other in self.format_boxes:
                    self.format_boxes[other].setChecked(False)
        first = next((pattern for k, _f, _t, pattern in FORMATS
                      if k in self.format_boxes and self.format_boxes[k].isChecked()), None)
        if first is not None and "." in first:     # the output box shows the first file
            folder, stem = self._base()
            self.path_edit.setText(str(folder / first.format(stem=stem)))
        self._update()

    def _base(self) -> tuple[Path, str]:
        """``(folder, stem)`` of the outputs: a relative name is taken in :attr:`folder`; an
        existing folder (or a name ending in /) gets the outputs inside it, named after the
        clip."""
        text = self.path_edit.text().strip()
        p = Path(text).expanduser()
        if not p.is_absolute():
            p = self.folder / p
        if text.endswith(("/", os.sep)) or p.is_dir():
            return p, self._stem
        return p.parent, p.stem or self._stem

    def existing_outputs(self, plan: ExportPlan) -> list[Path]:
        """The outputs of ``plan`` already on disk: files it would replace and frame folders
        holding frames it would replace."""
        found = []
        for key in plan.FILES:
            p = getattr(plan, key)
            if p is not None and Path(p).is_file():
                found.append(Path(p))
        for key in plan.FOLDERS:
            p = getattr(plan, key)
            if p is not None and Path(p).is_dir() and any(Path(p).glob("frame_*")):
                found.append(Path(p))
        return found

    def confirm_replace(self, paths: Sequence[Path]) -> bool:
        """Ask before replacing existing outputs; True to go on."""
        shown = "\n".join(str(p) + ("/ (its frames)" if p.is_dir() else "") for p in paths[:8])
        more = f"\n... and {len(paths) - 8} more" if len(paths) > 8 else ""
        answer = QMessageBox.question(
            self, self._title, f"These outputs exist already and would be replaced:\n{shown}{more}\n\n"
            "Replace them?", QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
            QMessageBox.StandardButton.No)
        return answer == QMessageBox.StandardButton.Yes

    def plan(self) -> ExportPlan:
        """The :class:`~memorytalker.media.export.ExportPlan` of the dialog's options."""
        folder, stem = self._base()
        paths: dict[str, Path] = {}          # plan field -> path, for the ticked formats
        for key, field, _text, pattern in FORMATS:
            cb = self.format_boxes.get(key)
            if cb is not None and cb.isChecked():
                paths[field] = folder / pattern.format(stem=stem)
        csv = self.format_boxes.get("arkit_csv")
        start = self.timecode_edit.text().strip() if csv is not None and csv.isChecked() else ""
        return ExportPlan(video=paths.get("video"), png_dir=paths.get("png_dir"), npy=paths.get("npy"),
                          obj_dir=paths.get("obj_dir"), ply_dir=paths.get("ply_dir"), npz=paths.get("npz"),
                          arkit=paths.get("arkit"), glb=paths.get("glb"), run_json=folder / f"{stem}.run.json",
                          arkit_timecode_start=start or None,
                          width=self.width_spin.value(), height=self.height_spin.value(),
                          camera=self.camera_combo.currentData(), labels=self.labels_box.isChecked(),
                          internals=self.strip_box.isChecked(), displacement=self.disp_box.isChecked(),
                          arkit_smoothness=float(self.smooth_spin.value()),
                          glb_basis=str(self.basis_combo.currentData()))

    def command(self) -> list[str] | None:
        """The ``memorytalker export`` argv that writes the same files (None: audio that is
        not a file, or a comparison pane the command cannot make; :attr:`_no_command` says
        which)."""
        if self.side_by_side:
            return self._comparison_command()
        s = self.session
        audio = getattr(s, "audio_path", None)
        result = getattr(s, "result", None)
        self._no_command = "the audio is not a file"
        if audio is None or not Path(audio).is_file() or result is None:
            return None
        engine = getattr(s, "engine", None)
        options = DecodeOptions(getattr(engine, "checkpoint_path", None),
                                getattr(s, "template_path", None), result.overrides)
        return export_command(self.plan(), audio, options)

    def _comparison_command(self) -> list[str] | None:
        """The command of a side-by-side export: the first pane as the command's audio and
        options, the others as ``--pane`` (names only when the panes are labelled), the
        chosen sound track as ``--sound K``."""
        if self.comparison is None:
            self._no_command = "no comparison"
            return None
        panes, why = self.comparison.export_panes()
        if not panes:
            self._no_command = why or "no panes"
            return None
        plan = self.plan()
        if not plan.labels:
            panes = [dataclasses.replace(p, name=None) for p in panes]
        path, _wav = self._sound()
        sound = 0
        if path is not None:
            key = Path(path).resolve()
            sound = next((i for i, p in enumerate(panes, start=1) if Path(p.audio).resolve() == key), 0)
        first = panes[0]
        return export_command(plan, first.audio, first.options, panes=panes[1:], sound=sound,
                              name=first.name)

    def command_text(self) -> str:
        cmd = self.command()
        return shell_join(cmd) if cmd else ""

    def _update(self) -> None:
        plan = self.plan()
        fields = {k: f for k, f, _t, _p in FORMATS}
        for key, label in self.format_paths.items():
            p = getattr(plan, fields[key]) if self.format_boxes[key].isChecked() else None
            label.setText("" if p is None else str(p) + ("/" if key.endswith("_dir") else ""))
        assert plan.run_json is not None       # plan() always names it
        self.run_json_label.setText(str(plan.run_json))
        typed = Path(self.path_edit.text().strip()).expanduser()
        self.folder_label.setText(f"written in {plan.run_json.parent}"
                                  + ("" if typed.is_absolute() or not self.path_edit.text().strip()
                                     else f" (a relative name is taken in {self.folder})"))
        self.render_box.setEnabled(plan.renders)
        self.fit_box.setEnabled(plan.arkit is not None or plan.glb is not None)
        self.timecode_edit.setEnabled(self.format_boxes.get("arkit_csv") is not None
                                      and self.format_boxes["arkit_csv"].isChecked())
        text = self.command_text()
        self.command_edit.setPlainText(text or f"(no command: {self._no_command})")

    # -- running ---------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        """True from :meth:`start` until its result has been shown (``written``/``error``)."""
        return self._busy

    @property
    def target(self) -> str:
        """The output path as typed."""
        return self.path_edit.text()

    def cancel_and_wait(self, timeout_s: float = 30.0) -> None:
        """Cancel a running export and wait until it has removed its partial output; the
        dialog is then no longer :attr:`running` (its queued result may still arrive)."""
        if self._thread is not None and self._thread.is_alive() and self._progress is not None:
            self._progress.cancel()
            self._thread.join(timeout_s)
        if self._thread is not None and not self._thread.is_alive():
            self._busy = False

    def _current_items(self) -> list[ExportItem]:
        if self.items is None:
            s = self.session
            stem = Path(s.audio_path).stem if s.audio_path else "clip"
            return [] if s.result is None else [(stem, s.result)]
        return list(self.items() if callable(self.items) else self.items)

    def _sound(self) -> tuple[Any, Any]:
        """(audio path, (N,) samples) of the sound track."""
        if self.audio_combo is not None:
            return self.audio_combo.currentData()
        s = self.session
        return getattr(s, "audio_path", None), getattr(s, "audio", None)

    def start(self) -> None:
        """Start the export in a worker thread (no-op while one runs). The output path is
        checked first; while the session still decodes a style change (or comparison panes
        are being updated) the export waits for it, so it renders what the user set."""
        if self.running or self._waiting:
            return
        s = self.session
        try:
            if not self.path_edit.text().strip():
                raise MemoryTalkerError("no output path given")
            if not any(cb.isChecked() for cb in self.format_boxes.values()):
                raise MemoryTalkerError("nothing to export: tick at least one format")
            plan = self.plan()
            plan.check()                # every destination, before the export waits or starts
            check_not_an_input([getattr(plan, k) for k in plan.FILES],
                               {"the sound track": [self._sound()[0]],
                                "the template": [getattr(self.session, "template_path", None)]})
        except MemoryTalkerError as err:
            self._refuse(str(err))
            return
        existing = self.existing_outputs(plan)
        if set(existing) - self._confirmed:       # asked once (the start after a pending decode)
            if not self.confirm_replace(existing):
                self.status.setText("not exported: the existing files were kept")
                return
            self._confirmed = set(existing)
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
        tri = self._triangles() if self._triangles is not None else getattr(engine, "triangles", None)
        if isinstance(tri, (list, tuple)):       # a comparison: each pane on its own mesh
            tri = None if any(t is None for t in tri) else [np.asarray(t) for t in tri]
        elif tri is not None:
            tri = np.asarray(tri)
        plan = self.plan()
        audio_path, wav = self._sound()
        template_path = getattr(s, "template_path", None)
        records: list[dict[str, Any]] | None = None
        extra: dict[str, str | None]         # the run.json's "extra" entries
        if self.side_by_side:
            records = self.comparison.pane_records() if self.comparison is not None else None
            audio_paths = [rec["audio"] for rec in records] if records else [audio_path]
            overrides = getattr(results[0], "overrides", None)
            extra = {"sound": audio_path and str(audio_path), "equivalent_command": self.command_text() or None}
        else:
            audio_paths = [audio_path]
            overrides = results[0].overrides
            extra = {"equivalent_command": self.command_text() or None}
        # no X render window off the GUI thread: the export renders through EGL
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
        progress = self._progress = CallbackProgress(self._signals.progress.emit, min_interval=0.1)
        signals, tag = self._signals, self._tag

        def work() -> None:
            nonlocal wav
            try:
                if wav is None and audio_path is not None and plan.renders:
                    wav = load_audio(audio_path)          # a pane known by its file only
                if tri is None and plan.renders:
                    raise MemoryTalkerError("the checkpoint has no mesh triangles to render")
                written = export.write_exports(
                    plan, results, engine=engine, audio_paths=audio_paths, audio=wav,
                    sound_path=audio_path,
                    overrides=overrides, template_path=template_path, labels=names,
                    command="studio export", progress_factory=lambda: progress,
                    triangles=tri, panes=records, **extra)
                signals.finished.emit(written, "wrote " + ", ".join(str(w) for w in written))
            except MemoryTalkerError as err:
                signals.finished.emit(None, str(err))
            except Exception as err:  # shown, never crashes the app
                log.exception("%s failed", tag)
                signals.finished.emit(None, f"export failed: {type(err).__name__}: {err}")

        assert plan.run_json is not None       # plan() always names it
        log.info("exporting %d clip(s) (%s) to %s, sound of %s", len(results), ", ".join(names),
                 plan.run_json.parent, audio_path)
        self.export_btn.setEnabled(False)
        self.status.setText("exporting...")
        self._busy = True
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
        """Cancel a running export (the output being written is removed), or close the dialog."""
        if self._waiting:
            self._waiting = False
            self.export_btn.setEnabled(True)
            self.status.setText("cancelled")
            return
        if self._thread is not None and self._thread.is_alive() and self._progress is not None:
            self._progress.cancel()
            self.status.setText("cancelling...")
        else:
            self.reject()

    def _on_progress(self, done: int, total: int, label: str) -> None:
        self.bar.setRange(0, max(1, total))
        self.bar.setValue(done)
        self.status.setText(f"{label}: {done}/{total}")

    def _on_finished(self, written, message: str) -> None:
        self._busy = False
        self._confirmed = set()
        self.export_btn.setEnabled(True)
        self.status.setText(message)
        if written is not None:
            self.written = [Path(p) for p in written]
            self.output_path = self.written[0]
            log.info("%s", message)
            parent = self.parent()
            if parent is not None and hasattr(parent, "statusBar"):
                parent.statusBar().showMessage(message, 10000)
            self._tell(written)
            self.accept()
        else:
            self.error = message
            log.warning("%s: %s", self._tag, message)

    def _tell(self, written: Sequence[Path]) -> None:
        """A (non-blocking) message: every written path and the fit errors (:func:`finished_text`)."""
        owner = self.parentWidget()
        box = QMessageBox(QMessageBox.Icon.Information, self._title, finished_text(written),
                          QMessageBox.StandardButton.Ok, owner)
        box.setModal(False)
        box.show()
        self.message_box = box

    def reject(self) -> None:
        self._waiting = False
        self.cancel_and_wait()
        super().reject()


def finished_text(written: Sequence[Path]) -> str:
    """"Export finished" and every written path (a .glb's .wav included), then what the
    run.json among them (the last) records of the ARKit and glTF fits: their errors in mm."""
    lines = ["Export finished. Written:"] + [f"  {p}" for p in written]
    run_json = next((Path(p) for p in reversed(written) if str(p).endswith(".run.json")), None)
    try:
        extra = json.loads(run_json.read_text())["extra"] if run_json is not None else {}
    except (OSError, ValueError, KeyError, TypeError) as err:
        log.warning("%s: cannot read the fit errors (%s)", run_json, err)
        extra = {}
    arkit = extra.get("arkit")
    if isinstance(arkit, dict) and "lip_error_mm" in arkit:
        lip, every = arkit["lip_error_mm"], arkit.get("error_mm", {})
        lines.append(f"ARKit fit ({Path(arkit['path']).name}): lip error mean {lip['mean']:.3f} mm, "
                     f"max {lip['max']:.3f} mm" + (f"; all vertices mean {every['mean']:.3f} mm, "
                                                   f"max {every['max']:.3f} mm" if every else ""))
    glb = extra.get("glb")
    if isinstance(glb, dict) and glb.get("error_mm"):
        fit = glb["error_mm"]
        lines.append(f"glTF morph targets ({glb.get('basis')}, {glb.get('targets')}): fit error mean "
                     f"{fit.get('mean', float('nan')):.3f} mm, max {fit.get('max', float('nan')):.3f} mm")
    return "\n".join(lines)
