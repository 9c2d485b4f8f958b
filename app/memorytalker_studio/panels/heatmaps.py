"""The heatmap panels: a result's internals as (rows x frames) images on a frame axis, with the
playhead and colour bars in their units. :class:`KeyAddressPanel` shows the key address K
(slots x frames, weights that sum to 1 per frame) and this frame's K[t, :] as bars;
:class:`RetrievedPanel` the retrieved memory features (channels x frames), the stylised minus
generic retrieval and this frame's vectors. Both keep to a :class:`memorytalker_studio.time_axis.TimeNavigator`'s
range and draw only its frames."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import TYPE_CHECKING

import numpy as np
import pyqtgraph as pg
from PySide6.QtWidgets import QVBoxLayout, QWidget

from memorytalker.model.inference import InferenceResult
from memorytalker.utils.timeline import frame_text
from memorytalker_studio.help import install_help
from memorytalker_studio.panels.base import Panel
from memorytalker_studio.plotkit import (
    DIFF_CMAP,
    HEAT_CMAP,
    MIN_PLOT_HEIGHT,
    PLOT_CHROME,
    SELECTED_PEN,
    SLOT_LABEL_PX,
    Bars,
    Steps,
    click_to_seek,
    colormap,
    hover,
    label_every_slot,
    on_click,
    plain_plot,
    set_title,
    slot_name,
)
from memorytalker_studio.time_axis import Playhead, TimeNavigator

if TYPE_CHECKING:
    from memorytalker.studio.compare import ComparisonPane
    from memorytalker.studio.session import Session

MAX_HEAT_COLUMNS = 1500
"""Frames a heatmap draws at once (more are decimated)."""


class _Heatmap:
    """An ImageItem (rows x frames) in a PlotItem with a playhead line, a colour bar with
    its unit, named axes and click-to-seek."""

    def __init__(self, layout: pg.GraphicsLayoutWidget, session: Session | ComparisonPane, title: tuple[str, str],
                 cmap: str = HEAT_CMAP, row: int = 0, col: int = 0, *, units: str = "",
                 rows_name: str = "slot") -> None:
        self.plot = plain_plot(layout.addPlot(row=row, col=col))
        set_title(self.plot, *title)
        self.plot.setLabel("left", rows_name)
        self.plot.setLabel("bottom", "frame")
        self.image = pg.ImageItem()
        self.image.setColorMap(colormap(cmap))
        self.plot.addItem(self.image)
        self.bar = pg.ColorBarItem(values=(0.0, 1.0), colorMap=colormap(cmap), label=units,
                                   interactive=False, width=10)
        self.bar.setImageItem(self.image, insert_in=self.plot)
        self.playhead = Playhead()
        self.plot.addItem(self.playhead, ignoreBounds=True)
        self.data = np.zeros((0, 0), np.float32)
        self.levels = (0.0, 1.0)
        self._range: tuple[int, int] | None = None
        click_to_seek(self.plot, lambda x: session.seek(int(np.floor(max(0.0, x)))))

    def set(self, data: np.ndarray, levels: tuple[float, float]) -> None:
        """``data`` (rows, T): rows bottom-to-top, one column per frame."""
        self.data = np.asarray(data, dtype=np.float32)
        self.levels = levels
        rows = self.data.shape[0]
        self.bar.setLevels(levels)
        self._draw()
        self.plot.setYRange(-0.5, rows - 0.5, padding=0)     # x: the navigator's time range
        self.playhead.set_span(-0.5, rows - 0.5)

    def show(self, lo: int, hi: int) -> None:
        """Draw frames ``lo..hi`` (the visible range, in frames): only they become an image,
        at most :data:`MAX_HEAT_COLUMNS` columns (a long clip's whole is decimated)."""
        self._range = (int(lo), int(hi))
        if self.data.size:
            self._draw()

    def _draw(self) -> None:
        rows, t = self.data.shape
        lo, hi = (0, t) if self._range is None else self._range
        lo, hi = max(0, min(lo, t - 1)), max(1, min(max(hi, lo + 1), t))
        step = max(1, -(-(hi - lo) // MAX_HEAT_COLUMNS))
        cols = np.ascontiguousarray(self.data[:, lo:hi:step])
        self.image.setImage(cols, levels=self.levels)
        self.image.setRect(float(lo), -0.5, float(cols.shape[1] * step), float(rows))

    def cell(self, x: float, y: float) -> tuple[int, int] | None:
        """(row, frame) under data point (x, y), or None outside the image."""
        rows, t = self.data.shape
        r, f = int(round(y)), int(np.floor(x))
        return (r, f) if 0 <= r < rows and 0 <= f < t else None

    def move(self, frame: int) -> None:
        self.playhead.setValue(frame + 0.5)


class _HeatmapPanel(Panel):
    """Base of the panels that show the session result as (rows x frames) heatmaps with a
    playhead: creates ``self.glw``; a subclass adds ``self.heat`` (:class:`_Heatmap`),
    implements ``_on_result(result)`` and ``_show_frame(result, frame)``, and then calls
    :meth:`_follow_session`."""

    heat: _Heatmap

    def __init__(self, session: Session | ComparisonPane, parent: QWidget | None = None, *,
                 own_readout: bool = False, navigator: TimeNavigator | None = None) -> None:
        super().__init__(session, parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.setSpacing(0)
        self.glw = pg.GraphicsLayoutWidget(self)
        lay.addWidget(self.glw, 1)
        if own_readout:
            self._own_readout(lay)
        self.navigator = navigator if navigator is not None else TimeNavigator(session, self)

    def _follow_session(self) -> None:
        """Subscribe to "result" and "frame"; show the current result if there is one; put
        the heatmaps on the navigator's time range."""
        self.on("result", self._on_result)
        self.on_frame(self._on_frame, when_hidden=True)   # a tab behind another: caught up when shown
        r = self.internals()
        if r is not None:
            self._on_result(r)
        for heat in self.heatmaps():
            self.navigator.add_plot(heat.plot)        # frames: fps units per second
        self.navigator.changed.connect(self._on_range)
        self._on_range(*self.navigator.visible())

    def heatmaps(self) -> list[_Heatmap]:
        return [self.heat]

    def internals(self) -> InferenceResult | None:
        """The session's result, the model's internals with it; None with no result (a
        ground-truth pane has no internals: the comparison window shows no heatmaps for it)."""
        r = self.session.result
        return r if isinstance(r, InferenceResult) else None

    def detach(self) -> None:
        super().detach()
        if self.navigator.parent() is self:
            self.navigator.detach()

    def _on_range(self, lo_s: float, hi_s: float) -> None:
        fps = self.session.fps
        for heat in self.heatmaps():
            heat.show(int(np.floor(lo_s * fps)) - 1, int(np.ceil(hi_s * fps)) + 1)

    def _on_result(self, result: InferenceResult) -> None:
        raise NotImplementedError

    def _on_frame(self, frame: int) -> None:
        r = self.internals()
        if r is None:
            return
        frame = min(frame, r.n_frames - 1)   # a shorter result holds its last frame
        for heat in self.heatmaps():
            heat.move(frame)
        self._show_frame(r, frame)

    def _show_frame(self, result: InferenceResult, frame: int) -> None:
        """Update the per-frame views for ``frame`` (already clamped, heatmap moved)."""
        raise NotImplementedError

    def _time(self, frame: int) -> str:
        return f"{frame_text(frame, self.session.n_frames)} ({frame / self.session.fps:.3f} s)"


class KeyAddressPanel(_HeatmapPanel):
    """Key address (slots x frames) heatmap with the playhead, and the current frame's
    key-address vector as bars aligned with the heatmap rows; every slot row is named.

    Args:
        on_slot: called with a slot index when a heatmap cell or a bar is clicked (the main
            window opens that slot in the inspector); None: clicks only seek.
        own_readout: show the hover read-out in a line under the plots.
    """

    def __init__(self, session: Session | ComparisonPane, parent: QWidget | None = None, *,
                 on_slot: Callable[[int], None] | None = None, own_readout: bool = False,
                 navigator: TimeNavigator | None = None) -> None:
        super().__init__(session, parent, own_readout=own_readout, navigator=navigator)
        self.on_slot = on_slot
        self.heat = _Heatmap(self.glw, session, (
            "Key address: which memory slot each frame reads", "K = softmax(\u03ba \u00b7 logits)"),
            units="weight (column sums to 1)")
        self.heat.plot.showAxis("right")
        self.bars_plot = plain_plot(self.glw.addPlot(row=0, col=1))
        set_title(self.bars_plot, "this frame", "K[t, :]")
        self.bars_plot.setLabel("bottom", "weight")
        self.bars_plot.setYLink(self.heat.plot)
        self.bars_plot.getAxis("left").setStyle(showValues=False)
        self.bars_plot.setXRange(0, 1, padding=0.02)
        # three ticks: the column is often ~50 px wide, where automatic ticks overprint
        self.bars_plot.getAxis("bottom").setTicks([[(0.0, "0"), (0.5, "0.5"), (1.0, "1")], []])
        self.glw.ci.layout.setColumnStretchFactor(0, 5)
        self.glw.ci.layout.setColumnStretchFactor(1, 1)
        self.bars = Bars("#3b6ea5", horizontal=True)
        self.bars_plot.addItem(self.bars)
        self.sel_lines = [pg.InfiniteLine(0, angle=0, pen=SELECTED_PEN) for _ in range(2)]
        self.heat.plot.addItem(self.sel_lines[0])
        self.bars_plot.addItem(self.sel_lines[1])
        self.glw.setMinimumHeight(2 * MIN_PLOT_HEIGHT)
        self._labels: list[str] | None = None
        on_click(self.heat.plot, self._heat_clicked)
        on_click(self.bars_plot, lambda x, y: self._slot_clicked(int(round(y))))
        hover(self.heat.plot, self._hover_heat, self.readout.emit)
        hover(self.bars_plot, lambda x, y: self._hover_bar(int(round(y))), self.readout.emit)
        install_help(self, "keys")
        if hasattr(session, "select_slot"):
            self.on("slot", self._show_selected)
        self._follow_session()
        self._show_selected(getattr(session, "slot", 0))

    def _show_selected(self, slot: int) -> None:
        for line in self.sel_lines:
            line.setValue(float(slot))

    def _heat_clicked(self, x: float, y: float) -> None:
        cell = self.heat.cell(x, y)
        if cell is not None:
            self._slot_clicked(cell[0])

    def _slot_clicked(self, slot: int) -> None:
        if self.on_slot is not None and self._labels and 0 <= slot < len(self._labels):
            self.on_slot(slot)

    def _hover_heat(self, x: float, y: float) -> str | None:
        cell = self.heat.cell(x, y)
        if cell is None:
            return None
        slot, frame = cell
        return (f"slot {slot_name(self._labels, slot)}   {self._time(frame)}   "
                f"K = {self.heat.data[slot, frame]:.3f}")

    def _hover_bar(self, slot: int) -> str | None:
        r = self.internals()
        if r is None or not 0 <= slot < r.key_address.shape[1]:
            return None
        f = min(self.session.frame, r.n_frames - 1)
        return f"slot {slot_name(self._labels, slot)}   {self._time(f)}   K = {r.key_address[f, slot]:.3f}"

    def _on_result(self, result: InferenceResult) -> None:
        ka = np.asarray(result.key_address)            # (T, n)
        shown = self.heat.data
        if shown.shape != ka.T.shape or not np.array_equal(shown, ka.T):   # overrides keep it
            self.heat.set(ka.T, levels=(0.0, max(1e-6, float(ka.max()))))
        labels = self.slot_labels(ka.shape[1])
        if labels != self._labels:
            self._labels = labels
            label_every_slot(self.heat.plot.getAxis("left"), self.heat.plot.getAxis("right"), labels)
            # every name readable: two rows per name on each side
            need = SLOT_LABEL_PX * ((len(labels) + 1) // 2) + PLOT_CHROME + 8
            self.glw.setMinimumHeight(max(2 * MIN_PLOT_HEIGHT, need))
        self.bars_plot.setXRange(0, max(1e-6, float(ka.max())), padding=0.02)
        self._on_frame(self.session.frame)

    def _show_frame(self, r: InferenceResult, frame: int) -> None:
        self.bars.set(r.key_address[frame])


class RetrievedPanel(_HeatmapPanel):
    """Retrieved memory features over time (channels x frames), the stylised minus generic
    retrieval, and the current frame's vectors."""

    session: Session

    def __init__(self, session: Session, parent: QWidget | None = None, *,
                 navigator: TimeNavigator | None = None) -> None:
        super().__init__(session, parent, navigator=navigator)
        self.heat = _Heatmap(self.glw, session, (
            "Retrieved memory: what the decoder reads", "K \u00b7 diag(w_s) \u00b7 M"),
            row=0, units="feature value", rows_name="channel")
        self.heat.plot.hideAxis("bottom")              # the frame axis is shown once, below
        self.diff = _Heatmap(self.glw, session, (
            "What the style changes: stylised minus generic", "K\u00b7diag(w_s)\u00b7M \u2212 K\u00b7M"),
            DIFF_CMAP, row=1, units="difference", rows_name="channel")
        self.vec_plot = plain_plot(self.glw.addPlot(row=2, col=0))
        set_title(self.vec_plot, "this frame", "stylised (blue), generic (grey)")
        self.vec_plot.setLabel("bottom", "channel")
        self.vec_plot.setLabel("left", "value")
        self.generic_curve = Steps("#999999", 1.0)
        self.curve = Steps("#3b6ea5", 1.5)
        self.vec_plot.addItem(self.generic_curve)
        self.vec_plot.addItem(self.curve)
        self.glw.setMinimumHeight(3 * MIN_PLOT_HEIGHT)
        for row in range(3):
            self.glw.ci.layout.setRowStretchFactor(row, 1)
        for h in (self.heat, self.diff):
            hover(h.plot, partial(self._hover_heat, h), self.readout.emit)
        hover(self.vec_plot, self._hover_vec, self.readout.emit)
        install_help(self, "retrieved")
        self._follow_session()

    def heatmaps(self) -> list[_Heatmap]:
        return [self.heat, self.diff]

    def _hover_heat(self, heat: _Heatmap, x: float, y: float) -> str | None:
        cell = heat.cell(x, y)
        if cell is None:
            return None
        ch, frame = cell
        what = "retrieved" if heat is self.heat else "stylised - generic"
        return f"channel {ch}   {self._time(frame)}   {what} = {heat.data[ch, frame]:+.4f}"

    def _hover_vec(self, x: float, y: float) -> str | None:
        r = self.internals()
        ch = int(round(x))
        if r is None or not 0 <= ch < r.retrieved.shape[1]:
            return None
        f = min(self.session.frame, r.n_frames - 1)
        return (f"channel {ch}   {self._time(f)}   stylised {r.retrieved[f, ch]:+.4f}   "
                f"generic {r.generic_retrieved[f, ch]:+.4f}")

    def _on_result(self, r: InferenceResult) -> None:
        ret = np.asarray(r.retrieved)            # (T, c)
        gen = np.asarray(r.generic_retrieved)
        # magnitudes by min/max reductions (no |x| temporaries: a 10-minute clip is 1.7 M values)
        r_lo, r_hi = float(ret.min()), float(ret.max())
        rl = max(-r_lo, r_hi, 1e-6)                  # own range: detail even when tiny
        lim = max(rl, -float(gen.min()), float(gen.max()))
        self.heat.set(ret.T, levels=(-rl, rl) if r_lo < 0 else (0.0, rl))
        d = ret - gen
        dl = max(-float(d.min()), float(d.max()), 1e-6)
        self.diff.set(d.T, levels=(-dl, dl))
        self.vec_plot.setXRange(-0.5, ret.shape[1] - 0.5, padding=0)
        self.vec_plot.setYRange(min(0.0, -lim), lim, padding=0.05)
        self._on_frame(self.session.frame)

    def _show_frame(self, r: InferenceResult, frame: int) -> None:
        self.curve.set(r.retrieved[frame])
        self.generic_curve.set(r.generic_retrieved[frame])
