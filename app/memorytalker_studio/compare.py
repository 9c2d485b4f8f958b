"""The comparison window: 2-4 panes, each on its own mesh, on the comparison's own clock.

It draws a :class:`memorytalker.studio.compare.Comparison` (the Qt-free model: which panes
exist, what each shows, the jobs that compute new ones, the length policy, the clock and its
commands): one :class:`PaneView` per :class:`~memorytalker.studio.compare.ComparisonPane`, the
transport and the timeline of :mod:`memorytalker_studio.compare_timeline` (as long as the longest pane; a
ground-truth pane's error curves), the internals panel of the selected pane, and the style
weights of all panes. The comparison's ``frame`` event moves every pane (a shorter one holds
its last frame, marked "ended"); the main window's playhead is its own. Each pane frames its
own mesh with the camera preset; orbiting one turns the others to the same view direction
(:meth:`memorytalker.media.render.FaceScene.set_view_pose`). Errors (a full view, a failed
job) become dialogs and change nothing. "Export comparison" renders
``Comparison.export_items()`` side by side, each pane on its own mesh, with the sound pane's
audio, through :func:`memorytalker.media.export.write_exports` in a worker thread.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtWidgets import (
    QButtonGroup,
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QFileDialog,
    QFormLayout,
    QFrame,
    QHBoxLayout,
    QInputDialog,
    QLabel,
    QLineEdit,
    QMenu,
    QMessageBox,
    QPushButton,
    QRadioButton,
    QSplitter,
    QTabWidget,
    QToolButton,
    QVBoxLayout,
    QWidget,
)

from memorytalker.data.datasets import open_dataset
from memorytalker.errors import MemoryTalkerError
from memorytalker.media.render import CAMERA_PRESETS, PANE_COLORS, FaceScene
from memorytalker.model.inference import InferenceResult, Overrides
from memorytalker.model.release_import import RELEASE_SUFFIX
from memorytalker.studio.compare import Comparison, ComparisonPane
from memorytalker.utils.timeline import frame_text
from memorytalker_studio.actions import ActionRegistry
from memorytalker_studio.compare_timeline import TRANSPORT_ACTIONS, CompareTransport, ErrorTimeline, PaneTimeline
from memorytalker_studio.export_dialog import AudioChoice, ExportDialog
from memorytalker_studio.file_types import AUDIO_FILTER, CHECKPOINT_FILTER, path_row
from memorytalker_studio.help import help_button, install_help
from memorytalker_studio.import_dialog import ImportReleaseDialog
from memorytalker_studio.panels.heatmaps import KeyAddressPanel
from memorytalker_studio.plotkit import MIN_PLOT_HEIGHT, hover, label_every_slot, plain_plot, set_title, unsubscribe_all
from memorytalker_studio.readout import FrameReadout
from memorytalker_studio.view3d import FaceView

if TYPE_CHECKING:
    from memorytalker.data.datasets import TalkingFaceDataset
    from memorytalker.studio.clock import Clock
    from memorytalker.studio.jobs import Runner
    from memorytalker.studio.session import Session

log = logging.getLogger(__name__)

NBSP = "\u00a0"   # inside a read-out's "label value" groups: a narrow pane wraps between groups
ERROR_BAR = dict(n_labels=3, fmt="%.1f", vertical=False, position_x=0.2, position_y=0.03,
                 width=0.6, height=0.07, color="black")


class PaneView(FaceView):
    """The 3D view of one comparison pane; a prediction pane with an
    :class:`~memorytalker.studio.compare.ErrorTrack` is coloured by its per-vertex error (mm)
    through :meth:`FaceView.frame_scalars`."""

    def __init__(self, pane: ComparisonPane, parent: QWidget | None = None, **kw) -> None:
        if pane.errors is not None:
            top = max(1.0, float(np.percentile(pane.errors.per_vertex_mm, 99)))
            kw.update(scalars=True, clim=(0.0, top), scalar_title="error (mm)",
                      scalar_bar_args=ERROR_BAR)
        # the view's session, typed as the pane it is; set first: FaceView's __init__ draws
        # the first frame (frame_scalars, _on_frame)
        self.pane = pane
        super().__init__(pane, parent, **kw)
        self.setMinimumSize(240, 180)      # 4 panes, the timeline and the internals fit 1280x800

    def frame_scalars(self, frame: int) -> np.ndarray | None:
        errors = self.pane.errors             # the pane's: re-computed for a new main model
        return None if errors is None else errors.at(frame)[0]

    def _on_frame(self, frame: int) -> None:
        scene, ended = self.scene, self.pane.ended
        if isinstance(scene, FaceScene) and scene.ended != ended:
            scene.set_ended(ended)            # the "ended" note, as the export draws it
            self._shown = None
        super()._on_frame(frame)


class _PaneWidget(QFrame):
    """Header (select radio, read-out, remove) over the pane's 3D view."""

    def __init__(self, model: ComparisonPane, index: int, owner: CompareWindow) -> None:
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
        head.addWidget(self.remove_btn)
        lay.addLayout(head)
        self.readout = FrameReadout("frame 0000 / 0000   err mean 0.00 max 0.00 mm", self, lines=2)
        self.readout.setStyleSheet("font-family: monospace; font-size: 11px;")
        self.readout.setToolTip("frame index / frame count (\"ended\": the comparison runs past "
                                "this pane's end, which it holds); its mesh; the lip gap (mm, on "
                                "the midline) where the mesh's lip pairs are known; the pane's "
                                "predicted and used style scale and its mean style weight")
        lay.addWidget(self.readout)
        self.view = PaneView(model, self, camera=owner.camera)
        lay.addWidget(self.view, 1)
        self.set_color(PANE_COLORS[index % len(PANE_COLORS)])
        self._unsub = [model.subscribe("frame", lambda f: self.update_readout()),
                       model.subscribe("result", lambda r: self._on_result())]
        self._on_result()

    def set_color(self, color: str) -> None:
        self.color = color
        self.radio.setStyleSheet(f"QRadioButton {{ color: {color}; font-weight: bold; }}")

    def set_selected(self, on: bool) -> None:
        self.radio.setChecked(on)
        self.setStyleSheet(f"QFrame#pane {{ border: 2px solid {self.color if on else '#cccccc'}; }}")

    def _on_result(self) -> None:
        """The pane's style numbers (they change with its result, not per frame)."""
        r = self.model.result
        if isinstance(r, InferenceResult):
            w = np.asarray(r.style_weights, dtype=np.float64)
            nb = NBSP
            self.style_text = (f"   scale{nb}pred{nb}{r.predicted_style_scale:.2f} used{nb}"
                               f"{r.style_scale:.2f}   mean{nb}w_s{nb}{float(w.mean()):.2f}")
        else:
            self.style_text = ""
        self.update_readout()

    def update_readout(self) -> None:
        m = self.model
        nb = NBSP
        if m.ended:
            where = f"ended{nb}at{nb}{m.duration_s:.2f}{nb}s"
        else:
            where = f"{m.frame / m.fps:.2f}{nb}s"
        gap = m.lip_gap_at(m.frame)
        lip = f"lip{nb}gap{nb}{gap:.1f}{nb}mm" if gap is not None else f"lip{nb}gap{nb}n/a"
        text = (f"{frame_text(m.frame, m.n_frames)} {where}   {m.n_vertices}{nb}vertices   "
                f"{lip}{self.style_text}")
        if m.stale:
            text += "   updating for the main window's new clip/model..."
        if m.errors is not None:
            err, lve_v, fve_v = m.errors.at(m.frame)
            nb = NBSP
            text += (f"   err{nb}mean{nb}{float(err.mean()):.2f} max{nb}{float(err.max()):.2f}{nb}mm"
                     f"   LVE{nb}{lve_v:.3g}{nb}m\u00b2  FVE{nb}{fve_v:.3g}{nb}m\u00b2")
        elif m.kind == "ground_truth":
            text += "   ground truth"
        self.readout.setText(text)

    def close_pane(self) -> None:
        unsubscribe_all(self._unsub)
        self.view.close_view()


class StyleOverlay(QWidget):
    """Grouped bars: the used style weight of every slot for each pane (one colour each),
    slots named by their labels (the phones they stand for); panes of models whose slots are
    labelled differently (a release model's "slot k") get their own groups, so bars stand
    side by side only where the labels agree. With ``difference`` on: each other pane's
    weights minus the first pane's, for the panes with the first pane's slots. Hover for the
    values.

    Signals:
        readout(str): the hover read-out line.
    Attributes:
        values: {pane name: (n,) weights}; shown: {pane name: (n,) bars drawn};
        labels: the slot label of every group on the x axis.
    """

    readout = Signal(str)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(0)
        row = QHBoxLayout()
        self.weights_btn = QRadioButton("weights", self)
        self.diff_btn = QRadioButton("difference to the first pane", self)
        self.weights_btn.setChecked(True)
        self.diff_btn.toggled.connect(lambda _on: self._draw())
        row.addWidget(self.weights_btn)
        row.addWidget(self.diff_btn)
        row.addStretch(1)
        lay.addLayout(row)
        self.widget = pg.PlotWidget(self, background="w")
        self.widget.setMinimumHeight(MIN_PLOT_HEIGHT + 20)
        self.plot = plain_plot(self.widget.getPlotItem())
        self.plot.showAxis("top")
        self.plot.setLabel("bottom", "slot")
        self.legend = self.plot.addLegend(offset=(-5, 5), colCount=2, brush=pg.mkBrush(255, 255, 255, 200),
                                          labelTextColor="k")
        lay.addWidget(self.widget, 1)
        self.readout_label = QLabel(" ", self)
        self.readout_label.setStyleSheet("color: #444; font-size: 11px;")
        lay.addWidget(self.readout_label)
        self.readout.connect(lambda t: self.readout_label.setText(t or " "))
        hover(self.plot, self._hover, self.readout.emit)
        self.items: list[pg.BarGraphItem] = []
        self.values: dict[str, np.ndarray] = {}
        self.shown: dict[str, np.ndarray] = {}
        self._panes: list[tuple[str, np.ndarray, str, list[str]]] = []
        self.labels: list[str] = []

    @property
    def difference(self) -> bool:
        return self.diff_btn.isChecked()

    def set_difference(self, on: bool) -> None:
        (self.diff_btn if on else self.weights_btn).setChecked(True)

    def set_panes(self, panes: list[ComparisonPane], colors: list[str]) -> None:
        """Show the weights of ``panes`` (those with internals) in ``colors``, by their
        engines' slot labels."""
        self._panes = []
        for p, c in zip(panes, colors, strict=False):
            if isinstance(p.result, InferenceResult):
                w = np.asarray(p.result.style_weights, dtype=np.float64)
                own = list(getattr(p.engine, "slot_labels", None) or [])
                names = own if len(own) == w.size else [f"slot {i}" for i in range(w.size)]
                self._panes.append((p.name, w, c, names))
        self.values = {name: w for name, w, _c, _l in self._panes}
        self.labels = []
        for *_x, names in self._panes:               # the union, in order of first use
            self.labels += [n for n in names if n not in self.labels]
        # index-labelled slots (a release model's "slot 7") as "#7": 70 groups fit the axis
        label_every_slot(self.plot.getAxis("bottom"), self.plot.getAxis("top"),
                         [f"#{n[5:]}" if n.startswith("slot ") else n for n in self.labels])
        self._draw()

    def _draw(self) -> None:
        for it in self.items:
            self.plot.removeItem(it)
        self.items = []
        self.legend.clear()
        self.shown = {}
        panes = self._panes
        at = {name: i for i, name in enumerate(self.labels)}
        if self.difference:
            base = panes[0] if panes else None
            set_title(self.plot, "Style weights of each pane minus the first pane's"
                      + ("" if base is None or all(p[3] == base[3] for p in panes) else
                         " (panes with the first pane's slots)"), "w_s(pane) \u2212 w_s(pane 1)")
            panes = [] if base is None else [(n, w - base[1], c, names) for n, w, c, names in panes[1:]
                                             if names == base[3]]
        else:
            set_title(self.plot, "Style weights per slot, one colour per pane", "w_s")
        k = max(1, len(panes))
        width = 0.8 / k
        lo, hi = 0.0, 1e-3
        for j, (name, w, c, names) in enumerate(panes):
            self.shown[name] = w
            x = np.array([at[n] for n in names], dtype=np.float64) - 0.4 + width * (j + 0.5)
            item = pg.BarGraphItem(x=x, height=w, width=width * 0.95, brush=c, pen=None)
            self.plot.addItem(item)
            self.legend.addItem(item, name)
            self.items.append(item)
            hi = max(hi, float(w.max(initial=0.0)))
            lo = min(lo, float(w.min(initial=0.0)))
        self.plot.setLabel("left", "difference" if self.difference else "weight")
        self.plot.setXRange(-0.6, max(1, len(self.labels)) - 0.4, padding=0)
        span = max(hi - lo, 1e-3)
        self.plot.setYRange(lo - 0.05 * span, hi + 0.35 * span, padding=0)   # legend room

    def _hover(self, x: float, _y: float) -> str | None:
        g = int(round(x))
        if not self._panes or not 0 <= g < len(self.labels):
            return None
        label = self.labels[g]
        parts = []
        for name, _w, _c, names in self._panes:
            if name in self.shown and label in names:
                v = self.shown[name][names.index(label)]
                parts.append(f"{name} {v:+.3f}" if self.difference else f"{name} {v:.3f}")
        return f"slot {label}:  " + "   ".join(parts) if parts else None


class _DatasetPicker(QDialog):
    """Dataset root + split + sequence id (FaceFormer layout or synthetic corpus)."""

    def __init__(self, parent: QWidget, folder: str) -> None:
        super().__init__(parent)
        self.setWindowTitle("Prediction vs ground truth")
        self.dataset: TalkingFaceDataset | None = None
        form = QFormLayout(self)
        self.root_edit = QLineEdit(folder, self)
        form.addRow("dataset folder", path_row(self.root_edit, self._browse))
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
        try:
            ds = open_dataset(self.root_edit.text(), self.split_combo.currentText(), check_audio=False)
        except MemoryTalkerError as err:
            self.note.setText(str(err))
            return
        self.dataset = ds
        self.seq_combo.clear()
        self.seq_combo.addItems([info.id for info in ds.infos])
        note = f"{len(ds)} sequences, {ds.n_vertices} vertices, {ds.fps:g} fps"
        if ds.skipped:
            note += (f"\nskipped {len(ds.skipped)}: " + "; ".join(ds.skipped[:3])
                     + (" ..." if len(ds.skipped) > 3 else ""))
        self.note.setText(note)


# --------------------------------------------------------------------------------------------
# the window
# --------------------------------------------------------------------------------------------
class CompareWindow(QWidget):
    """The comparison window (a top-level tool window of the studio).

    Args:
        session: the main Session: its result is the main pane, its model and clip are what
            new panes start from.
        parent: the main window (optional).
        runner: where encode/decode jobs run (default ``session.runner``).
        clock: the comparison's playback clock (default: see
            :class:`~memorytalker.studio.compare.Comparison`).
    Attributes:
        model: the :class:`~memorytalker.studio.compare.Comparison` it draws (``panes``,
            ``add_audio``, ``add_overrides``, ``add_checkpoint``, ``add_dataset_sequence``,
            ``add_source``, ``play``, ``seek``, ``set_sound``, ...; the window's methods of those
            names forward to it).
        commands: the window's ``compare.*`` actions (its transport and their keys).
        transport, timeline: the :mod:`memorytalker_studio.compare_timeline` widgets.
        errors: every error message shown.
    Signals:
        paneSelected(int): the selected pane changed (the internals follow it).
        panesChanged(): a pane was added or removed, or a pane's result changed.
    """

    paneSelected = Signal(int)
    panesChanged = Signal()

    def __init__(self, session: Session, parent: QWidget | None = None, *, runner: Runner | None = None,
                 camera: str = "front", clock: Clock | None = None) -> None:
        super().__init__(parent, Qt.WindowType.Window)
        self.setWindowTitle("MemoryTalker Studio - Compare")
        self.session = session
        self.camera = camera
        self.widgets: list[_PaneWidget] = []
        self.selected = 0
        self.errors: list[str] = []
        self.notices: list[str] = []
        self._closed = False
        self.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)   # closed windows are freed
        self._last_dir = str(Path.cwd())
        self._internals: KeyAddressPanel | None = None     # the selected pane's key addresses
        self.model = Comparison(session, runner, clock=clock)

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
                       lambda: self.add_overrides(Overrides(generic=True), "generic memory"))
        menu.addAction("Another checkpoint (any mesh, or a release .pth)...", self._add_checkpoint_dialog)
        menu.addAction("Dataset sequence: prediction vs ground truth...", self._add_dataset_dialog)
        menu.addAction("Dataset sequence: ground truth only...",
                       lambda: self._add_dataset_dialog(ground_truth_only=True))
        menu.addAction("The main window's clip", self.model.add_main)
        self.add_btn.setMenu(menu)
        bar.addWidget(self.add_btn)
        self.camera_combo = QComboBox(self)
        for name, preset in CAMERA_PRESETS.items():
            self.camera_combo.addItem(preset.title, name)
        self.camera_combo.setCurrentIndex(max(0, self.camera_combo.findData(camera)))
        self.camera_combo.currentIndexChanged.connect(
            lambda i: self.set_camera(self.camera_combo.itemData(i)))
        self.camera_combo.setToolTip("each pane frames its own mesh; orbiting one turns the "
                                     "others to the same view direction")
        bar.addWidget(QLabel("camera (linked view):", self))
        bar.addWidget(self.camera_combo)
        self.sound_combo = QComboBox(self)
        self.sound_combo.setToolTip("the pane whose audio plays (and is the export's sound track)")
        self.sound_combo.currentIndexChanged.connect(self._sound_chosen)
        bar.addWidget(QLabel("sound:", self))
        bar.addWidget(self.sound_combo)
        self.export_btn = QPushButton("Export comparison...", self)
        self.export_btn.clicked.connect(self.export_dialog)
        bar.addWidget(self.export_btn)
        bar.addStretch(1)
        self.status = QLabel("", self)
        bar.addWidget(self.status)
        bar.addWidget(help_button("compare", self))
        install_help(self, "compare")
        lay.addLayout(bar)

        self.commands = ActionRegistry(self)
        m = self.model
        commands: dict[str, Callable[..., object]] = {"compare.home": m.home, "compare.back": lambda: m.step(-1),
                    "compare.play": m.toggle_play, "compare.forward": lambda: m.step(1),
                    "compare.end": m.end, "compare.loop": m.set_loop}
        for aid, _text, title, keys, tip in TRANSPORT_ACTIONS:
            shown = ", ".join(keys)
            self.commands.add(aid, title, commands[aid], keys=keys, checkable=aid == "compare.loop",
                             tip=f"{title} ({shown})" + (f": {tip}" if tip else ""))
        self.commands.add("compare.back10", "Back 10 Frames", lambda: m.step(-10), keys="Shift+Left")
        self.commands.add("compare.forward10", "Forward 10 Frames", lambda: m.step(10), keys="Shift+Right")
        self.space_action = self.commands["compare.play"]      # memorytalker_studio.window._SpaceFilter: Space here

        self.splitter = QSplitter(Qt.Orientation.Vertical, self)
        self.top = QWidget(self.splitter)
        top = QVBoxLayout(self.top)
        top.setContentsMargins(0, 0, 0, 0)
        top.setSpacing(2)
        self.grid_host = QWidget(self.top)
        self.grid = QHBoxLayout(self.grid_host)
        self.grid.setContentsMargins(0, 0, 0, 0)
        self.grid.setSpacing(4)
        top.addWidget(self.grid_host, 1)
        self.transport = CompareTransport(m, self.commands, self.top)
        top.addWidget(self.transport)
        self.timeline = PaneTimeline(m, lambda i: PANE_COLORS[i % len(PANE_COLORS)], self.top)
        top.addWidget(self.timeline)
        self.bottom = QSplitter(Qt.Orientation.Horizontal, self.splitter)
        self.internals_host = QWidget(self.bottom)
        self.internals_lay = QVBoxLayout(self.internals_host)
        self.internals_lay.setContentsMargins(0, 0, 0, 0)
        self.internals_title = QLabel("", self.internals_host)
        self.internals_lay.addWidget(self.internals_title)
        self.tabs = QTabWidget(self.bottom)          # style weights | error over time
        self.overlay = StyleOverlay(self.tabs)
        self.tabs.addTab(self.overlay, "style weights")
        self.error_plot = ErrorTimeline(m, lambda i: PANE_COLORS[i % len(PANE_COLORS)], self.tabs)
        self.tabs.addTab(self.error_plot, "error vs ground truth")
        self.bottom.setStretchFactor(0, 3)
        self.bottom.setStretchFactor(1, 2)
        self.splitter.setStretchFactor(0, 3)
        self.splitter.setStretchFactor(1, 1)
        lay.addWidget(self.splitter, 1)
        self.buttons = QButtonGroup(self)
        self.buttons.setExclusive(True)
        self.timer = QTimer(self)               # drives the comparison's clock while it plays
        self.timer.setInterval(10)
        self.timer.timeout.connect(m.tick)

        self._unsub: list[Callable[[], None]] = [
            m.subscribe("added", self._on_added),
            m.subscribe("removed", self._on_removed),
            m.subscribe("changed", lambda _: self._on_changed()),
            m.subscribe("busy", self._on_busy),
            m.subscribe("error", self._error),
            m.subscribe("notice", self._notice),
            m.subscribe("sound", lambda _i: self._refresh_sound()),
            m.subscribe("playing", self._on_playing),
            m.subscribe("loop", self._on_loop),
            m.subscribe("status", self._notice)]
        for pane in m.panes:
            self._on_added(pane)
        self._refresh_sound()
        self._sized = False
        self.resize(1500, 900)

    # -- transport -------------------------------------------------------------------------
    def _on_playing(self, playing: bool) -> None:
        self.commands["compare.play"].setText("Pause" if playing else "Play/Pause")
        self.transport.buttons["compare.play"].setText("\u275a\u275a" if playing else "\u25b6")
        self.timer.start() if playing else self.timer.stop()

    def _on_loop(self, state) -> None:
        act = self.commands["compare.loop"]
        if act.isChecked() != bool(state[0]):
            act.blockSignals(True)
            act.setChecked(bool(state[0]))
            act.blockSignals(False)

    def _refresh_sound(self) -> None:
        """The sound choices (every pane with audio, "no sound") and the current one."""
        c = self.sound_combo
        c.blockSignals(True)
        c.clear()
        for i, p in enumerate(self.panes):
            if p.audio is not None or p.audio_path is not None:
                c.addItem(f"pane {i + 1}: {p.name}", i)
        c.addItem("no sound", None)
        c.setCurrentIndex(max(0, c.findData(self.model.sound)))
        c.blockSignals(False)

    def _sound_chosen(self, i: int) -> None:
        if i >= 0:
            self.model.set_sound(self.sound_combo.itemData(i))

    # -- the model's commands and state (one place: memorytalker.studio.compare) -------------
    @property
    def panes(self) -> list[ComparisonPane]:
        return self.model.panes

    @property
    def idle(self) -> bool:
        return self.model.idle

    @property
    def closed(self) -> bool:
        """Shut down (closed by the user or with the main window): Tools > Compare makes a
        new one."""
        return self._closed

    def add_source(self, *args, **kw) -> bool:
        return self.model.add_source(*args, **kw)

    def add_audio(self, path: str | Path, overrides: Overrides | None = None) -> None:
        self.model.add_audio(path, overrides)

    def add_overrides(self, overrides: Overrides, name: str | None = None) -> None:
        self.model.add_overrides(overrides, name)

    def add_checkpoint(self, path: str | Path, release: dict | None = None) -> None:
        self.model.add_checkpoint(path, release)

    def add_dataset_sequence(self, root: str | Path, split: str, sequence_id: str, *,
                             kind: str = "auto", dataset: TalkingFaceDataset | None = None,
                             ground_truth_only: bool = False) -> None:
        self.model.add_dataset_sequence(root, split, sequence_id, kind=kind, dataset=dataset,
                                        ground_truth_only=ground_truth_only)

    def remove_pane(self, index: int) -> None:
        """Remove pane ``index`` (the main pane too: "Add pane > The main window's clip"
        brings it back)."""
        self.model.remove(index)

    def results(self) -> dict[str, InferenceResult]:
        """``{pane name: InferenceResult}`` of the panes that have internals."""
        return self.model.results()

    def pane_frames(self) -> list[int]:
        """The frame index each pane shows now."""
        return self.model.frames()

    # -- errors ------------------------------------------------------------------------------
    def _error(self, msg: str) -> None:
        self.errors.append(str(msg))
        self.status.setText(f"error: {msg}")
        QMessageBox.critical(self, "Compare", str(msg))

    def _on_busy(self, label: str) -> None:
        # when jobs end, the last notice (what changed after the main window's new clip or
        # model) stays on screen
        self.status.setText(f"{label}..." if label else (self.notices[-1] if self.notices else ""))

    def _notice(self, msg: str) -> None:
        """What changed when the main window opened another clip or checkpoint."""
        self.notices.append(str(msg))
        self.status.setText(str(msg))
        self.status.setToolTip(str(msg))
        for w in self.widgets:
            w.update_readout()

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
            self.add_overrides(Overrides(style_scale=float(value)), f"scale {value:.2f}")

    def _add_checkpoint_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Compare with checkpoint", self._last_dir, CHECKPOINT_FILTER)
        if not path:
            return
        self._last_dir = str(Path(path).parent)
        if Path(path).suffix.lower() == RELEASE_SUFFIX:  # a release .pth: ask for dataset and template
            dlg = ImportReleaseDialog(path, self, start_dir=self._last_dir)
            if dlg.exec() == dlg.DialogCode.Accepted:
                self.add_checkpoint(path, dlg.values())
            return
        self.add_checkpoint(path)

    def _add_dataset_dialog(self, ground_truth_only: bool = False) -> None:
        dlg = _DatasetPicker(self, self._last_dir)
        if ground_truth_only:
            dlg.setWindowTitle("Ground truth of a dataset sequence")
        if dlg.exec() and dlg.dataset is not None and dlg.seq_combo.currentText():
            self._last_dir = dlg.root_edit.text()
            self.add_dataset_sequence(dlg.root_edit.text(), dlg.split_combo.currentText(),
                                      dlg.seq_combo.currentText(), dataset=dlg.dataset,
                                      ground_truth_only=ground_truth_only)

    def audio_choices(self) -> list[AudioChoice]:
        """The sound tracks an export can use: ``(label, path, samples)`` per pane with audio."""
        out = []
        for i, p in enumerate(self.panes, start=1):
            if p.audio is not None or (p.audio_path is not None and Path(p.audio_path).is_file()):
                out.append((f"pane {i}: {p.name}", p.audio_path, p.audio))
        return out

    def export_folder(self) -> str:
        """Where exports go by default: the main window's last export folder, else home."""
        owner = self.parent()
        if owner is not None and hasattr(owner, "_last_dir"):
            return owner._last_dir("export")
        return str(Path.home())

    def export_dialog(self) -> ExportDialog | None:
        """Open the (non-modal) export dialog for the panes side by side, pane order."""
        if len(self.panes) < 1:
            self._error("nothing to export")
            return None
        choices = self.audio_choices()
        dlg = ExportDialog(self.session, self, items=self.model.export_items,
                           folder=self.export_folder(), file_name="comparison.mp4",
                           camera=self.camera, pane_size=(480, 480), side_by_side=True,
                           triangles=self.model.triangles, audio_choices=choices,
                           title="Export comparison", comparison=self.model,
                           pending=lambda: not self.model.idle or any(p.stale for p in self.panes))
        sound = self.model.sound                # the sound the window plays, as it plays it
        labels = [c[0] for c in choices]
        want = f"pane {sound + 1}: {self.panes[sound].name}" if sound is not None else None
        if dlg.audio_combo is not None:                # a side-by-side export: it has one
            dlg.audio_combo.setCurrentIndex(labels.index(want) if want in labels else len(labels))
        dlg.accepted.connect(lambda: self._remember_export(dlg))
        dlg.show()
        self._export = dlg
        return dlg

    def _remember_export(self, dlg: ExportDialog) -> None:
        owner = self.parent()
        if dlg.output_path is not None and owner is not None and hasattr(owner, "settings"):
            owner.settings.setValue("folders/export", str(Path(dlg.output_path).parent))

    # -- pane widgets ----------------------------------------------------------------------
    def _on_added(self, model: ComparisonPane) -> None:
        i = self.panes.index(model)               # the main pane comes back at the front
        selected = self.widgets[self.selected].model if self.widgets else None
        w = _PaneWidget(model, i, self)
        self.widgets.insert(i, w)
        self.buttons.addButton(w.radio)
        w.radio.toggled.connect(lambda on, m=model: self._radio_toggled(on, m))
        w.remove_btn.clicked.connect(lambda _c=False, m=model: self.remove_pane(self.panes.index(m)))
        self.grid.insertWidget(i, w, 1)
        for j, o in enumerate(self.widgets):
            o.set_color(PANE_COLORS[j % len(PANE_COLORS)])
        first, scene = self.widgets[0].view.scene, w.view.scene
        if self.widgets[0] is not w and isinstance(first, FaceScene) and isinstance(scene, FaceScene):
            scene.set_view_pose(first.view_pose())   # its own mesh, the others' view
        self._observe_interaction(w)
        if selected is None:
            self.select_pane(0)
        else:                                  # the same pane stays selected (and bound)
            self.selected = self.panes.index(selected)
            for j, o in enumerate(self.widgets):
                o.set_selected(j == self.selected)
        self._refresh_overlay()
        self._refresh_sound()
        if model.kind == "ground_truth":
            self.tabs.setCurrentWidget(self.error_plot)   # the error over time against it
        self.render_all()
        self.panesChanged.emit()

    def _radio_toggled(self, on: bool, model: ComparisonPane) -> None:
        if on:
            self.select_pane(self.panes.index(model))

    def _on_removed(self, index: int) -> None:
        w = self.widgets.pop(index)
        self.buttons.removeButton(w.radio)
        w.close_pane()
        w.setParent(None)
        w.deleteLater()
        for j, o in enumerate(self.widgets):
            o.set_color(PANE_COLORS[j % len(PANE_COLORS)])
        # the same pane stays selected: one to the left moves it down by one
        selected = 0 if self.selected == index else self.selected - (index < self.selected)
        if self.panes:
            self.select_pane(min(selected, len(self.panes) - 1))
        else:
            self._clear_internals()
            self.internals_title.setText("no panes: Add pane > ...")
        self._refresh_overlay()
        self._refresh_sound()
        self.panesChanged.emit()

    def _on_changed(self) -> None:
        for w, p in zip(self.widgets, self.panes, strict=False):
            w.radio.setText(p.name)
        self._refresh_overlay()
        self._refresh_sound()
        self.panesChanged.emit()

    def follow_view(self, w: _PaneWidget) -> None:
        """Turn every other pane to pane ``w``'s view direction (zoom and pan relative to
        each one's own framing of its own mesh)."""
        scene = w.view.scene
        if not isinstance(scene, FaceScene):       # a point cloud has no view pose to follow
            return
        pose = scene.view_pose()
        for o in self.widgets:
            other = o.view.scene
            if o is not w and isinstance(other, FaceScene):
                other.set_view_pose(pose)
                o.view.plotter.render()

    def _observe_interaction(self, w: _PaneWidget) -> None:
        """Orbiting, zooming or panning one pane turns the others (:meth:`follow_view`)."""
        iren = w.view.plotter.iren
        if iren is not None:
            for ev in ("InteractionEvent", "EndInteractionEvent"):
                iren.add_observer(ev, lambda *_a, w=w: self.follow_view(w))

    def select_pane(self, index: int) -> None:
        """Select pane ``index``: the key-address panel below follows it."""
        if not 0 <= index < len(self.panes):
            return
        self.selected = index
        for j, w in enumerate(self.widgets):
            w.set_selected(j == index)
        self._rebind_internals()
        self.paneSelected.emit(index)

    def _clear_internals(self) -> None:
        if self._internals is not None:
            self._internals.detach()
            self._internals.setParent(None)
            self._internals.deleteLater()
            self._internals = None

    def _rebind_internals(self) -> None:
        self._clear_internals()
        model = self.panes[self.selected]
        if model.has_internals:
            internals = KeyAddressPanel(model, self.internals_host, own_readout=True,
                                        on_slot=self._inspect_slot)
            self._internals = internals
            self.internals_lay.addWidget(internals, 1)
            self.internals_title.setText(f"internals of {model.name}")
        else:
            self.internals_title.setText(f"{model.name}: ground truth has no internals")

    def _refresh_overlay(self) -> None:
        self.overlay.set_panes(self.panes, [w.color for w in self.widgets])

    def _inspect_slot(self, slot: int) -> None:
        """A click on a key-address row: open that slot in the main window's inspector."""
        owner = self.parent()
        if owner is not None and hasattr(owner, "inspect_slot"):
            owner.inspect_slot(slot)

    def set_camera(self, preset: str) -> None:
        """Camera preset for all panes, each framed on its own mesh."""
        self.camera = preset
        for w in self.widgets:
            w.view.set_camera(preset)
        self.render_all()

    def render_all(self) -> None:
        for w in self.widgets:
            w.view.plotter.renderer.ResetCameraClippingRange()
            w.view.plotter.render()

    def showEvent(self, ev) -> None:  # noqa: N802
        super().showEvent(ev)
        if not self._sized:        # the faces get most of the height, the plots the rest
            self._sized = True
            h = max(1, self.splitter.height())
            self.splitter.setSizes([int(0.55 * h), h - int(0.55 * h)])

    # -- shutdown --------------------------------------------------------------------------
    def closeEvent(self, ev) -> None:  # noqa: N802
        self.shutdown()
        super().closeEvent(ev)

    def shutdown(self) -> None:
        """Stop following the session and release the 3D views (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.timer.stop()
        unsubscribe_all(self._unsub)
        for part in (self.transport, self.timeline, self.error_plot):
            part.detach()
        self.model.close()
        if self._internals is not None:
            self._internals.detach()
        for pane in self.widgets:
            pane.close_pane()

