"""Memory-slot inspector: what does memory slot ``k`` mean?

For the main session's current clip the inspector shows, for one slot (the session's
selected slot: pick it here, in the Style panel, or click a key-address row or a style
bar; :meth:`SlotInspector.show_slot` from code):

* its activation over time, the key address ``K[:, k]`` (T,), with the playhead and the
  runs where it is the top slot shaded (click to seek; hover for frame, time and value);
* the frames and phones where it is the top slot: phone counts from the clip's phone
  timings when the audio is a synthetic-corpus / dataset utterance or has a
  ``CLIP.phones.json`` sidecar (or phones given with :meth:`SlotInspector.set_phones`);
  else, for a model whose slots are not phones (a motion-trained head, a release model),
  the phones the bundled phone recogniser hears in the same clip
  (:func:`memorytalker.model.recogniser.recognised_phones`, in a worker);
  and the list of top-slot time segments;
* its style weight ``w_s[k]`` (predicted / used) across the loaded clips: the main clip plus
  whatever ``results_provider`` returns (the comparison panes);
* every slot's effect on the lips (mm, signed: opens or closes, and the memory row's part)
  and the face region it moves most, in a table ranked by a choice of
  :data:`memorytalker.studio.inspection.RANKINGS` or by a face region ("which slot closes
  the lips?"; :func:`memorytalker.studio.inspection.slot_effects`, in a worker, once per clip
  and overrides); the selected slot's effect also in the clip itself, at its top frames with
  its weight as used and 0 (:func:`memorytalker.studio.inspection.clip_lip_effect`);
* what it moves: the mesh the decoder makes from that slot alone
  (:func:`memorytalker.studio.inspection.slot_alone_mesh`, computed off the GUI thread and
  cached per slot, clip and overrides), in a small 3D view (front, side or three-quarter)
  coloured by displacement (mm; per slot or one fixed scale for every slot), with arrows for
  the motion direction, the neutral face's outline, and the face regions it moves most
  named (:func:`memorytalker.studio.inspection.region_motion`).

All analysis lives in :mod:`memorytalker.studio.inspection`; this module only draws it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyqtgraph as pg
import pyvista as pv
from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QAbstractItemView,
    QCheckBox,
    QComboBox,
    QDoubleSpinBox,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QPlainTextEdit,
    QSplitter,
    QTableWidget,
    QTableWidgetItem,
    QTabWidget,
    QVBoxLayout,
    QWidget,
)
from vtkmodules.vtkRenderingCore import vtkRenderer

from memorytalker.media.render import FaceScene, setup_scene
from memorytalker.model.recogniser import recognised_phones
from memorytalker.phonetics.phones import PHONES
from memorytalker.studio.inspection import (
    RANKINGS,
    ClipLipEffect,
    SlotEffect,
    SlotMotion,
    clip_lip_effect,
    motion_arrows,
    phones_for_audio,
    phones_for_slot,
    rank_slots,
    region_motion,
    slot_activation,
    slot_alone_mesh,
    slot_effects,
    slot_style_weights,
    top_slot_frames,
    top_slot_segments,
)
from memorytalker.utils.timeline import frame_text
from memorytalker_studio.covered import gate_frames
from memorytalker_studio.help import help_button, install_help
from memorytalker_studio.plotkit import MIN_PLOT_HEIGHT, hover, plain_plot, set_title, slot_name, unsubscribe_all
from memorytalker_studio.vtk_widget import RasterPlotter

if TYPE_CHECKING:
    from memorytalker.model.inference import InferenceResult
    from memorytalker.studio.jobs import Runner
    from memorytalker.studio.session import Session

Phones = list[tuple[str, float, float]] | np.ndarray
"""A clip's phones: ``[(phone, start_s, end_s)]`` timings or a (T,) phone index per frame."""
AloneComputed = tuple[SlotMotion, SlotEffect, ClipLipEffect | None]
"""One slot alone: its mesh, its effect on the lips, its lip effect in this clip."""

log = logging.getLogger(__name__)

PLAYHEAD_PEN = pg.mkPen("#d62728", width=2)
MAX_SEGMENTS_DRAWN = 200
DEFAULT_FIXED_MM = 10.0
ARROW_MM = 25.0     # the longest arrow is drawn this long (mm), whatever the slot moves
VIEWS = (("front", "front"), ("side", "side"), ("three_quarter", "three-quarter"))


def _short(name: str, n: int = 14) -> str:
    return name if len(name) <= n else name[:n - 1] + "\u2026"


class SlotInspector(QWidget):
    """The inspector widget (a dock or a tool window).

    Args:
        session: the main Session (result, features, engine, frame, selected slot).
        parent: parent widget.
        runner: where the slot-alone decode runs (default ``session.runner``).
        results_provider: ``() -> {clip name: InferenceResult}`` of other loaded clips
            (e.g. ``CompareWindow.results``) for the style-weight chart.
    Signals:
        slotChanged(int): the inspected slot changed.
        aloneReady(int): the slot-alone mesh of that slot is on screen.
        readout(str): the hover read-out line.
    Attributes:
        slot: the inspected slot; activation: (T,) what the curve shows; alone: the
        current :class:`memorytalker.studio.inspection.SlotMotion` (None while computing);
        regions: ``[(region, max_mm, mean_mm)]`` it moves most; clim: the colour range (mm);
        arrows_actor: the motion arrows (None when off).
    """

    slotChanged = Signal(int)
    aloneReady = Signal(int)
    readout = Signal(str)

    def __init__(self, session: Session, parent: QWidget | None = None, *, runner: Runner | None = None,
                 results_provider: Callable[[], dict[str, InferenceResult]] | None = None) -> None:
        super().__init__(parent)
        self.session = session
        self.runner = runner if runner is not None else session.runner
        self.results_provider = results_provider
        self.slot = int(getattr(session, "slot", 0))
        self.activation = np.zeros(0, np.float32)
        self.alone: SlotMotion | None = None
        self.regions: list[tuple[str, float, float]] = []
        self.clim = (0.0, 1.0)
        self.phones: Phones | None = None
        self._phones_given = False
        self._recognised: dict[tuple, np.ndarray] = {}     # (audio id, T, fps) -> (T,) labels
        self._recognised_pending: set[tuple] = set()
        self._cache: dict[tuple, AloneComputed] = {}     # the slot-alone results by _alone_key
        self._wanted: tuple | None = None
        self.pending = 0
        self._scene: FaceScene | None = None
        self._scene_key: tuple | None = None
        self._overlay: vtkRenderer | None = None    # the VTK layer the arrows are drawn in
        self.arrows_actor: pv.Actor | None = None
        self._closed = False
        self._regions: list[pg.LinearRegionItem] = []
        self.weights: dict[str, tuple[float, float]] = {}
        self.effect: SlotEffect | None = None            # of the inspected slot (None while computing)
        self.clip_effect: ClipLipEffect | None = None    # its effect in this clip (None: no lip pairs)
        self.effects: list[SlotEffect] | None = None     # every slot's, the table's rows
        self._effects_key: tuple | None = None

        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 2, 4, 2)
        lay.setSpacing(2)
        top = QHBoxLayout()
        top.addWidget(QLabel("slot", self))
        self.slot_combo = QComboBox(self)
        self.slot_combo.setFocusPolicy(Qt.FocusPolicy.TabFocus)
        self.slot_combo.setAccessibleName("inspected slot")
        self.slot_combo.setToolTip("the selected slot (the Style panel shows the same one)")
        self.slot_combo.currentIndexChanged.connect(self._combo_changed)
        top.addWidget(self.slot_combo)
        self.summary = QLabel("", self)
        self.summary.setWordWrap(True)
        top.addWidget(self.summary, 1)
        top.addWidget(help_button("inspector", self))
        lay.addLayout(top)

        split = QSplitter(Qt.Orientation.Horizontal, self)
        split.setChildrenCollapsible(False)
        left = QWidget(split)
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 0, 0)
        self.glw = pg.GraphicsLayoutWidget(left)
        self.glw.setMinimumHeight(2 * MIN_PLOT_HEIGHT)
        self.glw.setMinimumWidth(200)
        self.act_plot = plain_plot(self.glw.addPlot(row=0, col=0))
        self.act_plot.setLabel("bottom", "frame")
        self.act_plot.setLabel("left", "K")
        self.curve = self.act_plot.plot(pen=pg.mkPen("#3b6ea5", width=1.5))
        self.playhead = pg.InfiniteLine(0, angle=90, pen=PLAYHEAD_PEN, movable=False)
        self.playhead.setZValue(10)
        self.act_plot.addItem(self.playhead)
        self.act_plot.scene().sigMouseClicked.connect(self._clicked)
        self.w_plot = plain_plot(self.glw.addPlot(row=1, col=0))
        self.w_plot.setLabel("left", "w_s")
        self.pred_bars = pg.BarGraphItem(x=[], height=[], width=0.8, brush="#c8c8c8", pen="#888888")
        self.used_bars = pg.BarGraphItem(x=[], height=[], width=0.45, brush="#3b6ea5", pen=None)
        self.w_plot.addItem(self.pred_bars)
        self.w_plot.addItem(self.used_bars)
        self.glw.ci.layout.setRowStretchFactor(0, 1)
        self.glw.ci.layout.setRowStretchFactor(1, 1)
        hover(self.act_plot, self._hover_activation, self.readout.emit)
        hover(self.w_plot, self._hover_weight, self.readout.emit)
        ll.addWidget(self.glw, 3)
        self.tabs = QTabWidget(left)
        self.tabs.setMinimumHeight(90)
        self.text = QPlainTextEdit(self.tabs)
        self.text.setReadOnly(True)
        self.text.setMaximumBlockCount(400)
        self.text.setStyleSheet("font-family: monospace; font-size: 11px;")
        self.text.setAccessibleName("this slot's phones and segments")
        self.tabs.addTab(self.text, "this slot")
        self.tabs.addTab(self._build_table(self.tabs), "all slots: lips, regions")
        self.tabs.currentChanged.connect(lambda _i: self._request_effects())
        ll.addWidget(self.tabs, 1)

        right = QWidget(split)
        rl = QVBoxLayout(right)
        rl.setContentsMargins(0, 0, 0, 0)
        rl.setSpacing(1)
        rl.addWidget(QLabel("<b>What this slot moves</b> (the decoder, this slot alone)", right))
        opts = QHBoxLayout()
        self.view_combo = QComboBox(right)
        self.view_combo.setAccessibleName("camera of the slot-alone view")
        self.view_combo.setMaximumWidth(120)
        for key, title in VIEWS:
            self.view_combo.addItem(title, key)
        self.view_combo.setToolTip("camera of this view (side: see the jaw and lips move)")
        self.view_combo.currentIndexChanged.connect(lambda i: self.set_view(self.view_combo.itemData(i)))
        opts.addWidget(self.view_combo)
        self.arrows_box = QCheckBox("arrows", right)
        self.arrows_box.setChecked(True)
        self.arrows_box.setToolTip(f"which way the vertices move (the longest arrow drawn "
                                   f"{ARROW_MM:g} mm long)")
        self.arrows_box.toggled.connect(lambda _on: self._redraw_alone())
        opts.addWidget(self.arrows_box)
        self.outline_box = QCheckBox("outline", right)
        self.outline_box.setChecked(True)
        self.outline_box.setToolTip("the neutral face's outline (grey), for reference")
        self.outline_box.toggled.connect(lambda _on: self._redraw_alone())
        opts.addWidget(self.outline_box)
        opts.addStretch(1)
        rl.addLayout(opts)
        scale = QHBoxLayout()
        self.fixed_box = QCheckBox("fixed scale, 0 to", right)
        self.fixed_box.setToolTip("one colour scale for every slot, so slots compare; "
                                  "off: each slot's own maximum")
        self.fixed_box.toggled.connect(lambda _on: self._redraw_alone())
        scale.addWidget(self.fixed_box)
        self.fixed_spin = QDoubleSpinBox(right)
        self.fixed_spin.setRange(0.1, 100.0)
        self.fixed_spin.setDecimals(1)
        self.fixed_spin.setValue(DEFAULT_FIXED_MM)
        self.fixed_spin.setSuffix(" mm")
        self.fixed_spin.setKeyboardTracking(False)
        self.fixed_spin.valueChanged.connect(self._fixed_scale_changed)
        scale.addWidget(self.fixed_spin)
        scale.addStretch(1)
        rl.addLayout(scale)
        self.plotter = RasterPlotter(right, multi_samples=0, lighting="none")
        setup_scene(self.plotter)
        self.plotter.setMinimumSize(200, 170)
        rl.addWidget(self.plotter.interactor, 1)
        self.alone_label = QLabel("", right)
        self.alone_label.setWordWrap(True)
        rl.addWidget(self.alone_label)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 2)
        lay.addWidget(split, 1)
        install_help(self, "inspector")

        self._dirty = True
        self._unsub = [session.subscribe("result", lambda r: self.refresh()),
                       session.subscribe("frame", gate_frames(self, session, self._on_frame)),
                       session.subscribe("engine", lambda e: self._on_engine()),
                       session.subscribe("audio", lambda p: self._on_audio())]
        if "slot" in getattr(session, "EVENT_NAMES", ()):
            self._unsub.append(session.subscribe("slot", self.show_slot))
        self._on_engine()
        self._on_audio()
        self.refresh()

    # -- public ----------------------------------------------------------------------------
    def show_slot(self, slot: int) -> None:
        """Inspect ``slot`` (any panel can call this)."""
        slot = int(slot)
        if self.slot_combo.count() and not 0 <= slot < self.slot_combo.count():
            log.warning("slot %d out of range 0..%d", slot, self.slot_combo.count() - 1)
            return
        if self.slot_combo.currentIndex() != slot:
            self.slot_combo.setCurrentIndex(slot)   # -> _combo_changed -> refresh
        elif self.slot != slot:
            self.slot = slot
            self.refresh()

    def set_phones(self, phones: Phones | None) -> None:
        """Phone timings of the clip: ``[(phone, start_s, end_s)]`` or a (T,) label array
        (None: look them up from the audio path again)."""
        self._phones_given = phones is not None
        self.phones = phones if phones is not None else phones_for_audio(self.session.audio_path)
        self.refresh()

    def set_results_provider(self, fn: Callable[[], dict[str, InferenceResult]] | None) -> None:
        self.results_provider = fn
        self.refresh()

    def set_view(self, preset: str) -> None:
        """Camera of the slot-alone view: "front", "side" or "three_quarter"."""
        i = self.view_combo.findData(preset)
        if i >= 0 and self.view_combo.currentIndex() != i:
            self.view_combo.setCurrentIndex(i)       # -> set_view again
            return
        if self._scene is not None:
            self._scene.set_camera(preset)
            self.plotter.render()

    @property
    def idle(self) -> bool:
        return self.pending == 0

    @property
    def closed(self) -> bool:
        """Shut down (closed, or with the main window): Tools > Slot Inspector makes a new one."""
        return self._closed

    def rank_by(self, by: str) -> None:
        """Order the slot table by one of :data:`RANKINGS` or a face region's name."""
        i = self.rank_combo.findData(by)
        if i < 0:
            raise ValueError(f"cannot rank slots by {by!r}")
        self.rank_combo.setCurrentIndex(i)       # -> _fill_table

    def table_slots(self) -> list[int]:
        """The slots of the table's rows, top to bottom."""
        return [int(item.data(Qt.ItemDataRole.UserRole)) for r in range(self.table.rowCount())
                if (item := self.table.item(r, 0)) is not None]

    # -- the slot table --------------------------------------------------------------------
    def _build_table(self, parent: QWidget) -> QWidget:
        box = QWidget(parent)
        lay = QVBoxLayout(box)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.setSpacing(2)
        row = QHBoxLayout()
        row.addWidget(QLabel("rank by", box))
        self.rank_combo = QComboBox(box)
        self.rank_combo.setAccessibleName("rank slots by")
        self.rank_combo.setToolTip("order the slots by their effect on the lips (mm, each slot "
                                   "decoded alone) or by how far they move a face region")
        for name in RANKINGS:
            self.rank_combo.addItem(name, name)
        self.rank_combo.currentIndexChanged.connect(lambda _i: self._fill_table())
        row.addWidget(self.rank_combo, 1)
        lay.addLayout(row)
        self.table = QTableWidget(0, 5, box)
        self.table.setAccessibleName("every slot's effect on the lips and the face")
        self.table.setHorizontalHeaderLabels(["slot", "lips mm", "memory", "moves most", "max mm"])
        for col, tip in ((1, "the lip gap of the face this slot makes alone minus the neutral "
                             "face's (+ opens, - closes)"),
                         (2, "the part of it that the slot's memory row adds (the same decode "
                             "with w_s = 0 as baseline)")):
            head = self.table.horizontalHeaderItem(col)     # made by the header labels above
            if head is not None:
                head.setToolTip(tip)
        self.table.verticalHeader().setVisible(False)
        self.table.verticalHeader().setDefaultSectionSize(self.fontMetrics().height() + 2)
        self.table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        self.table.horizontalHeader().setSectionResizeMode(3, QHeaderView.ResizeMode.Stretch)
        self.table.setStyleSheet("font-size: 11px;")
        self.table.cellClicked.connect(lambda r, _c: self.show_slot(self.table_slots()[r]))
        lay.addWidget(self.table, 1)
        self.table_note = QLabel("", box)
        self.table_note.setWordWrap(True)
        lay.addWidget(self.table_note)
        return box

    def _effects_wanted(self) -> tuple | None:
        s = self.session
        if s.engine is None or s.features is None or s.result is None:
            return None
        return (id(s.engine), id(s.features), s.result.overrides, id(s.result.template))

    def _request_effects(self) -> None:
        """Every slot's effect (a worker job, once per clip, overrides and template) while the
        table's tab is shown."""
        key = self._effects_wanted()
        if key is None or key == self._effects_key or self._closed:
            return
        if self.tabs.currentIndex() != 1 or not self.isVisible():
            return
        s = self.session
        engine, feats, result = s.engine, s.features, s.result
        if engine is None or feats is None or result is None:     # as _effects_wanted checked
            return
        self._effects_key = key
        overrides, template = result.overrides, result.template
        self.effects = None
        self.table.setRowCount(0)
        self.table_note.setText(f"decoding each of the {engine.config.n_slots} slots alone...")
        self.pending += 1

        def done(effects) -> None:
            self.pending -= 1
            if self._closed or key != self._effects_key:
                return
            self.effects = effects
            self._fill_table()

        def failed(err) -> None:
            self.pending -= 1
            self._effects_key = None
            log.warning("slot effects failed: %s", err)
            self.table_note.setText(f"failed: {err}")

        self.runner.submit(lambda: slot_effects(engine, feats, overrides=overrides, template=template),
                           done, failed, "slot effects")

    def _fill_table(self) -> None:
        effects = self.effects
        if not effects:
            return
        names = [n for n in effects[0].regions]
        for name in names:                       # the region orders, once per mesh
            if self.rank_combo.findData(name) < 0:
                self.rank_combo.addItem(f"moves the {name} most", name)
        by = self.rank_combo.currentData()
        region = by if by in names else None
        self.table.setColumnCount(6 if region else 5)
        if region:
            self.table.setHorizontalHeaderItem(5, QTableWidgetItem(f"{region} mm"))
        rows = rank_slots(effects, by)
        self.table.setRowCount(len(rows))

        def cell(text: str, slot: int | None = None) -> QTableWidgetItem:
            item = QTableWidgetItem(text)
            if slot is not None:
                item.setData(Qt.ItemDataRole.UserRole, slot)
            return item

        for r, e in enumerate(rows):
            lip = "n/a" if e.lip_gap_mm is None else f"{e.lip_gap_mm:+.2f}"
            mem = "n/a" if e.memory_lip_gap_mm is None else f"{e.memory_lip_gap_mm:+.2f}"
            values = [slot_name(self._labels(), e.slot), lip, mem, e.top_region, f"{e.max_mm:.2f}"]
            if region:
                values.append(f"{e.regions[region]:.2f}")
            for c, text in enumerate(values):
                item = cell(text, e.slot if c == 0 else None)
                if c in (1, 2, 4, 5):
                    item.setTextAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
                self.table.setItem(r, c, item)
            if e.slot == self.slot:
                self.table.selectRow(r)
        if effects[0].lip_gap_mm is None:
            note = "lip gap n/a: this mesh has no lip pairs of the bundled face"
        else:
            first = rows[0]
            note = (f"each slot decoded alone; lip gap vs the neutral face (+ opens, - closes) "
                    f"and the memory row's part, mm. First: slot {slot_name(self._labels(), first.slot)}")
        self.table_note.setText(note)

    # -- events ----------------------------------------------------------------------------
    def _on_engine(self) -> None:
        e = self.session.engine
        labels = list(e.slot_labels) if e is not None else []
        self.slot_combo.blockSignals(True)
        self.slot_combo.clear()
        for i, name in enumerate(labels):
            self.slot_combo.addItem(f"{i}: {name}")
        if labels:
            self.slot = min(self.slot, len(labels) - 1)
            self.slot_combo.setCurrentIndex(self.slot)
        self.slot_combo.blockSignals(False)
        self._cache.clear()
        self._clear_scene()
        self.effects, self._effects_key = None, None
        self.table.setRowCount(0)
        for i in range(self.rank_combo.count() - 1, len(RANKINGS) - 1, -1):
            self.rank_combo.removeItem(i)          # another mesh: other regions

    def _on_audio(self) -> None:
        if not self._phones_given:
            self.phones = phones_for_audio(self.session.audio_path)

    def _combo_changed(self, i: int) -> None:
        if i < 0:
            return
        self.slot = int(i)
        if hasattr(self.session, "select_slot"):
            self.session.select_slot(self.slot)     # the Style panel follows
        self.slotChanged.emit(self.slot)
        self.refresh()

    def _clicked(self, ev) -> None:
        if ev.button() != Qt.MouseButton.LeftButton:
            return
        vb = self.act_plot.getViewBox()
        if vb.sceneBoundingRect().contains(ev.scenePos()):
            self.session.seek(int(np.floor(max(0.0, vb.mapSceneToView(ev.scenePos()).x()))))

    def _on_frame(self, frame: int) -> None:
        self.playhead.setValue(float(frame))

    def _labels(self) -> list[str]:
        e = self.session.engine
        return list(getattr(e, "slot_labels", []) or [])

    def _phone_label(self, slot: int) -> str | None:
        """The phone slot ``slot`` stands for (a phone content head with phone labels), or None."""
        e = self.session.engine
        labels = self._labels()
        if e is None or e.config.head != "phone" or slot >= len(labels) or labels[slot] not in PHONES:
            return None
        return labels[slot]

    def _hover_activation(self, x: float, _y: float) -> str | None:
        f = int(round(x))
        if not 0 <= f < self.activation.size:
            return None
        r = self.session.result
        if r is None:
            return None
        return (f"slot {slot_name(self._labels(), self.slot)}   {frame_text(f, self.activation.size)}"
                f" ({f / float(r.fps):.3f} s)   K = {self.activation[f]:.3f}")

    def _hover_weight(self, x: float, _y: float) -> str | None:
        names = list(self.weights)
        i = int(round(x))
        if not 0 <= i < len(names):
            return None
        pred, used = self.weights[names[i]]
        return f"{names[i]}   w_s[{self.slot}] predicted {pred:.3f}   used {used:.3f}"

    # -- drawing ---------------------------------------------------------------------------
    def refresh(self) -> None:
        """Redraw everything for the current slot and result; request the alone mesh."""
        r = self.session.result
        if r is None or self._closed:
            return
        if not self.isVisible():           # a hidden inspector computes nothing ...
            self._dirty = True
            return
        self._dirty = False
        n = int(np.asarray(r.key_address).shape[1])
        slot = min(self.slot, n - 1)
        name = slot_name(self._labels(), slot)
        act = slot_activation(r, slot)
        self.activation = act
        self.curve.setData(np.arange(act.size, dtype=np.float64), act.astype(np.float64))
        self.act_plot.setXRange(0, max(1, act.size - 1), padding=0.01)
        self.act_plot.setYRange(0, max(1e-3, float(act.max())) * 1.05, padding=0)
        set_title(self.act_plot, f"When slot {name} is read", f"K[:, {slot}]")
        set_title(self.w_plot, "Its weight in each clip", f"w_s[{slot}]")
        self.playhead.setValue(float(self.session.frame))
        for reg in self._regions:
            self.act_plot.removeItem(reg)
        self._regions = []
        segs = top_slot_segments(r, slot)
        for s, e in segs[:MAX_SEGMENTS_DRAWN]:
            reg = pg.LinearRegionItem((s - 0.5, e - 0.5), movable=False,
                                      brush=pg.mkBrush(255, 160, 0, 60), pen=pg.mkPen(None))
            reg.setZValue(-10)
            self.act_plot.addItem(reg)
            self._regions.append(reg)
        frames = top_slot_frames(r, slot)
        t = max(1, int(act.size))
        self.summary.setText(f"mean activation {float(act.mean()):.3f};  top slot in "
                             f"{frames.size} of {t} frames ({100.0 * frames.size / t:.0f}%, shaded)")
        self._draw_weights(r, slot)
        self._write_text(r, slot, segs)
        self._request_alone(slot)
        self._request_effects()
        if self.effects is not None and slot in self.table_slots():
            self.table.selectRow(self.table_slots().index(slot))

    def _draw_weights(self, main: InferenceResult, slot: int) -> None:
        """The bars of slot ``slot``'s weight in ``main`` (the session's clip) and in the other
        loaded clips."""
        ap = self.session.audio_path
        main_name = f"main: {Path(ap).name}" if ap else "main"
        results = {main_name: main}
        if self.results_provider is not None:
            try:
                for name, res in (self.results_provider() or {}).items():
                    if res is not main:
                        results[name] = res
            except Exception:  # a closed comparison: main only
                log.debug("results provider failed", exc_info=True)
        try:
            weights = slot_style_weights(results, slot)
        except Exception as err:  # noqa: BLE001 - a clip of another model (other slot count)
            log.debug("style weights: %s", err)
            weights = slot_style_weights({main_name: main}, slot)
        names = list(weights)
        x = np.arange(len(names), dtype=np.float64)
        pred = np.array([weights[k][0] for k in names])
        used = np.array([weights[k][1] for k in names])
        self.pred_bars.setOpts(x=x, height=pred, width=0.8)
        self.used_bars.setOpts(x=x, height=used, width=0.45)
        self.w_plot.getAxis("bottom").setTicks([[(float(i), _short(n)) for i, n in enumerate(names)]])
        top = float(max(1e-3, pred.max(initial=0.0), used.max(initial=0.0)))
        bottom = float(min(0.0, pred.min(initial=0.0), used.min(initial=0.0)))  # release weights can be < 0
        self.w_plot.setXRange(-0.6, len(names) - 0.4, padding=0)
        self.w_plot.setYRange(bottom * 1.1, top * 1.1, padding=0)
        self.weights = weights

    def _clip_phones(self, r: InferenceResult) -> tuple[Phones | None, str]:
        """The phone track for ``r`` and where it comes from: the clip's timings, or the bundled
        recogniser's phones (computed once per clip in the worker; None until they arrive)."""
        if self.phones is not None:
            return self.phones, "from the clip's phone timings"
        s = self.session
        if s.engine is None or s.engine.config.head == "phone" or s.audio is None:
            return None, ""
        key = (id(s.audio), int(r.n_frames), float(r.fps))
        if key in self._recognised:
            return self._recognised[key], ("recognised in this clip by the bundled phone recogniser "
                                           "(the default checkpoint's content head), not ground truth")
        if key not in self._recognised_pending:
            self._recognised_pending.add(key)
            self.pending += 1
            wav = s.audio

            def done(labels) -> None:
                self.pending -= 1
                self._recognised[key] = labels
                if not self._closed:
                    self.refresh()

            def failed(err) -> None:
                self.pending -= 1
                log.warning("phone recogniser failed: %s", err)

            self.runner.submit(lambda: recognised_phones(wav, key[1], key[2]), done, failed, "phones")
        return None, ""

    def _write_text(self, r: InferenceResult, slot: int, segs: list[tuple[int, int]]) -> None:
        fps = float(r.fps)
        lines = []
        phones, source = self._clip_phones(r)
        if phones is not None:
            counts = phones_for_slot(r, slot, phones)
            total = sum(counts.values())
            lines.append(f"phones under the {total} top frames: what slot {slot} fires on ({source}):")
            lines += [f"  {ph:>5s} {c:4d}  ({100.0 * c / max(1, total):.0f}%)"
                      for ph, c in list(counts.items())[:20]]
        elif self._phone_label(slot) is not None:
            phone = self._phone_label(slot)
            lines.append(f"phones it fires on: with this phone content head slot {slot} stands "
                         f"for the phone '{phone}' (its label); the clip has no phone timings "
                         "to check it against (a "
                         "synthetic-corpus clip, or CLIP.phones.json with [phone, start_s, end_s] "
                         "rows beside the audio file, gives them)")
        elif self.session.engine is not None and self.session.engine.config.head == "phone":
            lines.append("phones it fires on: this clip has no phone timings (a synthetic-"
                         "corpus clip, or CLIP.phones.json with [phone, start_s, end_s] rows "
                         "beside the audio file, gives them)")
        else:
            lines.append("phones it fires on: being recognised in this clip...")
        lines.append("")
        lines.append(f"top-slot segments ({len(segs)}), seconds [start, end):")
        for s, e in segs[:100]:
            span = f"frame {s}" if e - s == 1 else f"frames {s}-{e - 1}"
            lines.append(f"  {s / fps:6.2f} - {e / fps:6.2f} s   {span}")
        if len(segs) > 100:
            lines.append(f"  ... {len(segs) - 100} more")
        if not segs:
            lines.append("  (never the top slot in this clip)")
        self.text.setPlainText("\n".join(lines))

    # -- slot-alone mesh -------------------------------------------------------------------
    def _alone_key(self, slot: int) -> tuple | None:
        s = self.session
        if s.engine is None or s.features is None or s.result is None:
            return None
        return (int(slot), id(s.engine), id(s.features), s.result.overrides, id(s.template))

    def _request_alone(self, slot: int) -> None:
        key = self._alone_key(slot)
        self._wanted = key
        if key is None:
            return
        if key in self._cache:
            self._show_alone(self._cache[key])
            return
        s = self.session
        engine, feats, result = s.engine, s.features, s.result
        if engine is None or feats is None or result is None:     # as _alone_key checked
            return
        overrides = result.overrides
        template = result.template               # the neutral face the session decodes onto
        self.alone = self.effect = self.clip_effect = None
        self.alone_label.setText(f"computing slot {slot} alone...")
        self.pending += 1

        def done(computed) -> None:
            self.pending -= 1
            if self._closed:
                return
            if len(self._cache) > 256:
                self._cache.clear()
            self._cache[key] = computed
            if key == self._wanted:
                self._show_alone(computed)

        def failed(err) -> None:
            self.pending -= 1
            if self._closed:
                return
            log.warning("slot-alone mesh of slot %d failed: %s", slot, err)
            self.alone_label.setText(f"slot {slot} alone: failed ({err})")

        def job():
            return (slot_alone_mesh(engine, feats, slot, overrides=overrides, template=template),
                    slot_effects(engine, feats, overrides=overrides, template=template, slots=[slot])[0],
                    clip_lip_effect(engine, feats, result, slot))

        self.runner.submit(job, done, failed, "slot alone")

    def _clear_scene(self) -> None:
        """Remove the face, colour bar and outline; the scene's lights again (a plotter's
        ``clear()`` removes them too: the face was drawn unlit-dark, 0 mm near black)."""
        self._scene, self._scene_key = None, None
        self.plotter.clear()
        setup_scene(self.plotter)

    def _fixed_scale_changed(self, _mm: float) -> None:
        if self.fixed_box.isChecked():
            self._redraw_alone()

    def _redraw_alone(self) -> None:
        if self.alone is not None and self.effect is not None:     # computed together
            self._show_alone((self.alone, self.effect, self.clip_effect))

    def _show_alone(self, computed: AloneComputed) -> None:
        """Show ``(SlotMotion, SlotEffect, ClipLipEffect | None)`` of one slot."""
        result = self.session.result
        if result is None:                 # the clip was closed while it was computed
            return
        motion, self.effect, self.clip_effect = computed
        self.alone = motion
        engine = self.session.engine
        tri = getattr(engine, "triangles", None)
        template = np.asarray(result.template, dtype=np.float32)
        vmax = float(self.fixed_spin.value()) if self.fixed_box.isChecked() \
            else float(max(1e-3, motion.max_mm))
        self.clim = (0.0, vmax)
        if tri is not None:
            key = (id(engine), template.shape, float(template.sum()))
            view = self.view_combo.currentData()
            if self._scene is None or self._scene_key != key:
                self._clear_scene()
                self._scene = FaceScene(self.plotter, template, np.asarray(tri), scalars=True,
                                        clim=(0.0, vmax), cmap="YlOrRd",
                                        camera=view, show_scalar_bar=False)
                # upright at the right edge: under the face it covered the chin and the
                # mouth, where most slots move
                self.plotter.add_scalar_bar("mm", mapper=self._scene.actor.mapper,
                                            n_labels=3, fmt="%.1f", vertical=True, color="black",
                                            position_x=0.84, position_y=0.1, width=0.1,
                                            height=0.75, title_font_size=14, label_font_size=12)
                faces = np.hstack([np.full((len(tri), 1), 3), np.asarray(tri)]).ravel()
                self._neutral = pv.PolyData(template.astype(np.float64), faces)
                self._outline = self.plotter.add_silhouette(self._neutral, color="#303030",
                                                            line_width=1.5)
                self._scene_key = key
            self._outline.SetVisibility(self.outline_box.isChecked())
            self._scene.set_vertices(motion.vertices, update_scalars=False)
            self._scene.set_scalars(motion.displacement_mm)
            self._scene.actor.mapper.scalar_range = (0.0, vmax)
            self._draw_arrows(motion, template)
            self.plotter.render()
        self.regions = region_motion(motion, template)
        finite = bool(np.all(np.isfinite(motion.displacement_mm)))
        where = ", then ".join(f"the {n} ({mx:.1f} mm)" for n, mx, _m in self.regions[1:])
        if self.regions:
            n0, mx0, mean0 = self.regions[0]
            moves = (f"moves the {n0} most (up to {mx0:.2f} mm, mean {mean0:.2f} mm)"
                     + (f", then {where}" if where else ""))
        else:
            moves = "moves nothing visibly (< 0.05 mm)"
        self.alone_label.setText(
            f"slot {slot_name(self._labels(), motion.slot)} alone (w = {motion.weight:.3f}) "
            f"{moves}; face mean {float(np.mean(motion.displacement_mm)):.2f} mm"
            + self._lip_text() + f". Colour 0-{vmax:.1f} mm" + ("" if finite else "  (non-finite!)"))
        self.aloneReady.emit(int(motion.slot))

    def _lip_text(self) -> str:
        """The inspected slot's lip-gap effect, alone and in this clip ("" without lip pairs)."""
        e, c = self.effect, self.clip_effect
        if e is None or not e.effect():
            return ""
        text = f"; it {e.effect()}"
        if c is not None and c.frames.size:
            text += (f"; in this clip, at its {c.frames.size} top frames, lip gap "
                     f"{c.gap_mm:.2f} mm, {c.without_mm:.2f} mm with w_s = 0 ({c.change_mm:+.2f})")
        return text

    def _draw_arrows(self, motion: SlotMotion, template: np.ndarray) -> None:
        """Arrows from the neutral vertices along the slot's offsets, the longest ``ARROW_MM``
        long, in an overlay layer over the face (a jaw moves down and back, into the head:
        arrows under the surface would be hidden)."""
        overlay = self._overlay
        if overlay is None:
            rw = self.plotter.ren_win
            if rw is None:                 # the view is closed
                return
            overlay = vtkRenderer()
            overlay.SetLayer(1)
            overlay.InteractiveOff()
            rw.SetNumberOfLayers(2)
            rw.AddRenderer(overlay)
            self._overlay = overlay
        overlay.SetActiveCamera(self.plotter.renderer.GetActiveCamera())
        if self.arrows_actor is not None:
            overlay.RemoveActor(self.arrows_actor)
            self.arrows_actor = None
        idx, off = motion_arrows(motion)
        if not self.arrows_box.isChecked() or idx.size == 0:
            return
        longest = float(np.linalg.norm(off, axis=1).max())
        pts = pv.PolyData(np.asarray(template, np.float64)[idx])
        pts["offset"] = off.astype(np.float64) * ((ARROW_MM / 1000.0) / max(longest, 1e-9))
        arrows = pts.glyph(orient="offset", scale="offset", factor=1.0, geom=pv.Arrow())
        mapper = pv.DataSetMapper(arrows)
        mapper.scalar_visibility = False      # one colour (the glyphs carry their scale arrays)
        actor = pv.Actor(mapper=mapper)
        actor.prop.color = "#1f4e99"
        overlay.AddActor(actor)
        self.arrows_actor = actor

    # -- shutdown --------------------------------------------------------------------------
    def shutdown(self) -> None:
        """Unsubscribe and release the 3D view (idempotent)."""
        if self._closed:
            return
        self._closed = True
        unsubscribe_all(self._unsub)
        try:
            self.plotter.close()
        except Exception:
            log.debug("closing the inspector plotter failed", exc_info=True)

    def showEvent(self, ev) -> None:  # noqa: N802
        super().showEvent(ev)
        if self._dirty:                    # ... until it is shown again
            self.refresh()

    def closeEvent(self, ev) -> None:  # noqa: N802
        self.shutdown()
        super().closeEvent(ev)

