"""The comparison window's own transport and timeline (draws a
:class:`memorytalker.studio.compare.Comparison`, which holds the clock and the commands).

:class:`CompareTransport` is the play / step / loop buttons (bound to the window's actions, so
a button, its key and a test do the same), the scrub slider, the time read-out and the keys
written out. :class:`PaneTimeline` draws the whole comparison on one time axis as long as the
longest pane: one lane per pane in its colour up to where the pane ends, and the playhead;
:class:`ErrorTimeline` the error of each pane against a ground-truth pane over the same time
(:meth:`Comparison.error_curves`). A click on either seeks there.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtGui import QFont
from PySide6.QtWidgets import QHBoxLayout, QLabel, QSlider, QToolButton, QVBoxLayout, QWidget

from memorytalker.utils.timeline import frame_text
from memorytalker_studio.plotkit import MIN_PLOT_HEIGHT, MIN_VIEW_HEIGHT, hover, plain_plot, set_title, unsubscribe_all
from memorytalker_studio.readout import FrameReadout
from memorytalker_studio.time_axis import ClockAxis, Playhead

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
LANES_HEIGHT = MIN_VIEW_HEIGHT + 30     # the lanes' data area readable like every plot's, + axis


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


class _ClockPlot(pg.PlotWidget):
    """A plot over the comparison's time axis (seconds, clock labels) with its playhead;
    a click seeks there. Redrawn (:meth:`refresh`) when panes come, go or change."""

    def __init__(self, model: Any, colors: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent, background="w")
        self.model = model
        self.colors = colors                       # callable: pane index -> colour
        self.plot = plain_plot(self.getPlotItem())
        self.plot.setAxisItems({"bottom": ClockAxis("bottom")})
        self.plot.getViewBox().setDefaultPadding(0.0)
        self.plot.getAxis("left").setWidth(36)
        self.playhead = Playhead()
        self.plot.addItem(self.playhead, ignoreBounds=True)
        self._items: list[Any] = []
        self.plot.scene().sigMouseClicked.connect(self._clicked)
        self._unsub = [model.subscribe("frame", self._on_frame)]
        for ev in ("added", "removed", "changed"):
            self._unsub.append(model.subscribe(ev, lambda _a: self.refresh()))

    def _clear(self) -> None:
        for it in self._items:
            self.plot.removeItem(it)
        self._items = []

    def _add(self, *items: Any) -> None:
        for it in items:
            self.plot.addItem(it)
            self._items.append(it)

    def _x_range(self, dur: float) -> None:
        vb = self.plot.getViewBox()
        vb.setLimits(xMin=0.0, xMax=dur)            # the limits first: the range is clamped to them
        self.plot.setXRange(0.0, dur, padding=0)

    def refresh(self) -> None:
        raise NotImplementedError

    def _on_frame(self, frame: int) -> None:
        self.playhead.setValue(int(frame) / self.model.fps)

    def _clicked(self, ev) -> None:
        vb = self.plot.getViewBox()
        if ev.button() == Qt.MouseButton.LeftButton and vb.sceneBoundingRect().contains(ev.scenePos()):
            self.seek_to(float(vb.mapSceneToView(ev.scenePos()).x()))
            ev.accept()

    def seek_to(self, seconds: float) -> None:
        """Seek the comparison to ``seconds`` (a click on the plot)."""
        self.model.seek_time(max(0.0, float(seconds)))

    def detach(self) -> None:
        unsubscribe_all(self._unsub)


class PaneTimeline(_ClockPlot):
    """One lane per pane over the comparison's time axis (as long as the longest pane): a bar
    in the pane's colour up to its end, a pale "ended" lane after it; the playhead. Click to
    seek."""

    def __init__(self, model: Any, colors: Any, parent: QWidget | None = None) -> None:
        super().__init__(model, colors, parent)
        self.plot.getAxis("left").setStyle(showValues=False, tickLength=0)
        self.setFixedHeight(LANES_HEIGHT)
        self.setToolTip("the panes on the comparison's clock: each lane ends where its pane "
                        "ends (it then holds its last frame); click to seek")
        self.refresh()

    def refresh(self) -> None:
        """Redraw the lanes (panes came, went or changed)."""
        m = self.model
        self._clear()
        k = len(m.panes)
        dur = max(m.duration_s, 1e-3)
        for i, p in enumerate(m.panes):
            y = k - 1 - i                               # pane 1 on top
            color = self.colors(i)
            ended = p.duration_s < dur - 1e-6
            label = pg.TextItem(f"{i + 1} {p.name}" + (f"  (ends {p.duration_s:.2f} s)" if ended else ""),
                                color="k", fill=pg.mkBrush(255, 255, 255, 190), anchor=(0, 0.5))
            label.setPos(0.0, y)
            self._add(pg.BarGraphItem(x0=[0.0], x1=[p.duration_s], y=[y], height=0.7, brush=color,
                                      pen=None), label)
            if ended:                                   # after its end: a pale "ended" lane
                pale = pg.mkColor(color)
                pale.setAlpha(45)
                self._add(pg.BarGraphItem(x0=[p.duration_s], x1=[dur], y=[y], height=0.7,
                                          brush=pg.mkBrush(pale),
                                          pen=pg.mkPen(color, style=Qt.PenStyle.DotLine)))
                if dur - p.duration_s > 0.2 * dur:      # room for the words
                    note = pg.TextItem("ended (holds its last frame)", color=color, anchor=(0, 0.5))
                    note.setPos(p.duration_s, y)
                    self._add(note)
        self.plot.setYRange(-0.5, max(1, k) - 0.5, padding=0)
        self._x_range(dur)
        self.playhead.set_span(-0.5, max(1, k) - 0.5)
        self._on_frame(m.frame)


class ErrorTimeline(_ClockPlot):
    """The error of every pane against the comparison's ground-truth pane per frame
    (:meth:`~memorytalker.studio.compare.Comparison.error_curves`, mm), over the comparison's
    time axis, with the playhead; click to seek, hover for the values.

    Attributes:
        curves: {pane name: the error values drawn (mm)}; notes: why a pane has none.
    """

    def __init__(self, model: Any, colors: Any, parent: QWidget | None = None) -> None:
        super().__init__(model, colors, parent)
        self.plot.setLabel("left", "error", units=None)
        self.plot.setLabel("bottom", "time")
        self.setMinimumHeight(MIN_PLOT_HEIGHT)
        self.legend = self.plot.addLegend(offset=(-5, 5), brush=pg.mkBrush(255, 255, 255, 200),
                                          labelTextColor="k")
        self.readout_text = ""
        self.curves: dict[str, np.ndarray] = {}
        self.notes: list[str] = []
        hover(self.plot, self._hover, self._set_readout)
        self.refresh()

    def refresh(self) -> None:
        """Redraw the curves (panes came, went or changed)."""
        m = self.model
        self._clear()
        self.legend.clear()
        self.curves = {}
        gt = m.ground_truth_pane
        curves, self.notes = m.error_curves() if gt is not None else ([], [])
        top = 1e-3
        for c in curves:
            i = m.panes.index(c.pane)
            item = pg.PlotDataItem(np.arange(c.values.size) / gt.fps, c.values,
                                   pen=pg.mkPen(self.colors(i), width=2))
            self._add(item)
            self.legend.addItem(item, c.pane.name)
            self.curves[c.pane.name] = c.values
            top = max(top, float(np.nanmax(c.values)) if c.values.size else 0.0)
        whats = sorted({c.what for c in curves})
        if gt is None:
            set_title(self.plot, "error over time: add a dataset sequence's ground truth (Add pane)")
        else:
            set_title(self.plot, f"per frame against {gt.name}: "
                      + (", ".join(whats) if whats else "no pane on its clip to compare"), "mm")
        self._set_readout("")
        self._x_range(max(m.duration_s, 1e-3))
        self.plot.setYRange(0.0, top * 1.15, padding=0)
        self.playhead.set_span(0.0, top * 1.15)
        self._on_frame(m.frame)

    def _hover(self, x: float, _y: float) -> str | None:
        gt = self.model.ground_truth_pane
        if gt is None or not self.curves:
            return None
        k = int(np.floor(x * gt.fps))
        parts = [f"{name} {v[k]:.2f} mm" for name, v in self.curves.items() if 0 <= k < v.size]
        return f"{frame_text(k, gt.n_frames)}:  " + "   ".join(parts) if parts else None

    def _set_readout(self, text: str) -> None:
        self.readout_text = text
        self.setToolTip(text or "\n".join(self.notes) or
                        "click to seek. Max lip-vertex error: the largest distance of a lip vertex "
                        "from the ground truth in that frame (the term LVE averages, as mm); "
                        "lip-gap difference: |lip gap - the ground truth's| for a pane on another mesh")
