"""The dockable panels of the studio: transport, waveform, key addresses, style, retrieval, log.

Each panel observes the :class:`memorytalker.studio.session.Session` and calls its command methods.
Static content (heatmaps, the waveform, style bars) is set once per result; per frame a
panel only moves playhead lines and rewrites one small path or curve, so playback stays cheap
(no BarGraphItem is rebuilt per frame: bars are one ``QGraphicsPathItem`` path).
"""

from __future__ import annotations

import logging
from typing import Any, Callable

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QObject, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QFont, QPainterPath, QPen
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QGraphicsPathItem,
                               QGridLayout, QHBoxLayout, QLabel, QPlainTextEdit, QPushButton,
                               QSlider, QSpinBox, QToolButton, QVBoxLayout, QWidget)

from memorytalker.media.audio import SAMPLE_RATE

log = logging.getLogger(__name__)

pg.setConfigOptions(antialias=False, imageAxisOrder="row-major", background="w", foreground="k")

PLAYHEAD_PEN = pg.mkPen("#d62728", width=2)
HEAT_CMAP = "viridis"
DIFF_CMAP = "CET-D1"


def _cmap(name: str) -> pg.ColorMap:
    try:
        return pg.colormap.get(name)
    except Exception:  # noqa: BLE001 - older pyqtgraph: fall back to a built-in gradient
        return pg.ColorMap([0.0, 1.0], [(0, 0, 0), (255, 255, 255)])


def bar_path(values: np.ndarray, *, width: float = 0.8, horizontal: bool = False,
             offset: float = 0.0) -> QPainterPath:
    """One path of rectangles: bar ``k`` spans ``k + offset +- width/2`` and ``0..values[k]``
    (along y, or along x when ``horizontal``)."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    n = v.size
    c = np.arange(n, dtype=np.float64) + offset
    a, b = c - width / 2, c + width / 2
    z = np.zeros(n)
    # rectangle corners: (a,0) (a,v) (b,v) (b,0) (a,0)
    xs = np.stack([a, a, b, b, a], axis=1).reshape(-1)
    ys = np.stack([z, v, v, z, z], axis=1).reshape(-1)
    conn = np.ones(5 * n, dtype=np.int32)
    conn[4::5] = 0
    if horizontal:
        xs, ys = ys, xs
    return pg.arrayToQPath(xs, ys, connect=conn)


class Bars(QGraphicsPathItem):
    """Cheap bar chart item for a pyqtgraph plot: ``set(values)`` rewrites one path."""

    def __init__(self, color: str, *, width: float = 0.8, horizontal: bool = False,
                 offset: float = 0.0, outline: str | None = None) -> None:
        super().__init__()
        self.width, self.horizontal, self.offset = width, horizontal, offset
        self.setBrush(QBrush(QColor(color)))
        pen = QPen(QColor(outline)) if outline else QPen(Qt.PenStyle.NoPen)
        pen.setCosmetic(True)
        self.setPen(pen)
        self.values = np.zeros(0)

    def set(self, values: np.ndarray) -> None:
        self.values = np.asarray(values)
        self.setPath(bar_path(self.values, width=self.width, horizontal=self.horizontal,
                              offset=self.offset))


def _slot_ticks(labels: list[str], max_labels: int = 16) -> list[tuple[float, str]]:
    step = max(1, int(np.ceil(len(labels) / max_labels)))
    return [(float(i), labels[i]) for i in range(0, len(labels), step)]


def _small_font() -> QFont:
    f = QFont()
    f.setPointSize(7)
    return f


class _Panel(QWidget):
    """Base: subscribes to session events and unsubscribes on :meth:`detach`."""

    def __init__(self, session: Any, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.session = session
        self._unsub: list[Callable[[], None]] = []

    def on(self, event: str, fn: Callable[[Any], None]) -> None:
        self._unsub.append(self.session.subscribe(event, fn))

    def detach(self) -> None:
        unsubscribe_all(self._unsub)


def unsubscribe_all(unsubs: list[Callable[[], None]]) -> None:
    """Call every unsubscribe function in ``unsubs`` (in order) and empty the list in place."""
    for u in unsubs:
        u()
    unsubs.clear()


class _HeatmapPanel(_Panel):
    """Base of the panels that show the session result as (rows x frames) heatmaps with a
    playhead: creates ``self.glw``; a subclass adds ``self.heat`` (:class:`_Heatmap`),
    implements ``_on_result(result)`` and ``_show_frame(result, frame)``, and then calls
    :meth:`_follow_session`."""

    def __init__(self, session: Any, parent: QWidget | None = None) -> None:
        super().__init__(session, parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        self.glw = pg.GraphicsLayoutWidget(self)
        lay.addWidget(self.glw)

    def _follow_session(self) -> None:
        """Subscribe to "result" and "frame"; show the current result if there is one."""
        self.on("result", self._on_result)
        self.on("frame", self._on_frame)
        if self.session.result is not None:
            self._on_result(self.session.result)

    def _on_result(self, result: Any) -> None:
        raise NotImplementedError

    def _on_frame(self, frame: int) -> None:
        r = self.session.result
        if r is None:
            return
        frame = min(frame, r.n_frames - 1)   # a shorter result holds its last frame
        self.heat.move(frame)
        self._show_frame(r, frame)

    def _show_frame(self, result: Any, frame: int) -> None:
        """Update the per-frame views for ``frame`` (already clamped, heatmap moved)."""
        raise NotImplementedError


def _click_to_seek(plot: pg.PlotItem, seek: Callable[[float], None]) -> None:
    """Left click in ``plot``'s view box calls ``seek(x)`` (x in the plot's data units)."""

    def clicked(ev) -> None:
        if ev.button() != Qt.MouseButton.LeftButton:
            return
        vb = plot.getViewBox()
        if not vb.sceneBoundingRect().contains(ev.scenePos()):
            return
        seek(float(vb.mapSceneToView(ev.scenePos()).x()))
        ev.accept()

    plot.scene().sigMouseClicked.connect(clicked)


# --------------------------------------------------------------------------------------------
# Transport
# --------------------------------------------------------------------------------------------
class TransportBar(_Panel):
    """Buttons (bound to the window's actions), scrub slider, time/frame readout, speed,
    A/V offset."""

    def __init__(self, session: Any, actions: Any, parent: QWidget | None = None) -> None:
        super().__init__(session, parent)
        row = QHBoxLayout(self)
        row.setContentsMargins(6, 2, 6, 2)
        for aid in ("transport.home", "transport.back", "transport.play", "transport.stop",
                    "transport.forward", "transport.end", "transport.loop", "transport.every_frame"):
            b = QToolButton(self)
            b.setDefaultAction(actions[aid])
            b.setFocusPolicy(Qt.FocusPolicy.NoFocus)
            b.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextOnly)
            row.addWidget(b)
        self.slider = QSlider(Qt.Orientation.Horizontal, self)
        self.slider.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        self.slider.setRange(0, 0)
        self.slider.valueChanged.connect(self._slider_moved)
        row.addWidget(self.slider, 1)
        self.readout = QLabel("--", self)
        self.readout.setMinimumWidth(230)
        self.readout.setFont(QFont("DejaVu Sans Mono", 9))
        row.addWidget(self.readout)
        row.addWidget(QLabel("speed", self))
        self.speed = QComboBox(self)
        self.speed.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        from memorytalker.studio.transport import AV_OFFSET_LIMIT_MS, SPEEDS

        for s in SPEEDS:
            self.speed.addItem(f"{s:g}x" + ("" if s == 1.0 else " (silent)"), s)
        self.speed.setCurrentIndex(SPEEDS.index(1.0))
        self.speed.setToolTip("playback speed; audio plays only at 1x, other speeds step silently")
        self.speed.currentIndexChanged.connect(lambda i: session.set_speed(self.speed.itemData(i)))
        row.addWidget(self.speed)
        row.addWidget(QLabel("A/V offset", self))
        self.offset = QSpinBox(self)
        self.offset.setRange(-int(AV_OFFSET_LIMIT_MS), int(AV_OFFSET_LIMIT_MS))
        self.offset.setSingleStep(10)
        self.offset.setSuffix(" ms")
        self.offset.setToolTip("positive: the face lags the audio")
        self.offset.valueChanged.connect(lambda v: session.set_av_offset(v))
        row.addWidget(self.offset)
        self.on("result", lambda r: self._on_result())
        self.on("frame", self._on_frame)
        self.on("speed", self._on_speed)
        self.on("offset", lambda ms: self._set_quiet(self.offset, int(round(ms))))
        self._on_result()

    @staticmethod
    def _set_quiet(w, value) -> None:
        w.blockSignals(True)
        w.setValue(value)
        w.blockSignals(False)

    def _on_speed(self, speed: float) -> None:
        i = self.speed.findData(speed)
        if i >= 0:
            self.speed.blockSignals(True)
            self.speed.setCurrentIndex(i)
            self.speed.blockSignals(False)

    def _slider_moved(self, v: int) -> None:
        if v != self.session.frame:
            self.session.seek(v)

    def _on_result(self) -> None:
        n = self.session.n_frames
        self.slider.blockSignals(True)
        self.slider.setRange(0, max(0, n - 1))
        self.slider.setPageStep(max(1, int(self.session.fps)))
        self.slider.blockSignals(False)
        self._on_frame(self.session.frame)

    def _on_frame(self, frame: int) -> None:
        s = self.session
        self._set_quiet(self.slider, frame)
        n = s.n_frames
        if n == 0:
            self.readout.setText("no clip")
            return
        self.readout.setText(f"{frame / s.fps:7.3f} / {n / s.fps:.2f} s   "
                             f"frame {frame:>4d} / {n - 1}")


# --------------------------------------------------------------------------------------------
# Waveform / mel
# --------------------------------------------------------------------------------------------
class WaveformPanel(_Panel):
    """The clip's waveform (min/max envelope) or log-mel spectrogram, with the playhead and
    the loop range; click or drag the playhead to seek."""

    def __init__(self, session: Any, parent: QWidget | None = None) -> None:
        super().__init__(session, parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        top = QHBoxLayout()
        self.mel_box = QCheckBox("mel spectrogram", self)
        self.mel_box.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        self.mel_box.toggled.connect(self.set_mel)
        top.addWidget(self.mel_box)
        top.addStretch(1)
        lay.addLayout(top)
        self.widget = pg.PlotWidget(self)
        self.plot = self.widget.getPlotItem()
        self.plot.setMenuEnabled(False)
        self.plot.setMouseEnabled(x=False, y=False)
        self.plot.hideButtons()
        self.plot.setLabel("bottom", "time", units="s")
        self.plot.showAxis("left", False)
        self.curve = pg.PlotDataItem(pen=pg.mkPen("#3b6ea5"))
        self.plot.addItem(self.curve)
        self.mel = pg.ImageItem()
        self.mel.setColorMap(_cmap("magma") if self._has("magma") else _cmap(HEAT_CMAP))
        self.mel.setVisible(False)
        self.plot.addItem(self.mel)
        self.region = pg.LinearRegionItem(movable=False, brush=pg.mkBrush(255, 200, 0, 50))
        self.region.setVisible(False)
        self.region.setZValue(5)
        self.plot.addItem(self.region)
        self.playhead = pg.InfiniteLine(0.0, angle=90, pen=PLAYHEAD_PEN, movable=True)
        self.playhead.setZValue(10)
        self.playhead.sigDragged.connect(lambda line: session.seek_time(max(0.0, line.value())))
        self.plot.addItem(self.playhead)
        lay.addWidget(self.widget, 1)
        _click_to_seek(self.plot, lambda x: session.seek_time(max(0.0, x)))
        self._mel_cache: tuple[int, np.ndarray] | None = None
        self.on("audio", lambda p: self._on_audio())
        self.on("frame", self._on_frame)
        self.on("loop", self._on_loop)
        self._on_audio()

    @staticmethod
    def _has(name: str) -> bool:
        try:
            pg.colormap.get(name)
            return True
        except Exception:  # noqa: BLE001
            return False

    def _on_audio(self) -> None:
        wav = self.session.audio
        self._mel_cache = None
        if wav is None:
            self.curve.setData([], [])
            self.mel.clear()
            return
        dur = wav.size / SAMPLE_RATE
        bins = min(4000, wav.size)
        edges = np.linspace(0, wav.size, bins + 1).astype(np.int64)
        lo = np.minimum.reduceat(wav, edges[:-1])
        hi = np.maximum.reduceat(wav, edges[:-1])
        t = (edges[:-1] + edges[1:]) / 2.0 / SAMPLE_RATE
        x = np.repeat(t, 2)
        y = np.stack([lo, hi], axis=1).reshape(-1)
        self.curve.setData(x, y)
        self.plot.setXRange(0, dur, padding=0.01)
        peak = float(max(1e-3, np.abs(wav).max()))
        self._ylim = (-peak * 1.05, peak * 1.05)
        if self.mel_box.isChecked():
            self._show_mel()
        else:
            self.plot.setYRange(*self._ylim, padding=0)

    def _show_mel(self) -> None:
        wav = self.session.audio
        if wav is None:
            return
        if self._mel_cache is None or self._mel_cache[0] != id(wav):
            from memorytalker.media.audio import log_mel

            m = log_mel(wav)                       # (F, 80) dB at 100 Hz
            self._mel_cache = (id(wav), m)
        m = self._mel_cache[1]
        img = m.T                                   # (80, F): rows = mel bands (y)
        top = float(img.max())
        self.mel.setImage(img, levels=(top - 80.0, top))
        dur = wav.size / SAMPLE_RATE
        self.mel.setRect(0.0, -1.0, dur, 2.0)
        self.plot.setYRange(-1.0, 1.0, padding=0)

    def set_mel(self, on: bool) -> None:
        """Show the log-mel spectrogram (memorytalker.media.audio.log_mel) instead of the waveform."""
        if self.mel_box.isChecked() != on:
            self.mel_box.setChecked(on)
            return
        self.mel.setVisible(on)
        self.curve.setVisible(not on)
        self.playhead.setPen(pg.mkPen("#00e5ff", width=2) if on else PLAYHEAD_PEN)  # visible on magma
        if on:
            self._show_mel()
        elif self.session.audio is not None:
            self.plot.setYRange(*self._ylim, padding=0)

    def _on_frame(self, frame: int) -> None:
        self.playhead.setValue(frame / self.session.fps)

    def _on_loop(self, state) -> None:
        loop, lo, hi = state
        self.region.setVisible(bool(loop) and self.session.n_frames > 0)
        fps = self.session.fps
        self.region.setRegion((lo / fps, (hi + 1) / fps))


# --------------------------------------------------------------------------------------------
# Heatmap helper
# --------------------------------------------------------------------------------------------
class _Heatmap:
    """An ImageItem (rows x frames) in a PlotItem with a playhead line and click-to-seek."""

    def __init__(self, layout: pg.GraphicsLayoutWidget, session: Any, title: str,
                 cmap: str = HEAT_CMAP, row: int = 0, col: int = 0) -> None:
        self.plot = layout.addPlot(row=row, col=col, title=title)
        self.plot.setMenuEnabled(False)
        self.plot.hideButtons()
        self.plot.setMouseEnabled(x=False, y=False)
        self.image = pg.ImageItem()
        self.image.setColorMap(_cmap(cmap))
        self.plot.addItem(self.image)
        self.playhead = pg.InfiniteLine(0, angle=90, pen=PLAYHEAD_PEN, movable=False)
        self.playhead.setZValue(10)
        self.plot.addItem(self.playhead)
        self.plot.getAxis("left").setStyle(tickFont=_small_font())
        self.plot.getAxis("bottom").setStyle(tickFont=_small_font())
        _click_to_seek(self.plot, lambda x: session.seek(int(np.floor(max(0.0, x)))))

    def set(self, data: np.ndarray, levels: tuple[float, float]) -> None:
        """``data`` (rows, T): rows bottom-to-top, one column per frame."""
        rows, t = data.shape
        self.image.setImage(np.ascontiguousarray(data, dtype=np.float32), levels=levels)
        self.image.setRect(0.0, -0.5, float(t), float(rows))
        self.plot.setXRange(0, t, padding=0)
        self.plot.setYRange(-0.5, rows - 0.5, padding=0)

    def move(self, frame: int) -> None:
        self.playhead.setValue(frame + 0.5)


# --------------------------------------------------------------------------------------------
# Key addresses
# --------------------------------------------------------------------------------------------
class KeyAddressPanel(_HeatmapPanel):
    """Key address (slots x frames) heatmap with the playhead, and the current frame's
    key-address vector as bars aligned with the heatmap rows."""

    def __init__(self, session: Any, parent: QWidget | None = None) -> None:
        super().__init__(session, parent)
        self.heat = _Heatmap(self.glw, session, "key address  softmax(kappa * logits)  (slot x frame)")
        self.heat.plot.setLabel("bottom", "frame")
        self.bars_plot = self.glw.addPlot(row=0, col=1, title="this frame")
        self.bars_plot.setMenuEnabled(False)
        self.bars_plot.hideButtons()
        self.bars_plot.setMouseEnabled(x=False, y=False)
        self.bars_plot.setYLink(self.heat.plot)
        self.bars_plot.getAxis("left").setStyle(showValues=False)
        self.bars_plot.getAxis("bottom").setStyle(tickFont=_small_font())
        self.bars_plot.setXRange(0, 1, padding=0.02)
        self.glw.ci.layout.setColumnStretchFactor(0, 5)
        self.glw.ci.layout.setColumnStretchFactor(1, 1)
        self.bars = Bars("#3b6ea5", horizontal=True)
        self.bars_plot.addItem(self.bars)
        self._labels: list[str] | None = None
        self._follow_session()

    def _on_result(self, result) -> None:
        ka = np.asarray(result.key_address)            # (T, n)
        self.heat.set(ka.T, levels=(0.0, max(1e-6, float(ka.max()))))
        labels = list(self.session.engine.slot_labels) if self.session.engine is not None \
            else [str(i) for i in range(ka.shape[1])]
        if labels != self._labels:
            self._labels = labels
            self.heat.plot.getAxis("left").setTicks([_slot_ticks(labels, 24)])
        self.bars_plot.setXRange(0, max(1e-6, float(ka.max())), padding=0.02)
        self._on_frame(self.session.frame)

    def _show_frame(self, r: Any, frame: int) -> None:
        self.bars.set(r.key_address[frame])


# --------------------------------------------------------------------------------------------
# Style
# --------------------------------------------------------------------------------------------
SCALE_MAX = 3.0
SCALE_STEPS = 300


class StylePanel(_Panel):
    """Predicted and used style weights per slot, the style scale and its override slider,
    single-slot overrides (click a bar or pick a slot), the generic-memory toggle, reset.

    Every change calls a Session command, which re-runs only ``Engine.decode`` off the GUI
    thread; playback continues."""

    def __init__(self, session: Any, actions: Any, parent: QWidget | None = None) -> None:
        super().__init__(session, parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 2, 4, 2)
        self.widget = pg.PlotWidget(self)
        self.plot = self.widget.getPlotItem()
        self.plot.setMenuEnabled(False)
        self.plot.hideButtons()
        self.plot.setMouseEnabled(x=False, y=False)
        self.plot.setTitle("style weights per slot: predicted (grey) / used (blue)")
        self.plot.getAxis("bottom").setStyle(tickFont=_small_font())
        self.plot.getAxis("left").setStyle(tickFont=_small_font())
        self.pred_bars = Bars("#c8c8c8", width=0.9, outline="#888888")
        self.used_bars = Bars("#3b6ea5", width=0.5)
        self.plot.addItem(self.pred_bars)
        self.plot.addItem(self.used_bars)
        self.sel_line = pg.InfiniteLine(0, angle=90, pen=pg.mkPen("#ff7f0e", width=1,
                                                                  style=Qt.PenStyle.DashLine))
        self.plot.addItem(self.sel_line)
        _click_to_seek(self.plot, self._bar_clicked)
        lay.addWidget(self.widget, 1)

        grid = QGridLayout()
        grid.setContentsMargins(0, 0, 0, 0)
        self.scale_label = QLabel("predicted scale: -", self)
        grid.addWidget(self.scale_label, 0, 0, 1, 4)
        grid.addWidget(QLabel("style scale", self), 1, 0)
        self.scale_slider = QSlider(Qt.Orientation.Horizontal, self)
        self.scale_max = SCALE_MAX
        self.scale_slider.setRange(0, SCALE_STEPS)
        self.scale_slider.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        self.scale_slider.setToolTip("override the predicted style scale")
        self.scale_slider.valueChanged.connect(self._slider_changed)
        grid.addWidget(self.scale_slider, 1, 1, 1, 2)
        self.scale_value = QLabel("-", self)
        self.scale_value.setMinimumWidth(70)
        grid.addWidget(self.scale_value, 1, 3)
        self.predicted_btn = QPushButton("use predicted", self)
        self.predicted_btn.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        self.predicted_btn.clicked.connect(lambda: session.set_style_scale(None))
        grid.addWidget(self.predicted_btn, 1, 4)

        grid.addWidget(QLabel("slot", self), 2, 0)
        self.slot_combo = QComboBox(self)
        self.slot_combo.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        self.slot_combo.currentIndexChanged.connect(self._slot_selected)
        grid.addWidget(self.slot_combo, 2, 1)
        self.slot_weight = QDoubleSpinBox(self)
        self.slot_weight.setRange(0.0, 10.0)
        self.slot_weight.setDecimals(3)
        self.slot_weight.setSingleStep(0.05)
        self.slot_weight.setKeyboardTracking(False)
        self.slot_weight.setToolTip("override this slot's style weight")
        self.slot_weight.valueChanged.connect(self._weight_changed)
        grid.addWidget(self.slot_weight, 2, 2)
        self.clear_slot_btn = QPushButton("clear slot", self)
        self.clear_slot_btn.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        self.clear_slot_btn.clicked.connect(
            lambda: session.set_slot_weight(self.slot_combo.currentIndex(), None))
        grid.addWidget(self.clear_slot_btn, 2, 3)
        self.generic_btn = QToolButton(self)
        self.generic_btn.setDefaultAction(actions["style.generic"])
        self.generic_btn.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        grid.addWidget(self.generic_btn, 3, 0, 1, 2)
        self.reset_btn = QToolButton(self)
        self.reset_btn.setDefaultAction(actions["style.reset"])
        self.reset_btn.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        grid.addWidget(self.reset_btn, 3, 2)
        self.pending_label = QLabel("", self)
        grid.addWidget(self.pending_label, 3, 3, 1, 2)
        lay.addLayout(grid)
        self._labels: list[str] | None = None
        self.on("result", self._on_result)
        self.on("overrides", lambda ov: self._on_overrides())
        self.on("engine", lambda e: self._on_engine())
        self._on_engine()
        if session.result is not None:
            self._on_result(session.result)

    # -- helpers ---------------------------------------------------------------------------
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
        self.slot_combo.blockSignals(False)
        self.plot.getAxis("bottom").setTicks([_slot_ticks(labels, 12)])

    def _bar_clicked(self, x: float) -> None:
        n = self.slot_combo.count()
        if n:
            self.slot_combo.setCurrentIndex(int(np.clip(round(x), 0, n - 1)))

    def _slot_selected(self, i: int) -> None:
        """Show slot ``i``'s weight: the override the user asked for when there is one (a
        decode may still be running: the shown result is older), else the result's."""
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
        return self.scale_slider.value() * self.scale_max / SCALE_STEPS

    def _slider_changed(self, v: int) -> None:
        scale = v * self.scale_max / SCALE_STEPS
        self.scale_value.setText(f"{scale:.2f}")
        self.session.set_style_scale(scale)
        self._update_pending()

    def set_slider_scale(self, scale: float) -> None:
        """Move the slider to ``scale`` as if the user dragged it (emits set_style_scale)."""
        self.scale_slider.setValue(int(round(scale / self.scale_max * SCALE_STEPS)))

    def _update_pending(self) -> None:
        self.pending_label.setText("decoding..." if self.session.decode_pending else "")

    def _on_overrides(self) -> None:
        self._slot_selected(self.slot_combo.currentIndex())
        self._update_pending()

    def _on_result(self, r) -> None:
        self.pred_bars.set(r.predicted_style_weights)
        self.used_bars.set(r.style_weights)
        both = np.concatenate([np.ravel(r.predicted_style_weights), np.ravel(r.style_weights)])
        top = float(max(both.max(initial=0.0), 0.0))
        bottom = float(min(both.min(initial=0.0), 0.0))
        if top - bottom < 1e-6:
            top = 1e-3
        n = r.style_weights.size
        self.plot.setXRange(-0.6, n - 0.4, padding=0)
        self.plot.setYRange(bottom * 1.08, top * 1.08, padding=0)
        ov = r.overrides
        src = "generic memory (weights = 1)" if ov.generic else (
            "overridden" if ov.style_scale is not None else "predicted")
        self.scale_label.setText(
            f"predicted scale {r.predicted_style_scale:.3f}   used {r.style_scale:.3f} ({src})"
            + (f"   slot overrides: {len(ov.slot_weights)}"
               + (" (ignored with the generic memory)" if ov.generic else "")
               if ov.slot_weights else ""))
        if ov.style_scale is None:   # range: 0 .. max(3, 2x the prediction); fixed while dragging
            self.scale_max = max(SCALE_MAX, 2.0 * abs(r.predicted_style_scale))
        # the slider shows the scale asked for: a decode shown while a newer one runs (a drag)
        # must not pull it back
        asked = self.session.overrides.style_scale
        shown = r.style_scale if asked is None or self.session.overrides.generic else asked
        self.scale_slider.blockSignals(True)
        self.scale_slider.setValue(int(round(min(max(shown, 0.0), self.scale_max)
                                             / self.scale_max * SCALE_STEPS)))
        self.scale_slider.blockSignals(False)
        self.scale_value.setText(f"{shown:.2f}")
        self._slot_selected(self.slot_combo.currentIndex())
        self._update_pending()


# --------------------------------------------------------------------------------------------
# Retrieved memory features
# --------------------------------------------------------------------------------------------
class RetrievedPanel(_HeatmapPanel):
    """Retrieved memory features over time (channels x frames), the stylised minus generic
    retrieval, and the current frame's vectors."""

    def __init__(self, session: Any, parent: QWidget | None = None) -> None:
        super().__init__(session, parent)
        self.heat = _Heatmap(self.glw, session, "retrieved  (channel x frame)", row=0)
        self.diff = _Heatmap(self.glw, session, "stylised - generic retrieval", DIFF_CMAP, row=1)
        self.diff.plot.setXLink(self.heat.plot)
        self.vec_plot = self.glw.addPlot(row=2, col=0, title="this frame: stylised (blue), generic (grey)")
        self.vec_plot.setMenuEnabled(False)
        self.vec_plot.hideButtons()
        self.vec_plot.setMouseEnabled(x=False, y=False)
        self.vec_plot.getAxis("left").setStyle(tickFont=_small_font())
        self.vec_plot.getAxis("bottom").setStyle(tickFont=_small_font())
        self.generic_curve = self.vec_plot.plot(pen=pg.mkPen("#999999", width=1), stepMode="center")
        self.curve = self.vec_plot.plot(pen=pg.mkPen("#3b6ea5", width=1.5), stepMode="center")
        self._edges = np.zeros(1)
        self._follow_session()

    def _on_result(self, r) -> None:
        ret = np.asarray(r.retrieved)            # (T, c)
        gen = np.asarray(r.generic_retrieved)
        lim = float(max(np.abs(ret).max(), np.abs(gen).max(), 1e-6))
        rl = float(max(np.abs(ret).max(), 1e-6))     # own range: detail even when tiny
        self.heat.set(ret.T, levels=(-rl, rl) if ret.min() < 0 else (0.0, rl))
        d = ret - gen
        dl = float(max(np.abs(d).max(), 1e-6))
        self.diff.set(d.T, levels=(-dl, dl))
        self._edges = np.arange(ret.shape[1] + 1, dtype=np.float64) - 0.5
        self.vec_plot.setXRange(-0.5, ret.shape[1] - 0.5, padding=0)
        self.vec_plot.setYRange(min(0.0, -lim), lim, padding=0.05)
        self._on_frame(self.session.frame)

    def _show_frame(self, r: Any, frame: int) -> None:
        self.diff.move(frame)
        self.curve.setData(self._edges, r.retrieved[frame])
        self.generic_curve.setData(self._edges, r.generic_retrieved[frame])


# --------------------------------------------------------------------------------------------
# Log
# --------------------------------------------------------------------------------------------
class _LogSignal(QObject):
    message = Signal(str)
    warning = Signal(str)


class QtLogHandler(logging.Handler):
    """A logging handler that appends records to a QPlainTextEdit (thread-safe via a signal)."""

    def __init__(self, view: QPlainTextEdit, level: int = logging.INFO) -> None:
        super().__init__(level)
        self._signal = _LogSignal()
        self._signal.message.connect(view.appendPlainText)
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)-7s %(name)s: %(message)s",
                                            "%H:%M:%S"))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self._signal.message.emit(self.format(record))
            if record.levelno >= logging.WARNING:
                self._signal.warning.emit(record.getMessage())
        except RuntimeError:  # the view was deleted
            pass


class LogPanel(QPlainTextEdit):
    """Read-only log view fed by :class:`QtLogHandler` on the ``memorytalker`` and ``app``
    loggers."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setReadOnly(True)
        self.setMaximumBlockCount(2000)
        self.setFont(QFont("DejaVu Sans Mono", 8))
        self.handler = QtLogHandler(self)
        self._loggers = [logging.getLogger("memorytalker"), logging.getLogger("app")]
        for lg in self._loggers:
            lg.addHandler(self.handler)
            if lg.level == logging.NOTSET or lg.level > logging.INFO:
                lg.setLevel(logging.INFO)

    def detach(self) -> None:
        for lg in self._loggers:
            lg.removeHandler(self.handler)
