"""The comparison window's own transport and timeline (draws a
:class:`memorytalker.studio.compare.Comparison`, which holds the clock and the commands).

:class:`CompareTransport` is the play / step / loop buttons (bound to the window's actions, so
a button, its key and a test do the same), the scrub slider, the time read-out and the keys
written out. :class:`PaneTimeline` draws the whole comparison on one time axis as long as the
longest pane: one lane per pane in its colour up to where the pane ends, the playhead, and,
with a ground-truth pane, the error of each pane against it over time
(:meth:`Comparison.error_curves`); a click anywhere seeks there.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtGui import QFont
from PySide6.QtWidgets import QHBoxLayout, QLabel, QSlider, QToolButton, QVBoxLayout, QWidget

from app.panels import MIN_PLOT_HEIGHT, _plain_plot, hover, set_title, unsubscribe_all
from app.readout import FrameReadout
from app.time_axis import ClockAxis, Playhead
from memorytalker.utils.timeline import frame_text

#: (action id, button text, title, keys, tip) of the comparison's transport, in button order.
TRANSPORT_ACTIONS = (
    ("compare.home", "|\u25c0", "First Frame", ("Home",), ""),
    ("compare.back", "\u25c0 1", "Step Back", ("Left", ","), ""),
    ("compare.play", "\u25b6", "Play/Pause", ("Space",), "the chosen pane's sound plays at 1x"),
    ("compare.forward", "1 \u25b6", "Step Forward", ("Right", "."), ""),
    ("compare.end", "\u25b6|", "Last Frame", ("End",), "the end of the longest pane"),
    ("compare.loop", "loop", "Loop", ("L",), "play the comparison again and again"),
)
KEYS_HINT = ("Space play/pause \u00b7 \u2190/\u2192 step (Shift: 10) \u00b7 Home/End \u00b7 L loop "
             "\u00b7 click the timeline to seek")
LANE_PX = 15


class CompareTransport(QWidget):
    """Buttons (the window's ``compare.*`` actions), scrub slider, time and frame read-out
    over the longest pane, and the keys written out."""

    def __init__(self, model: Any, actions: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.model = model
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 0, 2, 0)
        lay.setSpacing(0)
        row = QHBoxLayout()
        row.setContentsMargins(0, 0, 0, 0)
        self.buttons: dict[str, QToolButton] = {}
        for aid, text, *_rest in TRANSPORT_ACTIONS:
            b = QToolButton(self)
            b.setDefaultAction(actions[aid])
            b.setText(text)
            b.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextOnly)
            b.setFocusPolicy(Qt.FocusPolicy.NoFocus)
            row.addWidget(b)
            self.buttons[aid] = b
        self.slider = QSlider(Qt.Orientation.Horizontal, self)
        self.slider.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        self.slider.setToolTip("scrub: the comparison's playhead, as long as the longest pane")
        self.slider.valueChanged.connect(self._slider_moved)
        row.addWidget(self.slider, 1)
        self.readout = FrameReadout(" 000.000 / 000.00 s   frame 00000 / 00000 ", self)
        self.readout.setFont(QFont("DejaVu Sans Mono", 9))
        self.readout.setToolTip("time / length of the longest pane, frame index / frame count")
        row.addWidget(self.readout)
        lay.addLayout(row)
        self.keys = QLabel(KEYS_HINT, self)
        self.keys.setStyleSheet("color: #555; font-size: 10px;")
        lay.addWidget(self.keys)
        self._unsub = [model.subscribe("frame", self._on_frame)]
        for ev in ("added", "removed", "changed"):
            self._unsub.append(model.subscribe(ev, lambda _a: self.refresh()))
        self.refresh()

    def _slider_moved(self, v: int) -> None:
        if v != self.model.frame:
            self.model.seek(v)

    def refresh(self) -> None:
        """The slider's range: the clock's frames (the longest pane)."""
        m = self.model
        self.slider.blockSignals(True)
        self.slider.setRange(0, max(0, m.n_frames - 1))
        self.slider.setPageStep(max(1, int(m.fps)))
        self.slider.blockSignals(False)
        self._on_frame(m.frame)

    def _on_frame(self, frame: int) -> None:
        m = self.model
        self.slider.blockSignals(True)
        self.slider.setValue(int(frame))
        self.slider.blockSignals(False)
        n = m.n_frames
        self.readout.setText("no panes" if n == 0 else
                             f"{frame / m.fps:7.3f} / {n / m.fps:.2f} s   {frame_text(frame, n)}")

    def detach(self) -> None:
        unsubscribe_all(self._unsub)


class PaneTimeline(pg.GraphicsLayoutWidget):
    """One lane per pane over the comparison's time axis (seconds, as long as the longest
    pane): a bar in the pane's colour up to its end, "ended" after it; the playhead; with a
    ground-truth pane, a plot of each pane's error against it per frame. Click to seek.

    Attributes:
        lanes: the lanes plot; errors: the error plot (hidden without a ground-truth pane);
        curves: {pane name: the error values drawn (mm)}; notes: why a pane has no curve.
    """

    def __init__(self, model: Any, colors: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.model = model
        self.colors = colors                       # callable: pane index -> colour
        self.ci.layout.setContentsMargins(2, 2, 2, 2)
        self.ci.layout.setVerticalSpacing(2)
        axis = ClockAxis("bottom")
        self.lanes = _plain_plot(self.addPlot(row=0, col=0, axisItems={"bottom": axis}))
        self.lanes.hideAxis("left")
        self.lanes.getViewBox().setDefaultPadding(0.0)
        self.errors = _plain_plot(self.addPlot(row=1, col=0, axisItems={"bottom": ClockAxis("bottom")}))
        self.errors.setLabel("left", "mm")
        self.errors.setXLink(self.lanes)
        self.errors.getAxis("left").setWidth(36)
        self.lanes.getAxis("left").setWidth(36)
        self.lanes.showAxis("left")
        self.lanes.getAxis("left").setStyle(showValues=False, tickLength=0)
        self.readout_text = ""
        hover(self.errors, self._hover, self._set_readout)
        self.playheads = [Playhead(), Playhead()]
        self.lanes.addItem(self.playheads[0], ignoreBounds=True)
        self.errors.addItem(self.playheads[1], ignoreBounds=True)
        self._items: list[Any] = []
        self._curve_items: list[Any] = []
        self.curves: dict[str, np.ndarray] = {}
        self.notes: list[str] = []
        self.scene().sigMouseClicked.connect(self._clicked)
        self._unsub = [model.subscribe("frame", self._on_frame)]
        for ev in ("added", "removed", "changed"):
            self._unsub.append(model.subscribe(ev, lambda _a: self.refresh()))
        self.refresh()

    # -- drawing -------------------------------------------------------------------------
    def refresh(self) -> None:
        """Redraw the lanes and the error curves (panes came, went or changed)."""
        m = self.model
        for it in self._items:
            self.lanes.removeItem(it)
        self._items = []
        k = len(m.panes)
        dur = max(m.duration_s, 1e-3)
        for i, p in enumerate(m.panes):
            y = k - 1 - i                               # pane 1 on top
            color = self.colors(i)
            bar = pg.BarGraphItem(x0=[0.0], x1=[p.duration_s], y=[y], height=0.7, brush=color, pen=None)
            self.lanes.addItem(bar)
            self._items.append(bar)
            ended = p.duration_s < dur - 1e-6
            text = pg.TextItem(f"{i + 1} {p.name}" + (f"  (ends {p.duration_s:.2f} s)" if ended else ""),
                               color="k", fill=pg.mkBrush(255, 255, 255, 190), anchor=(0, 0.5))
            text.setPos(0.0, y)
            self.lanes.addItem(text)
            self._items.append(text)
            if ended:                                   # after its end: a hatched "ended" lane
                rest = pg.BarGraphItem(x0=[p.duration_s], x1=[dur], y=[y], height=0.7,
                                       brush=pg.mkBrush(color, style=Qt.BrushStyle.BDiagPattern),
                                       pen=pg.mkPen(color))
                self.lanes.addItem(rest)
                self._items.append(rest)
        self.lanes.setYRange(-0.5, max(1, k) - 0.5, padding=0)
        self.lanes.getViewBox().setLimits(xMin=0.0, xMax=dur)
        self.lanes.setXRange(0.0, dur, padding=0)
        self.playheads[0].set_span(-0.5, max(1, k) - 0.5)
        self.lanes.setFixedHeight(LANE_PX * max(1, k) + 24)
        self._draw_errors()
        self._on_frame(m.frame)

    def _draw_errors(self) -> None:
        m = self.model
        for it in self._curve_items:
            self.errors.removeItem(it)
        self._curve_items = []
        self.curves = {}
        gt = m.ground_truth_pane
        curves, self.notes = m.error_curves() if gt is not None else ([], [])
        self.errors.setVisible(bool(curves) or gt is not None)
        if gt is None:
            self.setFixedHeight(self.lanes.height() + 8)
            return
        top = 1e-3
        fps = gt.fps
        for c in curves:
            i = m.panes.index(c.pane)
            x = np.arange(c.values.size) / fps
            item = self.errors.plot(x, c.values, pen=pg.mkPen(self.colors(i), width=2),
                                    name=c.pane.name)
            self._curve_items.append(item)
            self.curves[c.pane.name] = c.values
            top = max(top, float(np.nanmax(c.values)) if c.values.size else 0.0)
        whats = sorted({c.what for c in curves})
        set_title(self.errors, f"error against the ground truth ({gt.name}) per frame: "
                  + (", ".join(whats) if whats else "no pane to compare"), "mm")
        self.errors.setToolTip("\n".join(self.notes) if self.notes else
                               "click to seek; max lip-vertex error: the largest distance of a lip "
                               "vertex from the ground truth in that frame (LVE's term, in mm)")
        self.errors.setYRange(0.0, top * 1.1, padding=0)
        self.playheads[1].set_span(0.0, top * 1.1)
        self.errors.setMinimumHeight(MIN_PLOT_HEIGHT)
        self.setFixedHeight(self.lanes.height() + MIN_PLOT_HEIGHT + 12)

    def _on_frame(self, frame: int) -> None:
        t = int(frame) / self.model.fps
        for ph in self.playheads:
            ph.setValue(t)

    def _hover(self, x: float, _y: float) -> str | None:
        gt = self.model.ground_truth_pane
        if gt is None or not self.curves:
            return None
        k = int(np.floor(x * gt.fps))
        parts = [f"{name} {v[k]:.2f} mm" for name, v in self.curves.items() if 0 <= k < v.size]
        return f"{frame_text(k, gt.n_frames)}:  " + "   ".join(parts) if parts else None

    def _set_readout(self, text: str) -> None:
        self.readout_text = text
        self.errors.setToolTip(text or ("\n".join(self.notes) if self.notes else ""))

    def _clicked(self, ev) -> None:
        if ev.button() != Qt.MouseButton.LeftButton:
            return
        for plot in (self.lanes, self.errors):
            vb = plot.getViewBox()
            if plot.isVisible() and vb.sceneBoundingRect().contains(ev.scenePos()):
                self.seek_to(float(vb.mapSceneToView(ev.scenePos()).x()))
                ev.accept()
                return

    def seek_to(self, seconds: float) -> None:
        """Seek the comparison to ``seconds`` (a click on the timeline or an error curve)."""
        self.model.seek_time(max(0.0, float(seconds)))

    def detach(self) -> None:
        unsubscribe_all(self._unsub)
