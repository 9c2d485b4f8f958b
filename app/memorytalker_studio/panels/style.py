"""The style panel: the predicted and used style weights per memory slot (bars), the style
scale (:class:`MarkedSlider` over 0..:data:`SCALE_MAX` in steps of :data:`SCALE_STEP`, and a
numeric entry for any value), the lip opening at this frame (mm) with the overrides and as
predicted, single-slot overrides and the generic-memory toggle. Every change is a Session
command (one ``Engine.decode`` off the GUI thread)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QPointF, QRectF, Qt
from PySide6.QtGui import QBrush, QColor, QPainter, QPaintEvent, QPen, QPolygonF
from PySide6.QtWidgets import (
    QComboBox,
    QDoubleSpinBox,
    QGridLayout,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QSlider,
    QStyle,
    QStyleOptionSlider,
    QToolButton,
    QVBoxLayout,
    QWidget,
)

from memorytalker.media.face import bundled_face_for
from memorytalker.model.inference import OVERRIDE_LIMIT
from memorytalker_studio.help import install_help
from memorytalker_studio.panels.base import Panel, keyboard_reachable
from memorytalker_studio.plotkit import (
    MIN_PLOT_HEIGHT,
    SELECTED_PEN,
    Bars,
    hover,
    label_every_slot,
    on_click,
    plain_plot,
    set_title,
    slot_name,
)
from memorytalker_studio.readout import FrameReadout

if TYPE_CHECKING:
    from memorytalker.model.inference import InferenceResult
    from memorytalker.studio.session import Session
    from memorytalker_studio.actions import ActionRegistry

SCALE_MAX = 5.0
SCALE_STEP = 0.01
SCALE_STEPS = int(round(SCALE_MAX / SCALE_STEP))


class MarkedSlider(QSlider):
    """A horizontal slider with labelled marks under its groove (``set_marks``)."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(Qt.Orientation.Horizontal, parent)
        self.marks: list[tuple[int, str, str]] = []
        self.setMinimumHeight(40)

    def set_marks(self, marks: list[tuple[int, str, str]]) -> None:
        """``[(slider value, label, colour)]``."""
        self.marks = list(marks)
        self.update()

    def mark_x(self, value: int) -> float:
        """The x pixel of slider ``value`` (the handle's centre there)."""
        opt = QStyleOptionSlider()
        self.initStyleOption(opt)
        groove = self.style().subControlRect(QStyle.ComplexControl.CC_Slider, opt,
                                             QStyle.SubControl.SC_SliderGroove, self)
        handle = self.style().subControlRect(QStyle.ComplexControl.CC_Slider, opt,
                                             QStyle.SubControl.SC_SliderHandle, self)
        span = groove.width() - handle.width()
        return groove.x() + handle.width() / 2.0 + QStyle.sliderPositionFromValue(
            self.minimum(), self.maximum(), int(value), max(1, span))

    def paintEvent(self, ev: QPaintEvent) -> None:  # noqa: N802
        super().paintEvent(ev)
        if not self.marks:
            return
        p = QPainter(self)
        f = p.font()
        f.setPointSize(7)
        p.setFont(f)
        h = self.height()
        xs = [self.mark_x(value) for value, _, _ in self.marks]
        widths = [p.fontMetrics().horizontalAdvance(label) + 2.0 for _, label, _ in self.marks]
        lefts = spread_labels(xs, widths, float(self.width()))
        for x, left, w, (_, label, color) in zip(xs, lefts, widths, self.marks, strict=True):
            p.setPen(QPen(QColor(color)))
            p.setBrush(QBrush(QColor(color)))
            p.drawPolygon(QPolygonF([QPointF(x, h - 17), QPointF(x - 4, h - 11), QPointF(x + 4, h - 11)]))
            p.drawText(QRectF(left, h - 11, w, 11), Qt.AlignmentFlag.AlignHCenter, label)
        p.end()


def spread_labels(centres: list[float], widths: list[float], total: float,
                  gap: float = 4.0) -> list[float]:
    """Left edges (px) for labels of ``widths`` centred under ``centres`` (px) in a strip
    ``total`` px wide: each as near its centre as possible, none overlapping (``gap`` px
    apart) and all inside the strip (as far as they fit). Returned in the input order."""
    order = sorted(range(len(centres)), key=lambda i: centres[i])
    lefts = [0.0] * len(centres)
    edge = 0.0
    for i in order:                               # left to right: push right past the previous
        lefts[i] = max(centres[i] - widths[i] / 2.0, edge)
        edge = lefts[i] + widths[i] + gap
    edge = total
    for i in reversed(order):                     # right to left: pull back inside the strip
        lefts[i] = max(0.0, min(lefts[i], edge - widths[i]))
        edge = lefts[i] - gap
    return lefts


class StylePanel(Panel):
    """Predicted and used style weights per slot, the style scale (slider, numeric entry,
    marks at the prediction and 1.0), the lip opening at this frame with the overrides and
    as predicted, single-slot overrides (click a bar or pick a slot), the generic-memory
    toggle, the difference colouring, reset.

    Every change calls a Session command, which re-runs only ``Engine.decode`` off the GUI
    thread; playback continues.

    Args:
        on_slot: called with the slot of a clicked bar (the main window opens the inspector).
    """

    session: Session

    def __init__(self, session: Session, actions: ActionRegistry, parent: QWidget | None = None, *,
                 on_slot: Callable[[int], None] | None = None) -> None:
        super().__init__(session, parent)
        self.on_slot = on_slot
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 2, 4, 2)
        self.widget = pg.PlotWidget(self)
        self.widget.setMinimumHeight(MIN_PLOT_HEIGHT + 6)    # + the top axis of slot names
        self.plot = plain_plot(self.widget.getPlotItem())
        set_title(self.plot, "Style weights: how strongly each slot moves the face",
                  "w_s = sigmoid(f_s) \u00b7 scale")
        self.plot.setLabel("left", "weight")
        self.plot.showAxis("top")
        self.plot.getAxis("top").setLabel("")
        self.pred_bars = Bars("#c8c8c8", width=0.9, outline="#888888")
        self.used_bars = Bars("#3b6ea5", width=0.5)
        self.plot.addItem(self.pred_bars)
        self.plot.addItem(self.used_bars)
        self.sel_line = pg.InfiniteLine(0, angle=90, pen=SELECTED_PEN)
        self.plot.addItem(self.sel_line)
        on_click(self.plot, lambda x, y: self._bar_clicked(x))
        hover(self.plot, lambda x, y: self._hover_bar(int(round(x))), self.readout.emit)
        lay.addWidget(self.widget, 1)

        grid = QGridLayout()
        grid.setContentsMargins(0, 0, 0, 0)
        grid.setVerticalSpacing(2)
        self.scale_label = QLabel("predicted scale: -", self)
        self.scale_label.setWordWrap(True)
        grid.addWidget(self.scale_label, 0, 0, 1, 5)
        grid.addWidget(QLabel("style scale", self), 1, 0)
        self.scale_slider = MarkedSlider(self)
        self.scale_max = SCALE_MAX
        self.scale_slider.setRange(0, SCALE_STEPS)
        keyboard_reachable(self.scale_slider, "style scale")
        self.scale_slider.setToolTip(f"override the predicted style scale (0-{SCALE_MAX:g} in "
                                     f"steps of {SCALE_STEP:g}; type larger values in the box)")
        self.scale_slider.valueChanged.connect(self._slider_changed)
        grid.addWidget(self.scale_slider, 1, 1, 1, 2)
        self.scale_value = self._entry(2, "the style scale; type a value (e.g. 1.00) and "
                                       "press Enter", self._value_entered)
        grid.addWidget(self.scale_value, 1, 3)
        self.predicted_btn = QPushButton("predicted", self)
        self.predicted_btn.setToolTip("use the predicted style scale again")
        keyboard_reachable(self.predicted_btn, "use the predicted style scale")
        self.predicted_btn.clicked.connect(lambda: session.set_style_scale(None))
        grid.addWidget(self.predicted_btn, 1, 4)
        grid.addWidget(QLabel("lip opening", self), 2, 0)
        self.lip_label = FrameReadout("00.00 mm at this frame   predicted 00.00 mm (+00.00)", self)
        self.lip_label.setText("-")
        self.lip_label.setToolTip("upper to lower lip on the midline at this frame (mm): with "
                                  "your overrides, and as the model predicts for this clip")
        grid.addWidget(self.lip_label, 2, 1, 1, 4)

        grid.addWidget(QLabel("slot", self), 3, 0)
        self.slot_combo = QComboBox(self)
        keyboard_reachable(self.slot_combo, "selected slot")
        self.slot_combo.setToolTip("the selected slot (the slot inspector shows the same one)")
        self.slot_combo.currentIndexChanged.connect(self._slot_selected)
        grid.addWidget(self.slot_combo, 3, 1)
        self.slot_weight = self._entry(3, "override this slot's style weight",
                                       self._weight_changed)
        grid.addWidget(self.slot_weight, 3, 2)
        self.clear_slot_btn = QPushButton("clear", self)
        self.clear_slot_btn.setToolTip("remove this slot's override")
        keyboard_reachable(self.clear_slot_btn, "clear this slot's override")
        self.clear_slot_btn.clicked.connect(
            lambda: session.set_slot_weight(self.slot_combo.currentIndex(), None))
        grid.addWidget(self.clear_slot_btn, 3, 3)
        buttons = QHBoxLayout()
        made: list[QToolButton] = []
        for aid in ("style.generic", "style.reset", "view.difference", "style.closure"):
            if aid in actions:
                b = QToolButton(self)
                b.setDefaultAction(actions[aid])
                keyboard_reachable(b, actions[aid].text())
                buttons.addWidget(b)
                made.append(b)
        self.generic_btn, self.reset_btn = made[0], made[1]
        self.pending_label = QLabel("", self)
        buttons.addWidget(self.pending_label, 1)
        grid.addLayout(buttons, 4, 0, 1, 5)
        lay.addLayout(grid)
        install_help(self, "style")
        self._labels: list[str] | None = None
        self.on("result", self._on_result)
        self.on("reference", self._on_reference)
        self.on_frame(self._show_lip)
        self.on("overrides", lambda ov: self._on_overrides())
        self.on("engine", lambda e: self._on_engine())
        self.on("slot", self._show_slot)
        self._on_engine()
        if session.result is not None:
            self._on_result(session.result)
            if session.reference is not None:
                self._on_reference(session.reference)

    # -- helpers ---------------------------------------------------------------------------
    def _entry(self, decimals: int, tip: str, changed: Callable[[float], None]) -> QDoubleSpinBox:
        """A numeric entry over the overrides' whole range (``-OVERRIDE_LIMIT`` ..
        ``OVERRIDE_LIMIT``: a release model's scale can be negative) that acts on Enter (not
        on every key)."""
        spin = QDoubleSpinBox(self)
        spin.setMaximumWidth(80)
        spin.setRange(-OVERRIDE_LIMIT, OVERRIDE_LIMIT)
        spin.setDecimals(decimals)
        spin.setSingleStep(0.05)
        spin.setKeyboardTracking(False)
        spin.setToolTip(tip)
        spin.setAccessibleName(tip)
        spin.valueChanged.connect(changed)
        return spin

    def _on_engine(self) -> None:
        e = self.session.engine
        labels = list(e.slot_labels) if e is not None else []
        if labels == self._labels:
            return
        self._labels = labels
        self.slot_combo.blockSignals(True)
        self.slot_combo.clear()
        for i, name in enumerate(labels):
            self.slot_combo.addItem(f"{i}: {name}")
        self.slot_combo.setCurrentIndex(min(self.session.slot, len(labels) - 1))
        self.slot_combo.blockSignals(False)
        label_every_slot(self.plot.getAxis("bottom"), self.plot.getAxis("top"), labels)

    def _hover_bar(self, slot: int) -> str | None:
        r = self.session.result
        if r is None or not 0 <= slot < r.style_weights.size:
            return None
        return (f"slot {slot_name(self._labels, slot)}   predicted w_s = "
                f"{r.predicted_style_weights[slot]:.3f}   used {r.style_weights[slot]:.3f}")

    def _bar_clicked(self, x: float) -> None:
        n = self.slot_combo.count()
        if n:
            slot = int(np.clip(round(x), 0, n - 1))
            self.session.select_slot(slot)
            if self.on_slot is not None:
                self.on_slot(slot)

    def _slot_selected(self, i: int) -> None:
        if i >= 0:
            self.session.select_slot(i)
        self._show_slot(i)

    def _show_slot(self, i: int) -> None:
        """Show slot ``i`` as selected (the session's selection changed)."""
        if 0 <= i < self.slot_combo.count() and self.slot_combo.currentIndex() != i:
            self.slot_combo.blockSignals(True)
            self.slot_combo.setCurrentIndex(i)
            self.slot_combo.blockSignals(False)
        self.sel_line.setValue(i)
        asked = dict(self.session.overrides.slot_weights)
        r = self.session.result
        value = asked.get(i)
        if value is None and r is not None and 0 <= i < r.style_weights.size:
            value = float(r.style_weights[i])
        if value is not None:
            self.slot_weight.blockSignals(True)
            self.slot_weight.setValue(value)
            self.slot_weight.blockSignals(False)
        generic = self.session.overrides.generic
        self.slot_weight.setEnabled(not generic)
        self.slot_weight.setToolTip("slot overrides do not apply to the generic memory" if generic
                                    else "override this slot's style weight")

    def _weight_changed(self, w: float) -> None:
        i = self.slot_combo.currentIndex()
        if i >= 0:
            self.session.set_slot_weight(i, float(w))

    def slider_scale(self) -> float:
        """The style scale the slider's position stands for."""
        return self.scale_slider.value() * SCALE_STEP

    def _slider_changed(self, v: int) -> None:
        scale = round(v * SCALE_STEP, 2)
        self._set_value_quiet(scale)
        self.session.set_style_scale(scale)
        self._update_pending()

    def _value_entered(self, scale: float) -> None:
        scale = round(float(scale), 2)
        self.scale_slider.blockSignals(True)
        self.scale_slider.setValue(int(round(min(scale, SCALE_MAX) / SCALE_STEP)))
        self.scale_slider.blockSignals(False)
        self.session.set_style_scale(scale)
        self._update_pending()

    def set_slider_scale(self, scale: float) -> None:
        """Move the slider to ``scale`` as if the user dragged it (emits set_style_scale)."""
        self.scale_slider.setValue(int(round(scale / SCALE_STEP)))

    def set_scale_value(self, scale: float) -> None:
        """Type ``scale`` into the numeric box as the user would (emits set_style_scale)."""
        self.scale_value.setValue(float(scale))

    def _set_value_quiet(self, scale: float) -> None:
        self.scale_value.blockSignals(True)
        self.scale_value.setValue(float(scale))
        self.scale_value.blockSignals(False)

    def _update_pending(self) -> None:
        self.pending_label.setText("decoding..." if self.session.decode_pending else "")

    def _on_overrides(self) -> None:
        self._show_slot(self.slot_combo.currentIndex())
        self._update_pending()

    def _on_reference(self, ref: InferenceResult | None) -> None:
        self._show_lip(self.session.frame)

    def _show_lip(self, frame: int) -> None:
        """The lip opening at ``frame`` (mm), with the overrides and as predicted: one frame
        of each result (:meth:`memorytalker.media.face.FaceAsset.lip_gap`), so long clips
        stay cheap."""
        r, ref = self.session.result, self.session.reference
        if r is None:
            self.lip_label.setText("-")
            return
        face = bundled_face_for(int(r.vertices.shape[1]))
        if face is None or not len(face.lip_gap_pairs):
            self.lip_label.setText("n/a: the bundled head's lip pairs do not fit this mesh")
            return
        f = min(int(frame), r.n_frames - 1)
        now = float(face.lip_gap(r.vertices[f])[0]) * 1000.0
        text = f"{now:.2f} mm at this frame"
        if ref is r:
            text += "   (= predicted)"
        elif ref is not None and ref.n_frames == r.n_frames:
            pred = float(face.lip_gap(ref.vertices[f])[0]) * 1000.0
            text += f"   predicted {pred:.2f} mm ({now - pred:+.2f})"
        self.lip_label.setText(text)

    def _on_result(self, r: InferenceResult) -> None:
        self.pred_bars.set(r.predicted_style_weights)
        self.used_bars.set(r.style_weights)
        both = np.concatenate([np.ravel(r.predicted_style_weights), np.ravel(r.style_weights)])
        top = float(max(both.max(initial=0.0), 0.0))
        bottom = float(min(both.min(initial=0.0), 0.0))
        if top - bottom < 1e-6:
            top = 1e-3
        n = r.style_weights.size
        self.plot.setXRange(-0.6, n - 0.4, padding=0)
        self.plot.setYRange(bottom * 1.08, top * 1.3, padding=0)   # head room for the legend
        ov = r.overrides
        src = "generic memory (weights = 1)" if ov.generic else (
            "overridden" if ov.style_scale is not None else "predicted")
        self.scale_label.setText(
            "<span style='color:#999'>\u25a0</span> predicted "
            "<span style='color:#3b6ea5'>\u25a0</span> used &nbsp; "
            f"predicted scale {r.predicted_style_scale:.3f}, used {r.style_scale:.3f} ({src})"
            + (f", slot overrides: {len(ov.slot_weights)}"
               + (" (ignored with the generic memory)" if ov.generic else "")
               if ov.slot_weights else ""))
        pred = float(r.predicted_style_scale)
        self.scale_slider.set_marks([(int(round(min(max(pred, 0.0), SCALE_MAX) / SCALE_STEP)),
                                      f"pred {pred:.2f}", "#555555"),
                                     (int(round(1.0 / SCALE_STEP)), "1.0", "#d62728")])
        # the slider shows the scale asked for: a decode shown while a newer one runs (a drag)
        # must not pull it back
        asked = self.session.overrides.style_scale
        shown = r.style_scale if asked is None or self.session.overrides.generic else asked
        self.scale_slider.blockSignals(True)
        self.scale_slider.setValue(int(round(min(max(shown, 0.0), SCALE_MAX) / SCALE_STEP)))
        self.scale_slider.blockSignals(False)
        self._set_value_quiet(round(float(shown), 2))
        self._show_lip(self.session.frame)
        self._show_slot(self.slot_combo.currentIndex())
        self._update_pending()
