"""Side-by-side comparison: 2-4 panes on ONE clock with linked cameras.

The main :class:`memorytalker.studio.session.Session` owns the clock: its ``frame`` event moves
every pane to the same frame index (a shorter source holds its last frame, see
:func:`memorytalker.studio.compare.frame_of`). Pane 0 always shows the main session's current
result (it follows override changes); the other panes come from

* another audio clip (encoded + decoded with the main engine off the GUI thread),
* the same clip with other overrides (a style scale, the generic stage-1 memory, ...),
* another checkpoint on the same clip,
* a dataset sequence: the prediction (coloured by per-vertex error in mm against the
  ground truth, with running LVE/FVE read-outs) next to its ground truth.

Each pane is a :class:`PaneModel`, a small Qt-free, session-like object (``result``,
``frame``, ``engine``, ``subscribe``) so the existing :class:`app.view3d.FaceView` and the
internals panels (:class:`app.panels.KeyAddressPanel`) observe it unchanged. All panes share
one VTK camera object; an interaction in one pane re-renders the others.

Meshes that do not match the main pane's topology are refused with a dialog and nothing
changes. "Export comparison" renders the panes side by side with
:func:`memorytalker.media.export.export_video` in a worker thread (progress + cancel).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (QButtonGroup, QComboBox, QDialog, QDialogButtonBox,
                               QFileDialog, QFormLayout, QFrame, QHBoxLayout,
                               QInputDialog, QLabel, QLineEdit, QMenu, QMessageBox,
                               QPushButton, QRadioButton, QSplitter,
                               QToolButton, QVBoxLayout, QWidget)

import app.panels  # noqa: F401  (pyqtgraph colours: white background, black text)
from app.panels import unsubscribe_all
from memorytalker.errors import MemoryTalkerError
from memorytalker.utils.events import Observable

if TYPE_CHECKING:
    from app.export_dialog import ExportDialog

log = logging.getLogger(__name__)

MAX_PANES = 4
PANE_COLORS = ("#3b6ea5", "#d62728", "#2ca02c", "#9467bd")
AUDIO_FILTER = "Audio (*.wav *.flac *.mp3 *.ogg *.oga *.aif *.aiff);;All files (*)"
CKPT_FILTER = "Checkpoints (*.safetensors);;All files (*)"
PANE_EVENTS = ("engine", "result", "frame", "overrides", "audio", "busy", "error", "status",
               "loop", "playing", "template", "speed", "offset", "mode")


# --------------------------------------------------------------------------------------------
# Qt-free pane model
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class GroundTruthClip:
    """A ground-truth sequence shown like a result: ``vertices`` (T, V, 3) m,
    ``template`` (V, 3) m, ``fps``. Has no internals (no key address)."""

    vertices: np.ndarray
    template: np.ndarray
    fps: float

    @property
    def n_frames(self) -> int:
        return int(self.vertices.shape[0])


@dataclass
class ErrorTrack:
    """Per-frame error of a prediction against its ground truth, precomputed once.

    ``per_vertex_mm`` (T, V) float32 ``1000 * ||pred[t, v] - gt[t, v]||`` over the common
    prefix ``T = min(T_pred, T_gt)``; ``lve`` / ``fve`` (T,) running LVE / FVE in m^2 over
    frames ``0..t`` (the same definitions as :func:`memorytalker.studio.compare.live_errors`;
    ``lve`` is NaN without lip indices).
    """

    per_vertex_mm: np.ndarray
    lve: np.ndarray
    fve: np.ndarray

    @classmethod
    def compute(cls, pred: np.ndarray, gt: np.ndarray, lip_indices: Any | None) -> "ErrorTrack":
        p = np.asarray(pred, dtype=np.float64)
        g = np.asarray(gt, dtype=np.float64)
        t = min(p.shape[0], g.shape[0])
        d = p[:t] - g[:t]
        sq = np.sum(d * d, axis=-1)                       # (T, V) m^2
        frames = np.arange(1, t + 1, dtype=np.float64)
        fve = np.cumsum(sq.mean(axis=1)) / frames
        if lip_indices is not None and len(lip_indices):
            lve = np.cumsum(sq[:, np.asarray(lip_indices, dtype=np.int64)].max(axis=1)) / frames
        else:
            lve = np.full(t, np.nan)
        return cls(np.sqrt(sq).astype(np.float32) * 1000.0, lve, fve)

    def at(self, frame: int) -> tuple[np.ndarray, float, float]:
        """(per-vertex mm (V,), running LVE, running FVE) at ``frame`` (clamped)."""
        i = int(np.clip(frame, 0, self.per_vertex_mm.shape[0] - 1))
        return self.per_vertex_mm[i], float(self.lve[i]), float(self.fve[i])


class PaneModel(Observable):
    """What one pane shows; observed like a Session by FaceView and the panels.

    ``frame`` is the main session's frame clamped to this pane's length (it holds its last
    frame past its end). ``seek`` forwards to the main session: there is one clock.

    Args:
        main: the main Session (the clock).
        name: pane title.
        result: an InferenceResult or a :class:`GroundTruthClip`.
        engine: the engine that made it (its ``triangles``/``slot_labels`` are used).
        kind: "main", "audio", "overrides", "checkpoint", "prediction", "ground_truth".
        errors: an :class:`ErrorTrack` for a prediction pane with ground truth.
        features: the ClipFeatures the result was decoded from (for re-decoding).
    """

    EVENT_NAMES = PANE_EVENTS

    def __init__(self, main: Any, name: str, result: Any, engine: Any, *, kind: str,
                 errors: ErrorTrack | None = None, features: Any = None,
                 overrides: Any = None, audio_path: Path | None = None,
                 audio: np.ndarray | None = None) -> None:
        super().__init__()
        self.main = main
        self.name = name
        self.kind = kind
        self.result = result
        self.engine = engine
        self.errors = errors
        self.features = features
        self.spec_overrides = overrides
        self.audio_path = audio_path
        self.audio = audio
        self.frame = 0
        self.sync(getattr(main, "frame", 0), emit=False)

    # -- session-like surface --------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return int(self.result.n_frames) if self.result is not None else 0

    @property
    def fps(self) -> float:
        return float(getattr(self.result, "fps", 30.0))

    @property
    def overrides(self) -> Any:
        return getattr(self.result, "overrides", None)

    @property
    def decode_pending(self) -> bool:
        return False

    @property
    def loop_range(self) -> tuple[int, int]:
        return 0, max(0, self.n_frames - 1)

    @property
    def has_internals(self) -> bool:
        return hasattr(self.result, "key_address")

    def seek(self, frame: int) -> None:
        """One clock: seeking a pane seeks the main session."""
        self.main.seek(int(frame))

    def sync(self, main_frame: int, emit: bool = True) -> int:
        """Follow the main playhead; returns this pane's (clamped) frame."""
        n = self.n_frames
        self.frame = int(min(max(0, int(main_frame)), max(0, n - 1)))
        if emit:
            self.emit("frame", self.frame)
        return self.frame

    def set_result(self, result: Any, engine: Any = None) -> None:
        if engine is not None and engine is not self.engine:
            self.engine = engine
            self.emit("engine", engine)
        self.result = result
        self.sync(getattr(self.main, "frame", 0), emit=False)
        self.emit("result", result)


def _topology(engine: Any, result: Any) -> tuple[int, np.ndarray | None]:
    tri = getattr(engine, "triangles", None) if engine is not None else None
    return int(np.asarray(result.vertices).shape[1]), None if tri is None else np.asarray(tri)


def _lip_indices_for(n_vertices: int, dataset: Any = None) -> np.ndarray | None:
    if dataset is not None:
        try:
            return np.asarray(dataset.require_lip_indices())
        except Exception:  # noqa: BLE001 - no lip set: LVE is n/a
            pass
    try:
        from memorytalker.media.face import load_face_asset

        asset = load_face_asset()
        if asset.neutral.shape[0] == n_vertices:
            return np.asarray(asset.lip_indices)
    except Exception:  # noqa: BLE001
        pass
    return None


# --------------------------------------------------------------------------------------------
# widgets
# --------------------------------------------------------------------------------------------
def _face_view_class():
    from app.view3d import FaceView

    class PaneView(FaceView):
        """FaceView of a pane; with an :class:`ErrorTrack` it colours by error (mm)."""

        def __init__(self, model: PaneModel, parent: QWidget | None = None, **kw) -> None:
            self._errors = model.errors
            super().__init__(model, parent, **kw)

        def _build_scene(self, reset_camera: bool) -> None:
            if self._errors is not None:
                self.displacement = True
                self.clim = (0.0, max(1.0, float(np.percentile(self._errors.per_vertex_mm, 99))))
            super()._build_scene(reset_camera)
            if self._errors is not None and self.scene is not None:
                try:
                    self.plotter.remove_scalar_bar("displacement (mm)")
                except Exception:  # noqa: BLE001 - no bar yet
                    pass
                self.plotter.add_scalar_bar("error (mm)", mapper=self.scene.actor.mapper,
                                            n_labels=3, fmt="%.1f", vertical=False,
                                            position_x=0.2, position_y=0.03, width=0.6,
                                            height=0.07, color="black")

        def _on_frame(self, frame: int) -> None:
            if self._errors is None:
                return super()._on_frame(frame)
            result = self.session.result
            if result is None or self.scene is None:
                return None
            frame = min(max(0, int(frame)), result.n_frames - 1)
            if self._shown is not None and self._shown[0] is result and self._shown[1] == frame:
                return None
            self._shown = (result, frame)
            self.scene.set_vertices(result.vertices[frame], update_scalars=False)
            self.scene.set_scalars(self._errors.at(frame)[0])
            self.plotter.render()
            self.frames_rendered += 1
            return None

    return PaneView


class _PaneWidget(QFrame):
    """Header (select radio, read-out, remove) over the pane's 3D view."""

    def __init__(self, model: PaneModel, index: int, owner: "CompareWindow") -> None:
        super().__init__(owner)
        self.model = model
        self.setObjectName("pane")
        self.setFrameShape(QFrame.Shape.StyledPanel)
        self.setLineWidth(2)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.setSpacing(2)
        head = QHBoxLayout()
        self.radio = QRadioButton(model.name, self)
        self.radio.setToolTip("select: the internals below follow this pane")
        self.radio.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        head.addWidget(self.radio)
        head.addStretch(1)
        self.remove_btn = QToolButton(self)
        self.remove_btn.setText("\u2715")
        self.remove_btn.setToolTip("remove this pane")
        self.remove_btn.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        self.remove_btn.setVisible(model.kind != "main")
        head.addWidget(self.remove_btn)
        lay.addLayout(head)
        self.readout = QLabel("", self)
        self.readout.setStyleSheet("font-family: monospace; font-size: 11px;")
        lay.addWidget(self.readout)
        PaneView = _face_view_class()
        self.view = PaneView(model, self, camera=owner.camera, label=None)
        lay.addWidget(self.view, 1)
        self.set_color(PANE_COLORS[index % len(PANE_COLORS)])
        self._unsub = [model.subscribe("frame", lambda f: self.update_readout()),
                       model.subscribe("result", lambda r: self.update_readout())]
        self.update_readout()

    def set_color(self, color: str) -> None:
        self.color = color
        self.radio.setStyleSheet(f"QRadioButton {{ color: {color}; font-weight: bold; }}")

    def set_selected(self, on: bool) -> None:
        self.radio.setChecked(on)
        self.setStyleSheet(f"QFrame#pane {{ border: 2px solid {self.color if on else '#cccccc'}; }}")

    def update_readout(self) -> None:
        m = self.model
        n = m.n_frames
        main_frame = int(getattr(m.main, "frame", 0))
        held = " (held)" if main_frame > m.frame else ""
        text = f"frame {m.frame:4d}/{max(0, n - 1)}{held}"
        if m.errors is not None:
            err, lve_v, fve_v = m.errors.at(m.frame)
            text += (f"   err mean {float(err.mean()):.2f} max {float(err.max()):.2f} mm"
                     f"   LVE {lve_v:.3g} m\u00b2  FVE {fve_v:.3g} m\u00b2")
        elif m.kind == "ground_truth":
            text += "   ground truth"
        self.readout.setText(text)

    def close_pane(self) -> None:
        unsubscribe_all(self._unsub)
        self.view.close_view()


class StyleOverlay(pg.PlotWidget):
    """Grouped bars: the used style weight of every slot for each pane (one colour each)."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent, background="w")
        self.plot = self.getPlotItem()
        self.plot.setMenuEnabled(False)
        self.plot.hideButtons()
        self.plot.setMouseEnabled(x=False, y=False)
        self.plot.setTitle("style weights w_s per slot, one colour per pane")
        self.plot.setLabel("bottom", "slot")
        self.legend = self.plot.addLegend(offset=(-5, 5), colCount=2, brush=pg.mkBrush(255, 255, 255, 200),
                                          labelTextColor="k")
        self.items: list[pg.BarGraphItem] = []
        self.values: dict[str, np.ndarray] = {}

    def set_panes(self, panes: list[PaneModel], colors: list[str]) -> None:
        for it in self.items:
            self.plot.removeItem(it)
        self.items = []
        self.legend.clear()
        self.values = {}
        shown = [(p, c) for p, c in zip(panes, colors) if hasattr(p.result, "style_weights")]
        k = max(1, len(shown))
        width = 0.8 / k
        top = 1e-3
        n = 0
        for j, (p, c) in enumerate(shown):
            w = np.asarray(p.result.style_weights, dtype=np.float64)
            n = max(n, w.size)
            self.values[p.name] = w
            x = np.arange(w.size) - 0.4 + width * (j + 0.5)
            item = pg.BarGraphItem(x=x, height=w, width=width * 0.95, brush=c, pen=None)
            self.plot.addItem(item)
            self.legend.addItem(item, p.name)
            self.items.append(item)
            top = max(top, float(w.max(initial=0.0)))
        self.plot.setXRange(-0.6, max(1, n) - 0.4, padding=0)
        self.plot.setYRange(0, top * 1.35, padding=0)   # head room for the legend


class _DatasetPicker(QDialog):
    """Dataset root + split + sequence id (FaceFormer layout or synthetic corpus)."""

    def __init__(self, parent: QWidget, folder: str) -> None:
        super().__init__(parent)
        self.setWindowTitle("Prediction vs ground truth")
        self.dataset = None
        form = QFormLayout(self)
        row = QHBoxLayout()
        self.root_edit = QLineEdit(folder, self)
        browse = QPushButton("...", self)
        browse.clicked.connect(self._browse)
        row.addWidget(self.root_edit, 1)
        row.addWidget(browse)
        form.addRow("dataset folder", row)
        self.split_combo = QComboBox(self)
        self.split_combo.addItems(["test", "val", "train", "all"])
        form.addRow("split", self.split_combo)
        self.open_btn = QPushButton("scan", self)
        self.open_btn.clicked.connect(self._scan)
        form.addRow("", self.open_btn)
        self.seq_combo = QComboBox(self)
        form.addRow("sequence", self.seq_combo)
        self.note = QLabel("", self)
        form.addRow(self.note)
        bb = QDialogButtonBox(QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel, self)
        bb.accepted.connect(self.accept)
        bb.rejected.connect(self.reject)
        form.addRow(bb)

    def _browse(self) -> None:
        d = QFileDialog.getExistingDirectory(self, "Dataset folder", self.root_edit.text())
        if d:
            self.root_edit.setText(d)
            self._scan()

    def _scan(self) -> None:
        from memorytalker.data.datasets import open_dataset

        try:
            ds = open_dataset(self.root_edit.text(), self.split_combo.currentText(), check_audio=False)
        except MemoryTalkerError as err:
            self.note.setText(str(err))
            return
        self.dataset = ds
        self.seq_combo.clear()
        self.seq_combo.addItems([info.id for info in ds.infos])
        self.note.setText(f"{len(ds)} sequences, {ds.n_vertices} vertices, {ds.fps:g} fps")


# --------------------------------------------------------------------------------------------
# the window
# --------------------------------------------------------------------------------------------
class CompareWindow(QWidget):
    """The comparison window (a top-level tool window of the studio).

    Args:
        session: the main Session; its playhead drives every pane.
        parent: the main window (optional).
        runner: where encode/decode jobs run (default ``session.runner``).
    Signals:
        paneSelected(int): the selected pane changed (the internals follow it).
        panesChanged(): a pane was added or removed, or a pane's result changed.
    """

    paneSelected = Signal(int)
    panesChanged = Signal()

    def __init__(self, session: Any, parent: QWidget | None = None, *, runner: Any = None,
                 camera: str = "front") -> None:
        super().__init__(parent, Qt.WindowType.Window)
        self.setWindowTitle("MemoryTalker Studio - Compare")
        self.session = session
        self.runner = runner if runner is not None else session.runner
        self.camera = camera
        self.panes: list[PaneModel] = []
        self.widgets: list[_PaneWidget] = []
        self.selected = 0
        self.errors: list[str] = []
        self.pending = 0                    # jobs not finished yet (tests wait on this)
        self._closed = False
        self._last_dir = str(Path.cwd())
        self._internals = None
        self._unsub: list[Callable[[], None]] = []

        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        bar = QHBoxLayout()
        self.add_btn = QToolButton(self)
        self.add_btn.setText("Add pane")
        self.add_btn.setPopupMode(QToolButton.ToolButtonPopupMode.InstantPopup)
        menu = QMenu(self.add_btn)
        menu.addAction("Another audio clip...", self._add_audio_dialog)
        menu.addAction("Same clip, style scale...", self._add_scale_dialog)
        menu.addAction("Same clip, generic (stage-1) memory",
                       lambda: self.add_overrides(self._overrides(generic=True), "generic memory"))
        menu.addAction("Another checkpoint...", self._add_checkpoint_dialog)
        menu.addAction("Dataset sequence: prediction vs ground truth...", self._add_dataset_dialog)
        self.add_btn.setMenu(menu)
        bar.addWidget(self.add_btn)
        self.camera_combo = QComboBox(self)
        from app.view3d import _camera_presets

        for name, title in _camera_presets().items():
            self.camera_combo.addItem(title, name)
        self.camera_combo.setCurrentIndex(max(0, self.camera_combo.findData(camera)))
        self.camera_combo.currentIndexChanged.connect(
            lambda i: self.set_camera(self.camera_combo.itemData(i)))
        bar.addWidget(QLabel("camera (linked):", self))
        bar.addWidget(self.camera_combo)
        self.export_btn = QPushButton("Export comparison...", self)
        self.export_btn.clicked.connect(self.export_dialog)
        bar.addWidget(self.export_btn)
        bar.addStretch(1)
        self.status = QLabel("", self)
        bar.addWidget(self.status)
        lay.addLayout(bar)

        self.splitter = QSplitter(Qt.Orientation.Vertical, self)
        self.grid_host = QWidget(self.splitter)
        self.grid = QHBoxLayout(self.grid_host)
        self.grid.setContentsMargins(0, 0, 0, 0)
        self.grid.setSpacing(4)
        self.bottom = QSplitter(Qt.Orientation.Horizontal, self.splitter)
        self.internals_host = QWidget(self.bottom)
        self.internals_lay = QVBoxLayout(self.internals_host)
        self.internals_lay.setContentsMargins(0, 0, 0, 0)
        self.internals_title = QLabel("", self.internals_host)
        self.internals_lay.addWidget(self.internals_title)
        self.overlay = StyleOverlay(self.bottom)
        self.bottom.setStretchFactor(0, 3)
        self.bottom.setStretchFactor(1, 2)
        self.splitter.setStretchFactor(0, 3)
        self.splitter.setStretchFactor(1, 1)
        lay.addWidget(self.splitter, 1)
        self.buttons = QButtonGroup(self)
        self.buttons.setExclusive(True)

        self._unsub += [session.subscribe("frame", self._on_main_frame),
                        session.subscribe("result", self._on_main_result)]
        if session.result is not None:
            self._add_pane(PaneModel(session, self._main_name(), session.result, session.engine,
                                     kind="main", features=session.features,
                                     audio_path=session.audio_path, audio=session.audio))
        self.resize(1500, 900)

    # -- helpers ---------------------------------------------------------------------------
    def _main_name(self) -> str:
        p = self.session.audio_path
        return f"main: {Path(p).name}" if p else "main"

    def _overrides(self, **kw) -> Any:
        from memorytalker.model.inference import Overrides

        return Overrides(**kw)

    def _error(self, msg: str) -> None:
        self.errors.append(str(msg))
        self.status.setText(f"error: {msg}")
        log.warning("compare: %s", msg)
        QMessageBox.critical(self, "Compare", str(msg))

    def _submit(self, label: str, job: Callable[[], Any], done: Callable[[Any], None]) -> None:
        self.pending += 1
        self.status.setText(f"{label}...")

        def ok(value) -> None:
            self.pending -= 1
            if self._closed:
                return
            self.status.setText("")
            try:
                done(value)
            except MemoryTalkerError as err:
                self._error(str(err))

        def failed(err) -> None:
            self.pending -= 1
            if self._closed:
                return
            self.status.setText("")
            if isinstance(err, MemoryTalkerError):
                self._error(str(err))
            else:
                log.error("compare job %s failed", label, exc_info=err)
                self._error(f"{label} failed with an internal error: {type(err).__name__}: {err}")

        self.runner.submit(job, ok, failed, label)

    @property
    def idle(self) -> bool:
        return self.pending == 0

    def results(self) -> dict[str, Any]:
        """``{pane name: InferenceResult}`` of the panes that have internals."""
        return {p.name: p.result for p in self.panes if p.has_internals}

    def triangles(self) -> np.ndarray | None:
        eng = self.panes[0].engine if self.panes else self.session.engine
        tri = getattr(eng, "triangles", None)
        return None if tri is None else np.asarray(tri)

    def export_items(self) -> list[tuple[str, Any]]:
        """``[(pane name, result), ...]`` in pane order (the comparison export's items)."""
        return [(p.name, p.result) for p in self.panes]

    def _free(self, needed: int = 1) -> bool:
        if len(self.panes) + needed > MAX_PANES:
            self._error(f"the comparison shows at most {MAX_PANES} panes; remove one first")
            return False
        if not self.panes:
            self._error("open a checkpoint and an audio clip in the main window first")
            return False
        return True

    def _check_topology(self, name: str, engine: Any, result: Any) -> None:
        """TemplateError (shown as a dialog, nothing changed) if the mesh differs."""
        from memorytalker.studio.compare import check_same_topology

        ref = self.panes[0]
        check_same_topology({ref.name: _topology(ref.engine, ref.result),
                             name: _topology(engine, result)})

    # -- adding panes ----------------------------------------------------------------------
    def add_source(self, name: str, result: Any, engine: Any = None, *, kind: str = "audio",
                   errors: ErrorTrack | None = None, features: Any = None, overrides: Any = None,
                   audio_path: Path | None = None, audio: np.ndarray | None = None) -> bool:
        """Add a pane for an already computed ``result`` (InferenceResult or
        :class:`GroundTruthClip`). Returns False (after a dialog) when the mesh topology
        differs from the main pane's or the view is full; nothing changes then."""
        from memorytalker.errors import TemplateError

        if not self._free():
            return False
        engine = engine if engine is not None else self.session.engine
        try:
            self._check_topology(name, engine, result)
        except TemplateError as err:
            self._error(str(err))
            return False
        self._add_pane(PaneModel(self.session, self._unique(name), result, engine, kind=kind,
                                 errors=errors, features=features, overrides=overrides,
                                 audio_path=audio_path, audio=audio))
        return True

    def _unique(self, name: str) -> str:
        names = {p.name for p in self.panes}
        out, i = name, 2
        while out in names:
            out, i = f"{name} ({i})", i + 1
        return out

    def add_audio(self, path: str | Path, overrides: Any = None) -> None:
        """Another clip (speaker A vs B) with the main engine; encode+decode off the GUI
        thread. ``overrides`` default: none (the clip's own predicted style)."""
        from memorytalker.media.audio import load_audio

        if not self._free():
            return
        path = Path(path)
        engine = self.session.engine
        ov = overrides if overrides is not None else self._overrides()

        def job():
            wav = load_audio(path)
            feats = engine.encode(wav)
            return wav, feats, engine.decode(feats, ov)

        def done(value) -> None:
            wav, feats, result = value
            self.add_source(path.name, result, engine, kind="audio", features=feats,
                            overrides=ov, audio_path=path, audio=wav)

        self._submit(f"encoding {path.name}", job, done)

    def add_overrides(self, overrides: Any, name: str | None = None) -> None:
        """The main clip decoded with other ``overrides`` (decode only, off the GUI thread);
        follows the main clip when it changes."""
        if not self._free():
            return
        s = self.session
        engine, feats = s.engine, s.features
        if engine is None or feats is None:
            self._error("open a checkpoint and an audio clip in the main window first")
            return
        name = name or _describe_overrides(overrides)

        def done(result) -> None:
            self.add_source(name, result, engine, kind="overrides", features=feats,
                            overrides=overrides, audio_path=s.audio_path, audio=s.audio)

        self._submit(f"decoding {name}", lambda: engine.decode(feats, overrides), done)

    def add_checkpoint(self, path: str | Path) -> None:
        """The main clip through another checkpoint (loaded + encoded off the GUI thread)."""
        from memorytalker.model.inference import Engine

        if not self._free():
            return
        path = Path(path)
        wav = self.session.audio
        if wav is None:
            self._error("open an audio clip in the main window first")
            return
        ov = self._overrides()

        def job():
            engine = Engine.from_checkpoint(path)
            feats = engine.encode(wav)
            return engine, feats, engine.decode(feats, ov)

        def done(value) -> None:
            engine, feats, result = value
            self.add_source(path.stem, result, engine, kind="checkpoint", features=feats,
                            overrides=ov, audio_path=self.session.audio_path, audio=wav)

        self._submit(f"loading {path.name}", job, done)

    def add_dataset_sequence(self, root: str | Path, split: str, sequence_id: str, *,
                             kind: str = "auto", dataset: Any = None) -> None:
        """Prediction (error colour map, live LVE/FVE) + ground-truth panes of one dataset
        sequence (FaceFormer layout or synthetic corpus), computed off the GUI thread."""
        from memorytalker.studio.compare import ground_truth_result
        from memorytalker.data.datasets import open_dataset

        if not self._free(2):
            return
        engine = self.session.engine

        def job():
            ds = dataset if dataset is not None else open_dataset(root, split, kind)
            seq = ds[ds.index_of(sequence_id)]
            src = ground_truth_result(seq, engine)
            lips = _lip_indices_for(src.n_vertices, ds)
            track = ErrorTrack.compute(src.result.vertices, src.gt_vertices, lips)
            return seq, src, track

        def done(value) -> None:
            from memorytalker.errors import TemplateError

            seq, src, track = value
            gt = GroundTruthClip(src.gt_vertices, np.asarray(seq.template, np.float32), float(seq.fps))
            try:
                self._check_topology(src.name, engine, src.result)
            except TemplateError as err:
                self._error(str(err))
                return
            if not self._free(2):
                return
            self.add_source(f"{src.name} prediction", src.result, engine, kind="prediction",
                            errors=track, audio_path=src.audio_path)
            self.add_source(f"{src.name} ground truth", gt, engine, kind="ground_truth",
                            audio_path=src.audio_path)

        self._submit(f"predicting {sequence_id}", job, done)

    # -- dialogs ---------------------------------------------------------------------------
    def _add_audio_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Compare with audio", self._last_dir, AUDIO_FILTER)
        if path:
            self._last_dir = str(Path(path).parent)
            self.add_audio(path)

    def _add_scale_dialog(self) -> None:
        r = self.session.result
        start = float(r.predicted_style_scale) * 2.0 if r is not None else 1.0
        value, ok = QInputDialog.getDouble(self, "Style scale", "style scale for the new pane",
                                           start, 0.0, 20.0, 3)
        if ok:
            self.add_overrides(self._overrides(style_scale=float(value)), f"scale {value:.2f}")

    def _add_checkpoint_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Compare with checkpoint", self._last_dir, CKPT_FILTER)
        if path:
            self._last_dir = str(Path(path).parent)
            self.add_checkpoint(path)

    def _add_dataset_dialog(self) -> None:
        dlg = _DatasetPicker(self, self._last_dir)
        if dlg.exec() and dlg.dataset is not None and dlg.seq_combo.currentText():
            self._last_dir = dlg.root_edit.text()
            self.add_dataset_sequence(dlg.root_edit.text(), dlg.split_combo.currentText(),
                                      dlg.seq_combo.currentText(), dataset=dlg.dataset)

    def export_dialog(self) -> ExportDialog | None:
        """Open the (non-modal) export dialog for the panes side by side, pane order."""
        from app.export_dialog import ExportDialog

        if len(self.panes) < 1:
            self._error("nothing to export")
            return None
        dlg = ExportDialog(self.session, self, items=self.export_items, folder=self._last_dir,
                           file_name="comparison.mp4", camera=self.camera, pane_size=(480, 480),
                           side_by_side=True, triangles=self.triangles,
                           title="Export comparison")
        dlg.show()
        self._export = dlg
        return dlg

    # -- panes -----------------------------------------------------------------------------
    def _add_pane(self, model: PaneModel) -> None:
        i = len(self.panes)
        self.panes.append(model)
        w = _PaneWidget(model, i, self)
        self.widgets.append(w)
        self.buttons.addButton(w.radio, i)
        w.radio.toggled.connect(lambda on, m=model: on and self.select_pane(self.panes.index(m)))
        w.remove_btn.clicked.connect(lambda _c=False, m=model: self.remove_pane(self.panes.index(m)))
        self.grid.addWidget(w, 1)
        if i > 0:   # one camera object for all panes
            w.view.plotter.renderer.camera = self.widgets[0].view.plotter.renderer.camera
            w.view.set_camera(self.camera)
        self._observe_interaction(w)
        if i == 0 or self.selected >= len(self.panes):
            self.select_pane(0)
        else:
            self.widgets[self.selected].set_selected(True)
            w.set_selected(False)
        self._refresh_overlay()
        self.render_all()
        self.panesChanged.emit()

    def _observe_interaction(self, w: _PaneWidget) -> None:
        def others(*_a) -> None:
            for o in self.widgets:
                if o is not w:
                    o.view.plotter.renderer.ResetCameraClippingRange()
                    o.view.plotter.render()

        iren = w.view.plotter.iren
        if iren is not None:
            for ev in ("InteractionEvent", "EndInteractionEvent"):
                iren.add_observer(ev, others)

    def remove_pane(self, index: int) -> None:
        """Remove pane ``index`` (the main pane 0 stays)."""
        if index <= 0 or index >= len(self.panes):
            return
        w = self.widgets.pop(index)
        self.panes.pop(index)
        self.buttons.removeButton(w.radio)
        w.close_pane()
        w.setParent(None)
        w.deleteLater()
        for j, o in enumerate(self.widgets):
            o.set_color(PANE_COLORS[j % len(PANE_COLORS)])
        self.select_pane(min(self.selected if self.selected != index else 0, len(self.panes) - 1))
        self._refresh_overlay()
        self.panesChanged.emit()

    def select_pane(self, index: int) -> None:
        """Select pane ``index``: the key-address panel below follows it."""
        if not 0 <= index < len(self.panes):
            return
        self.selected = index
        for j, w in enumerate(self.widgets):
            w.set_selected(j == index)
        self._rebind_internals()
        self.paneSelected.emit(index)

    def _rebind_internals(self) -> None:
        from app.panels import KeyAddressPanel

        if self._internals is not None:
            self._internals.detach()
            self._internals.setParent(None)
            self._internals.deleteLater()
            self._internals = None
        model = self.panes[self.selected]
        if model.has_internals:
            self._internals = KeyAddressPanel(model, self.internals_host)
            self.internals_lay.addWidget(self._internals, 1)
            self.internals_title.setText(f"internals of {model.name}")
        else:
            self.internals_title.setText(f"{model.name}: ground truth has no internals")

    def _refresh_overlay(self) -> None:
        self.overlay.set_panes(self.panes, [w.color for w in self.widgets])

    def set_camera(self, preset: str) -> None:
        """Camera preset for all panes (one shared camera)."""
        self.camera = preset
        if self.widgets:
            self.widgets[0].view.set_camera(preset)
        self.render_all()

    def render_all(self) -> None:
        for w in self.widgets:
            w.view.plotter.renderer.ResetCameraClippingRange()
            w.view.plotter.render()

    def pane_frames(self) -> list[int]:
        """The frame index each pane shows now."""
        return [p.frame for p in self.panes]

    # -- main session events ---------------------------------------------------------------
    def _on_main_frame(self, frame: int) -> None:
        for p in self.panes:
            p.sync(frame)

    def _on_main_result(self, result) -> None:
        s = self.session
        if not self.panes:
            self._add_pane(PaneModel(s, self._main_name(), result, s.engine, kind="main",
                                     features=s.features, audio_path=s.audio_path, audio=s.audio))
            return
        main = self.panes[0]
        new_clip = s.features is not main.features
        main.features, main.audio_path, main.audio = s.features, s.audio_path, s.audio
        main.set_result(result, s.engine)
        if main.name != self._main_name():
            main.name = self._main_name()
            self.widgets[0].radio.setText(main.name)
        if new_clip:   # same-clip panes follow the main clip
            for p in self.panes[1:]:
                if p.kind == "overrides" and s.engine is not None and s.features is not None:
                    self._redecode(p, s.engine, s.features)
        self._refresh_overlay()
        self.panesChanged.emit()

    def _redecode(self, pane: PaneModel, engine: Any, feats: Any) -> None:
        ov = pane.spec_overrides

        def done(result) -> None:
            if pane in self.panes:
                pane.features = feats
                pane.set_result(result, engine)
                self._refresh_overlay()
                self.panesChanged.emit()

        self._submit(f"decoding {pane.name}", lambda: engine.decode(feats, ov), done)

    # -- shutdown --------------------------------------------------------------------------
    def closeEvent(self, ev) -> None:  # noqa: N802
        self.shutdown()
        super().closeEvent(ev)

    def shutdown(self) -> None:
        """Unsubscribe from the session and release the 3D views (idempotent)."""
        if self._closed:
            return
        self._closed = True
        unsubscribe_all(self._unsub)
        if self._internals is not None:
            self._internals.detach()
        for w in self.widgets:
            w.close_pane()


def _describe_overrides(ov: Any) -> str:
    if getattr(ov, "generic", False):
        return "generic memory"
    parts = []
    if getattr(ov, "style_scale", None) is not None:
        parts.append(f"scale {ov.style_scale:.2f}")
    if getattr(ov, "slot_weights", ()):
        parts.append(f"{len(ov.slot_weights)} slot overrides")
    return ", ".join(parts) or "predicted style"


def show_for(window: Any) -> CompareWindow:
    """Open (or raise) the comparison window of a studio ``MainWindow``; it is kept as
    ``window.compare_window`` and fed to the slot inspector's style-weight chart."""
    cw = getattr(window, "compare_window", None)
    if cw is None or cw._closed:
        view = getattr(window, "view", None)
        cw = CompareWindow(window.session, window, runner=getattr(window, "runner", None)
                           or window.session.runner, camera=getattr(view, "camera", "front"))
        window.compare_window = cw
        insp = getattr(window, "inspector", None)
        if insp is not None:
            cw.panesChanged.connect(insp.refresh)
    cw.show()
    cw.raise_()
    cw.activateWindow()
    return cw
