"""Memory-slot inspector: what does memory slot ``k`` mean?

For the main session's current clip the inspector shows, for one slot (pick it in the slot
box, or call :meth:`SlotInspector.show_slot` from any panel):

* its activation over time, the key address ``K[:, k]`` (T,), with the playhead and the
  runs where it is the top slot shaded (click to seek);
* the frames and phones where it is the top slot: phone counts from the clip's phone
  timings when the audio is a synthetic-corpus / dataset utterance (or phones given with
  :meth:`SlotInspector.set_phones`); else, for a model whose slots are not phones (a
  motion-trained head, a release model), the phones the bundled phone recogniser hears
  in the same clip (:func:`memorytalker.studio.inspection.recognised_phones`, in a worker);
  and the list of top-slot time segments;
* its style weight ``w_s[k]`` (predicted / used) across the loaded clips: the main clip plus
  whatever ``results_provider`` returns (the comparison panes);
* what it moves: the mesh the decoder makes from that slot alone
  (:func:`memorytalker.studio.inspection.slot_alone_mesh`, computed off the GUI thread and cached per
  slot, clip and overrides), in a small 3D view coloured by displacement (mm), with the
  maximum displacement read out.

All analysis lives in :mod:`memorytalker.studio.inspection`; this module only draws it.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (QComboBox, QHBoxLayout, QLabel, QPlainTextEdit, QSplitter,
                               QVBoxLayout, QWidget)

import app.panels  # noqa: F401,E402  (pyqtgraph colours: white background, black text)
from app.panels import unsubscribe_all  # noqa: E402
from memorytalker.studio.inspection import phones_for_audio

log = logging.getLogger(__name__)

PLAYHEAD_PEN = pg.mkPen("#d62728", width=2)
MAX_SEGMENTS_DRAWN = 200


class SlotInspector(QWidget):
    """The inspector widget (a dock or a tool window).

    Args:
        session: the main Session (result, features, engine, frame).
        parent: parent widget.
        runner: where the slot-alone decode runs (default ``session.runner``).
        results_provider: ``() -> {clip name: InferenceResult}`` of other loaded clips
            (e.g. ``CompareWindow.results``) for the style-weight chart.
    Signals:
        slotChanged(int): the inspected slot changed.
        aloneReady(int): the slot-alone mesh of that slot is on screen.
    Attributes:
        slot: the inspected slot; activation: (T,) what the curve shows; alone: the
        current :class:`memorytalker.studio.inspection.SlotMotion` (None while computing).
    """

    slotChanged = Signal(int)
    aloneReady = Signal(int)

    def __init__(self, session: Any, parent: QWidget | None = None, *, runner: Any = None,
                 results_provider: Callable[[], dict[str, Any]] | None = None) -> None:
        super().__init__(parent)
        self.session = session
        self.runner = runner if runner is not None else session.runner
        self.results_provider = results_provider
        self.slot = 0
        self.activation = np.zeros(0, np.float32)
        self.alone = None
        self.phones: Any = None
        self._phones_given = False
        self._recognised: dict[tuple, np.ndarray] = {}     # (audio id, T, fps) -> (T,) labels
        self._recognised_pending: set[tuple] = set()
        self._cache: dict[tuple, Any] = {}
        self._wanted: tuple | None = None
        self.pending = 0
        self._scene = None
        self._scene_key: tuple | None = None
        self._closed = False
        self._regions: list[pg.LinearRegionItem] = []

        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        top = QHBoxLayout()
        top.addWidget(QLabel("slot", self))
        self.slot_combo = QComboBox(self)
        self.slot_combo.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        self.slot_combo.currentIndexChanged.connect(self._combo_changed)
        top.addWidget(self.slot_combo)
        self.summary = QLabel("", self)
        top.addWidget(self.summary, 1)
        lay.addLayout(top)

        split = QSplitter(Qt.Orientation.Horizontal, self)
        left = QWidget(split)
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 0, 0)
        self.glw = pg.GraphicsLayoutWidget(left)
        self.act_plot = self.glw.addPlot(row=0, col=0, title="activation  K[:, k]  (key address)")
        self.act_plot.setMenuEnabled(False)
        self.act_plot.hideButtons()
        self.act_plot.setMouseEnabled(x=False, y=False)
        self.act_plot.setLabel("bottom", "frame")
        self.curve = self.act_plot.plot(pen=pg.mkPen("#3b6ea5", width=1.5))
        self.playhead = pg.InfiniteLine(0, angle=90, pen=PLAYHEAD_PEN, movable=False)
        self.playhead.setZValue(10)
        self.act_plot.addItem(self.playhead)
        self.act_plot.scene().sigMouseClicked.connect(self._clicked)
        self.w_plot = self.glw.addPlot(row=1, col=0, title="style weight w_s[k] per loaded clip: "
                                       "predicted (grey) / used (blue)")
        self.w_plot.setMenuEnabled(False)
        self.w_plot.hideButtons()
        self.w_plot.setMouseEnabled(x=False, y=False)
        self.pred_bars = pg.BarGraphItem(x=[], height=[], width=0.8, brush="#c8c8c8", pen="#888888")
        self.used_bars = pg.BarGraphItem(x=[], height=[], width=0.45, brush="#3b6ea5", pen=None)
        self.w_plot.addItem(self.pred_bars)
        self.w_plot.addItem(self.used_bars)
        self.glw.ci.layout.setRowStretchFactor(0, 3)
        self.glw.ci.layout.setRowStretchFactor(1, 2)
        ll.addWidget(self.glw, 3)
        self.text = QPlainTextEdit(left)
        self.text.setReadOnly(True)
        self.text.setMaximumBlockCount(400)
        self.text.setStyleSheet("font-family: monospace; font-size: 11px;")
        ll.addWidget(self.text, 1)

        right = QWidget(split)
        rl = QVBoxLayout(right)
        rl.setContentsMargins(0, 0, 0, 0)
        rl.addWidget(QLabel("what this slot moves (decoder, this slot alone):", right))
        from pyvistaqt import QtInteractor

        from memorytalker.media.render import setup_scene

        self.plotter = QtInteractor(right, multi_samples=0, auto_update=False, lighting="none")
        setup_scene(self.plotter)
        self.plotter.setMinimumSize(280, 260)
        rl.addWidget(self.plotter.interactor, 1)
        self.alone_label = QLabel("", right)
        self.alone_label.setWordWrap(True)
        rl.addWidget(self.alone_label)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 2)
        lay.addWidget(split, 1)

        self._dirty = True
        self._unsub = [session.subscribe("result", lambda r: self.refresh()),
                       session.subscribe("frame", self._on_frame),
                       session.subscribe("engine", lambda e: self._on_engine()),
                       session.subscribe("audio", lambda p: self._on_audio())]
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
        else:
            self.slot = slot
            self.refresh()

    def set_phones(self, phones: Any) -> None:
        """Phone timings of the clip: ``[(phone, start_s, end_s)]`` or a (T,) label array
        (None: look them up from the audio path again)."""
        self._phones_given = phones is not None
        self.phones = phones if phones is not None else phones_for_audio(self.session.audio_path)
        self.refresh()

    def set_results_provider(self, fn: Callable[[], dict[str, Any]] | None) -> None:
        self.results_provider = fn
        self.refresh()

    @property
    def idle(self) -> bool:
        return self.pending == 0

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
        self._scene, self._scene_key = None, None
        self.plotter.clear()

    def _on_audio(self) -> None:
        if not self._phones_given:
            self.phones = phones_for_audio(self.session.audio_path)

    def _combo_changed(self, i: int) -> None:
        if i < 0:
            return
        self.slot = int(i)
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

    # -- drawing ---------------------------------------------------------------------------
    def refresh(self) -> None:
        """Redraw everything for the current slot and result; request the alone mesh."""
        from memorytalker.studio import inspection as inspect

        r = self.session.result
        if r is None or self._closed:
            return
        if not self.isVisible():           # a hidden inspector computes nothing ...
            self._dirty = True
            return
        self._dirty = False
        n = int(np.asarray(r.key_address).shape[1])
        slot = min(self.slot, n - 1)
        label = self.slot_combo.itemText(slot) if self.slot_combo.count() > slot else str(slot)
        act = inspect.slot_activation(r, slot)
        self.activation = act
        self.curve.setData(np.arange(act.size, dtype=np.float64), act.astype(np.float64))
        self.act_plot.setXRange(0, max(1, act.size - 1), padding=0.01)
        self.act_plot.setYRange(0, max(1e-3, float(act.max())) * 1.05, padding=0)
        self.act_plot.setTitle(f"activation of slot {label}  K[:, {slot}]")
        self.playhead.setValue(float(self.session.frame))
        for reg in self._regions:
            self.act_plot.removeItem(reg)
        self._regions = []
        segs = inspect.top_slot_segments(r, slot)
        for s, e in segs[:MAX_SEGMENTS_DRAWN]:
            reg = pg.LinearRegionItem((s - 0.5, e - 0.5), movable=False,
                                      brush=pg.mkBrush(255, 160, 0, 60), pen=pg.mkPen(None))
            reg.setZValue(-10)
            self.act_plot.addItem(reg)
            self._regions.append(reg)
        frames = inspect.top_slot_frames(r, slot)
        t = max(1, int(act.size))
        self.summary.setText(f"mean activation {float(act.mean()):.3f}   top slot in "
                             f"{frames.size} of {t} frames ({100.0 * frames.size / t:.0f}%)")
        self._draw_weights(slot)
        self._write_text(r, slot, segs)
        self._request_alone(slot)

    def _draw_weights(self, slot: int) -> None:
        from memorytalker.studio import inspection as inspect

        ap = self.session.audio_path
        main_name = f"main: {Path(ap).name}" if ap else "main"
        results = {main_name: self.session.result}
        if self.results_provider is not None:
            try:
                for name, res in (self.results_provider() or {}).items():
                    if res is not self.session.result:
                        results[name] = res
            except Exception:  # noqa: BLE001 - a closed comparison: main only
                log.debug("results provider failed", exc_info=True)
        try:
            weights = inspect.slot_style_weights(results, slot)
        except Exception as err:  # noqa: BLE001 - a clip of another model (other slot count)
            log.debug("style weights: %s", err)
            weights = inspect.slot_style_weights({main_name: self.session.result}, slot)
        names = list(weights)
        x = np.arange(len(names), dtype=np.float64)
        pred = np.array([weights[k][0] for k in names])
        used = np.array([weights[k][1] for k in names])
        self.pred_bars.setOpts(x=x, height=pred, width=0.8)
        self.used_bars.setOpts(x=x, height=used, width=0.45)
        self.w_plot.getAxis("bottom").setTicks([[(float(i), n[:24]) for i, n in enumerate(names)]])
        top = float(max(1e-3, pred.max(initial=0.0), used.max(initial=0.0)))
        bottom = float(min(0.0, pred.min(initial=0.0), used.min(initial=0.0)))  # release weights can be < 0
        self.w_plot.setXRange(-0.6, len(names) - 0.4, padding=0)
        self.w_plot.setYRange(bottom * 1.1, top * 1.1, padding=0)
        self.weights = weights

    def _clip_phones(self, r: Any) -> tuple[Any, str]:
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
            from memorytalker.studio.inspection import recognised_phones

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

    def _write_text(self, r: Any, slot: int, segs: list[tuple[int, int]]) -> None:
        from memorytalker.studio import inspection as inspect

        fps = float(r.fps)
        lines = []
        phones, source = self._clip_phones(r)
        if phones is not None:
            counts = inspect.phones_for_slot(r, slot, phones)
            total = sum(counts.values())
            lines.append(f"phones under the {total} top frames: what slot {slot} fires on ({source}):")
            lines += [f"  {ph:>5s} {c:4d}  ({100.0 * c / max(1, total):.0f}%)"
                      for ph, c in list(counts.items())[:20]]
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
        from memorytalker.studio.inspection import slot_alone_mesh

        key = self._alone_key(slot)
        self._wanted = key
        if key is None:
            return
        if key in self._cache:
            self._show_alone(self._cache[key])
            return
        s = self.session
        engine, feats, overrides = s.engine, s.features, s.result.overrides
        template = s.result.template             # the neutral face the session decodes onto
        self.alone = None
        self.alone_label.setText(f"computing slot {slot} alone...")
        self.pending += 1

        def done(motion) -> None:
            self.pending -= 1
            if self._closed:
                return
            if len(self._cache) > 256:
                self._cache.clear()
            self._cache[key] = motion
            if key == self._wanted:
                self._show_alone(motion)

        def failed(err) -> None:
            self.pending -= 1
            if self._closed:
                return
            log.warning("slot-alone mesh of slot %d failed: %s", slot, err)
            self.alone_label.setText(f"slot {slot} alone: failed ({err})")

        self.runner.submit(lambda: slot_alone_mesh(engine, feats, slot, overrides=overrides,
                                                   template=template),
                           done, failed, "slot alone")

    def _show_alone(self, motion: Any) -> None:
        from memorytalker.media.render import FaceScene

        self.alone = motion
        engine = self.session.engine
        tri = getattr(engine, "triangles", None)
        template = np.asarray(self.session.result.template, dtype=np.float32)
        vmax = float(max(1e-3, motion.max_mm))
        if tri is not None:
            key = (id(engine), template.shape, float(template.sum()))
            if self._scene is None or self._scene_key != key:
                self.plotter.clear()
                self._scene = FaceScene(self.plotter, template, np.asarray(tri), scalars=True,
                                        clim=(0.0, vmax), cmap="YlOrRd",
                                        camera="front", show_scalar_bar=False)
                self.plotter.add_scalar_bar("displacement (mm)", mapper=self._scene.actor.mapper,
                                            n_labels=3, fmt="%.2f", vertical=False, color="black",
                                            position_x=0.15, position_y=0.03, width=0.7, height=0.08)
                self._scene_key = key
            self._scene.set_vertices(motion.vertices, update_scalars=False)
            self._scene.set_scalars(motion.displacement_mm)
            self._scene.actor.mapper.scalar_range = (0.0, vmax)
            self.plotter.render()
        finite = bool(np.all(np.isfinite(motion.displacement_mm)))
        top = int(np.argmax(motion.displacement_mm)) if motion.displacement_mm.size else -1
        self.alone_label.setText(
            f"slot {motion.slot} '{motion.label}' alone (w = {motion.weight:.3f}):  max "
            f"displacement {motion.max_mm:.3f} mm at vertex {top}, mean "
            f"{float(np.mean(motion.displacement_mm)):.3f} mm" + ("" if finite else "  (non-finite!)"))
        self.aloneReady.emit(int(motion.slot))

    # -- shutdown --------------------------------------------------------------------------
    def shutdown(self) -> None:
        """Unsubscribe and release the 3D view (idempotent)."""
        if self._closed:
            return
        self._closed = True
        unsubscribe_all(self._unsub)
        try:
            self.plotter.close()
        except Exception:  # noqa: BLE001
            log.debug("closing the inspector plotter failed", exc_info=True)

    def showEvent(self, ev) -> None:  # noqa: N802
        super().showEvent(ev)
        if self._dirty:                    # ... until it is shown again
            self.refresh()

    def closeEvent(self, ev) -> None:  # noqa: N802
        self.shutdown()
        super().closeEvent(ev)


def show_for(window: Any) -> SlotInspector:
    """Show (creating on first use) the inspector dock of a studio ``MainWindow``.

    Kept as ``window.inspector`` in ``window.docks["inspector"]``; picking a slot in the
    Style panel (combo box or a click on a bar) inspects it; the comparison window's panes
    join the style-weight chart."""
    from PySide6.QtWidgets import QDockWidget

    insp = getattr(window, "inspector", None)
    if insp is None or insp._closed:
        def others() -> dict[str, Any]:
            cw = getattr(window, "compare_window", None)
            return cw.results() if cw is not None and not cw._closed else {}

        insp = SlotInspector(window.session, window, runner=getattr(window, "runner", None)
                             or window.session.runner, results_provider=others)
        window.inspector = insp
        dock = QDockWidget("Slot inspector", window)
        dock.setObjectName("dock.inspector")
        dock.setWidget(insp)
        window.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, dock)
        if hasattr(window, "docks"):
            window.docks["inspector"] = dock
        style = getattr(window, "style_panel", None)
        if style is not None and hasattr(style, "slot_combo"):
            style.slot_combo.currentIndexChanged.connect(
                lambda i: i >= 0 and not insp._closed and insp.show_slot(i))
            if style.slot_combo.currentIndex() >= 0:
                insp.show_slot(style.slot_combo.currentIndex())
        cw = getattr(window, "compare_window", None)
        if cw is not None and not cw._closed:
            cw.panesChanged.connect(insp.refresh)
    dock = window.docks.get("inspector") if hasattr(window, "docks") else insp.parentWidget()
    if dock is not None:
        dock.show()
        dock.raise_()
    return insp
