"""The dockable panels of the studio: transport, waveform, key addresses, style, retrieval, log.

Each panel observes the :class:`memorytalker.studio.session.Session` and calls its command methods.
Static content (heatmaps, the waveform, style bars) is set once per result; per frame a
panel only moves playhead lines (:class:`app.time_axis.Playhead`, one C++ call) and rewrites
one small path, so playback stays cheap (no BarGraphItem is rebuilt per frame: bars are one
``QGraphicsPathItem`` path); a panel that is not visible (a tab behind another) skips the
per-frame work and catches up when shown. The time panels (waveform, key addresses,
retrieved) show a window of the clip that a :class:`app.time_axis.TimeNavigator` keeps on the
playhead; the mouse wheel zooms them, a drag pans them; heatmaps turn only the visible frames
into an image.

Every plot names its axes, titles say in words what it shows (the formula second), heatmaps
have colour bars with their units, and hovering a plot emits a read-out line (slot name,
frame, time, value) through the panel's ``readout`` signal (the main window shows it in the
dock's title bar; a panel elsewhere shows it in its own line with ``own_readout=True``).
Each panel has a help text (:mod:`app.help`). Plots keep a readable minimum height
(:data:`MIN_PLOT_HEIGHT`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QObject, QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QFont, QPainter, QPainterPath, QPen, QPolygonF
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDoubleSpinBox,
    QGraphicsPathItem,
    QGridLayout,
    QHBoxLayout,
    QLabel,
    QPlainTextEdit,
    QPushButton,
    QSlider,
    QSpinBox,
    QStyle,
    QStyleOptionSlider,
    QToolButton,
    QVBoxLayout,
    QWidget,
)

from app.readout import FrameReadout
from memorytalker.media.audio import SAMPLE_RATE
from memorytalker.utils.timeline import frame_text

if TYPE_CHECKING:
    from memorytalker.model.inference import InferenceResult
    from memorytalker.studio.compare import ComparisonPane
    from memorytalker.studio.session import Session

log = logging.getLogger(__name__)

pg.setConfigOptions(antialias=False, imageAxisOrder="row-major", background="w", foreground="k")

PLAYHEAD_PEN = pg.mkPen("#d62728", width=2)
ENVELOPE_BINS_PER_S = 400
MAX_HEAT_COLUMNS = 1500      # frames a heatmap draws at once (more are decimated)
SELECTED_PEN = pg.mkPen("#ff7f0e", width=1, style=Qt.PenStyle.DashLine)
HEAT_CMAP = "viridis"
DIFF_CMAP = "CET-D1"
MIN_VIEW_HEIGHT = 60
"""Pixels: the smallest data area (view box) of any plot that stays readable."""
PLOT_CHROME = 64
"""Pixels a plot adds around its data area: the title line, the bottom axis (ticks and
name) and the layout's spacing."""
MIN_PLOT_HEIGHT = MIN_VIEW_HEIGHT + PLOT_CHROME
"""The smallest height of a whole plot; panels ask for it, and the layout tabs docks rather
than squeeze one below it (tests/gui/test_layout.py checks every plot at three sizes)."""
SLOT_LABEL_PX = 11
"""Vertical pixels one slot name needs (7 pt)."""
TITLE_SIZE = "9pt"


def _cmap(name: str) -> pg.ColorMap:
    try:
        return pg.colormap.get(name)
    except Exception:  # noqa: BLE001 - older pyqtgraph: fall back to a built-in gradient
        return pg.ColorMap([0.0, 1.0], [(0, 0, 0), (255, 255, 255)])


def title_html(words: str, formula: str = "") -> str:
    """A plot title: what it shows in words (bold), then the formula (grey)."""
    f = f" &nbsp;<span style='color:#666'>{formula}</span>" if formula else ""
    return f"<b>{words}</b>{f}"


def set_title(plot: pg.PlotItem, words: str, formula: str = "") -> None:
    """Title ``plot`` with ``words`` first and ``formula`` after them; when the plot is too
    narrow for both the formula moves to the title's tooltip (and the words are elided
    last), so a title is never clipped mid-word."""
    plot._mt_title = (words, formula)
    if not getattr(plot, "_mt_hooked", False):
        plot._mt_hooked = True
        plot._mt_html = None
        _no_min_width(plot.titleLabel)
        plot.getViewBox().sigResized.connect(lambda *_a: _fit_title(plot))
    _fit_title(plot)


def _no_min_width(label: pg.LabelItem) -> None:
    """Let a title label be narrower than its text (pyqtgraph makes its text width the
    plot's minimum, which widens the plot beyond its view and clips it); the text is fitted
    to the plot by :func:`_fit_title` instead."""

    label.item.document().setDocumentMargin(1)     # 8 px less chrome per plot

    def update_min() -> None:
        h = label.itemRect().height()
        label.setMinimumWidth(0)
        label.setMinimumHeight(h)
        label._sizeHint = {Qt.SizeHint.MinimumSize: (0, h), Qt.SizeHint.PreferredSize: (0, h),
                           Qt.SizeHint.MaximumSize: (-1, -1), Qt.SizeHint.MinimumDescent: (0, 0)}
        label.updateGeometry()

    label.updateMin = update_min
    update_min()


def _title_metrics():
    from PySide6.QtGui import QFontMetrics

    f = QFont()
    f.setPointSize(int(TITLE_SIZE.rstrip("pt")))
    f.setBold(True)
    return QFontMetrics(f)


def _fit_title(plot: pg.PlotItem) -> None:
    words, formula = plot._mt_title
    fm = _title_metrics()
    room = max(40, int(plot.getViewBox().width()) + 24)   # the title row spans the view box
    views = plot.scene().views() if plot.scene() is not None else []
    if not views or not views[0].isVisible() or views[0].viewport().visibleRegion().isEmpty():
        room = 1 << 20        # not laid out yet (a tab behind): the whole title until it is
    if not formula or fm.horizontalAdvance(f"{words}   {formula}") <= room:
        html = title_html(words, formula)
    elif fm.horizontalAdvance(words) <= room:
        html = title_html(words)
    else:
        html = title_html(fm.elidedText(words, Qt.TextElideMode.ElideRight, room))
    if html != plot._mt_html:
        plot._mt_html = html
        plot.setTitle(html, size=TITLE_SIZE)
        # pyqtgraph gives the title row a fixed 30 px; the text needs less
        plot.layout.setRowFixedHeight(0, max(14.0, plot.titleLabel.itemRect().height()))
        plot.titleLabel.setToolTip(f"{words}   {formula}" if formula else words)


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


class Steps(QGraphicsPathItem):
    """Cheap step curve for a pyqtgraph plot: value ``k`` drawn flat over ``k +- 0.5``;
    ``set(values)`` rewrites one path (a PlotDataItem re-derives its display data in Python)."""

    def __init__(self, color: str, width: float = 1.0) -> None:
        super().__init__()
        pen = QPen(QColor(color))
        pen.setWidthF(width)
        pen.setCosmetic(True)
        self.setPen(pen)
        self.values = np.zeros(0)

    def set(self, values: np.ndarray) -> None:
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        self.values = v
        edges = np.arange(v.size + 1, dtype=np.float64) - 0.5
        self.setPath(pg.arrayToQPath(np.repeat(edges, 2)[1:-1], np.repeat(v, 2)))


def _small_font() -> QFont:
    f = QFont()
    f.setPointSize(7)
    return f


def slot_name(labels: list[str] | None, slot: int) -> str:
    """``"12 'm'"``: a slot's index and its label (the phone it stands for)."""
    if labels and 0 <= slot < len(labels) and labels[slot] != f"slot {slot}":
        return f"{slot} '{labels[slot]}'"
    return str(slot)


def label_every_slot(first: pg.AxisItem, second: pg.AxisItem, labels: list[str]) -> None:
    """Name every slot row (or column) on two facing axes: even slots on ``first``, odd
    ones on ``second``, so 40 names fit where 20 would (each name has two rows of room)."""
    first.setTicks([[(float(i), labels[i]) for i in range(0, len(labels), 2)]])
    second.setTicks([[(float(i), labels[i]) for i in range(1, len(labels), 2)]])
    for ax in (first, second):
        ax.setStyle(tickFont=_small_font(), tickLength=3)


def _plain_plot(plot: pg.PlotItem) -> pg.PlotItem:
    from app.time_axis import cache_static

    plot.setMenuEnabled(False)
    plot.hideButtons()
    plot.setMouseEnabled(x=False, y=False)
    for name in ("left", "bottom", "right", "top"):
        ax = plot.getAxis(name)
        ax.setStyle(tickFont=_small_font())
        ax.enableAutoSIPrefix(False)       # values as they are, not "(x0.001)"
    cache_static(plot)                     # a playhead moves over pixmaps
    return plot


class _Panel(QWidget):
    """Base: subscribes to session events and unsubscribes on :meth:`detach`.

    Signals:
        readout(str): the hover read-out line ("" when the mouse leaves a plot).
    """

    readout = Signal(str)

    def __init__(self, session: Session | ComparisonPane, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.session = session
        self._unsub: list[Callable[[], None]] = []
        self.readout_label: QLabel | None = None

    def on(self, event: str, fn: Callable[[Any], None]) -> None:
        self._unsub.append(self.session.subscribe(event, fn))

    def on_frame(self, show: Callable[[int], None], *, when_hidden: bool = False) -> None:
        """Call ``show(frame)`` on the session's frame events, skipped while this panel cannot
        be seen and caught up after (:func:`app.covered.gate_frames`)."""
        from app.covered import gate_frames

        self.on("frame", gate_frames(self, self.session, show, when_hidden=when_hidden))

    def detach(self) -> None:
        unsubscribe_all(self._unsub)

    def _own_readout(self, layout: QVBoxLayout) -> None:
        """Show the read-out in a line of this panel (outside a dock with a title bar)."""
        self.readout_label = QLabel(" ", self)
        self.readout_label.setStyleSheet("color: #444; font-size: 11px;")
        layout.addWidget(self.readout_label)
        self.readout.connect(lambda t: self.readout_label.setText(t or " "))

    def slot_labels(self, n: int) -> list[str]:
        e = getattr(self.session, "engine", None)
        labels = list(getattr(e, "slot_labels", []) or [])
        return labels if len(labels) == n else [str(i) for i in range(n)]


def unsubscribe_all(unsubs: list[Callable[[], None]]) -> None:
    """Call every unsubscribe function in ``unsubs`` (in order) and empty the list in place."""
    for u in unsubs:
        u()
    unsubs.clear()


def hover(plot: pg.PlotItem, text: Callable[[float, float], str | None],
          sink: Callable[[str], None]) -> None:
    """While the mouse is over ``plot``'s data area call ``sink(text(x, y))`` (data units);
    ``sink("")`` when it leaves."""
    vb = plot.getViewBox()
    inside = [False]

    def moved(pos) -> None:
        if vb.sceneBoundingRect().contains(pos):
            p = vb.mapSceneToView(pos)
            msg = text(float(p.x()), float(p.y()))
            inside[0] = bool(msg)
            sink(msg or "")
        elif inside[0]:
            inside[0] = False
            sink("")

    plot.scene().sigMouseMoved.connect(moved)


def on_click(plot: pg.PlotItem, fn: Callable[[float, float], None]) -> None:
    """Left click in ``plot``'s view box calls ``fn(x, y)`` (x, y in the plot's data units)."""

    def clicked(ev) -> None:
        if ev.button() != Qt.MouseButton.LeftButton:
            return
        vb = plot.getViewBox()
        if not vb.sceneBoundingRect().contains(ev.scenePos()):
            return
        p = vb.mapSceneToView(ev.scenePos())
        fn(float(p.x()), float(p.y()))
        ev.accept()

    plot.scene().sigMouseClicked.connect(clicked)


def _click_to_seek(plot: pg.PlotItem, seek: Callable[[float], None]) -> None:
    """Left click in ``plot``'s view box calls ``seek(x)`` (x in the plot's data units)."""
    on_click(plot, lambda x, _y: seek(x))


class _HeatmapPanel(_Panel):
    """Base of the panels that show the session result as (rows x frames) heatmaps with a
    playhead: creates ``self.glw``; a subclass adds ``self.heat`` (:class:`_Heatmap`),
    implements ``_on_result(result)`` and ``_show_frame(result, frame)``, and then calls
    :meth:`_follow_session`."""

    def __init__(self, session: Session | ComparisonPane, parent: QWidget | None = None, *,
                 own_readout: bool = False, navigator: Any = None) -> None:
        from app.time_axis import TimeNavigator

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
        if self.session.result is not None:
            self._on_result(self.session.result)
        for heat in self.heatmaps():
            self.navigator.add_plot(heat.plot)        # frames: fps units per second
        self.navigator.changed.connect(self._on_range)
        self._on_range(*self.navigator.visible())

    def heatmaps(self) -> list[_Heatmap]:
        return [self.heat]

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
        r = self.session.result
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


# --------------------------------------------------------------------------------------------
# Transport
# --------------------------------------------------------------------------------------------
def keyboard_reachable(widget: QWidget, name: str) -> None:
    """Tab reaches ``widget`` (a click does not move the focus there, so the studio's
    shortcuts keep working after a click) and screen readers call it ``name``."""
    widget.setFocusPolicy(Qt.FocusPolicy.TabFocus)
    widget.setAccessibleName(name)


class TransportBar(_Panel):
    """Buttons (bound to the window's actions), scrub slider, time/frame readout, speed,
    A/V offset. Too narrow for a usable slider in the row (a 1024 px screen, 200 %
    scaling), the slider gets a row of its own above the buttons."""

    SLIDER_MIN = 160
    """Pixels below which the slider moves to its own row."""

    def __init__(self, session: Session, actions: Any, parent: QWidget | None = None) -> None:
        super().__init__(session, parent)
        rows = QVBoxLayout(self)
        rows.setContentsMargins(6, 2, 6, 2)
        rows.setSpacing(0)
        self._slider_row = QHBoxLayout()
        rows.addLayout(self._slider_row)
        row = QHBoxLayout()
        rows.addLayout(row)
        self._row = row
        for aid in ("transport.home", "transport.back", "transport.play", "transport.stop",
                    "transport.forward", "transport.end", "transport.loop", "transport.every_frame"):
            b = QToolButton(self)
            b.setDefaultAction(actions[aid])
            keyboard_reachable(b, actions[aid].text())
            b.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextOnly)
            row.addWidget(b)
        self.slider = QSlider(Qt.Orientation.Horizontal, self)
        keyboard_reachable(self.slider, "playhead (frame)")
        self.slider.setRange(0, 0)
        self.slider.valueChanged.connect(self._slider_moved)
        row.addWidget(self.slider, 1)
        self.readout = FrameReadout(" 000.000 / 000.00 s   frame 00000 / 00000 ", self)
        self.readout.setText("--")
        self.readout.setFont(QFont("DejaVu Sans Mono", 9))
        self.readout.setToolTip("time / clip length, frame index / frame count "
                                "(frames are numbered from 0)")
        row.addWidget(self.readout)
        row.addWidget(QLabel("speed", self))
        self.speed = QComboBox(self)
        keyboard_reachable(self.speed, "playback speed")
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
        self.offset.setAccessibleName("A/V offset (ms)")
        self.offset.valueChanged.connect(lambda v: session.set_av_offset(v))
        row.addWidget(self.offset)
        from app.help import help_button, install_help

        row.addWidget(help_button("transport", self))
        install_help(self, "transport")
        self.on("result", lambda r: self._on_result())
        self.on_frame(self._on_frame)
        self.on("speed", self._on_speed)
        self.on("offset", lambda ms: self._set_quiet(self.offset, int(round(ms))))
        self._on_result()

    @property
    def slider_own_row(self) -> bool:
        """True while the slider has a row of its own (the bar is narrow)."""
        return self._slider_row.indexOf(self.slider) >= 0

    def resizeEvent(self, ev) -> None:  # noqa: N802
        super().resizeEvent(ev)
        # the row's minimum without the slider, + the slider's room
        others = sum(self._row.itemAt(i).widget().sizeHint().width() + self._row.spacing()
                     for i in range(self._row.count())
                     if self._row.itemAt(i).widget() not in (None, self.slider))
        narrow = self.width() - 12 < others + self.SLIDER_MIN
        if narrow != self.slider_own_row:
            (self._row if narrow else self._slider_row).removeWidget(self.slider)
            if narrow:
                self._slider_row.addWidget(self.slider)
            else:
                self._row.insertWidget(8, self.slider, 1)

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
        self.readout.setText(f"{frame / s.fps:7.3f} / {n / s.fps:.2f} s   {frame_text(frame, n)}")


# --------------------------------------------------------------------------------------------
# Waveform / mel
# --------------------------------------------------------------------------------------------
class WaveformPanel(_Panel):
    """The clip's waveform (min/max envelope) or log-mel spectrogram, with the playhead and
    the loop range, over the :class:`~app.time_axis.OverviewStrip` of the whole clip; click
    to seek; wheel to zoom, drag to pan (its ``navigator``, shared with the other time
    panels; "follow" pages with the playhead). With ``lipsync`` (a
    :class:`memorytalker.studio.lipsync.LipSync`) the phone strip and the lip-gap curve
    (:class:`app.lipsync.LipTrackRows`, ``tracks``) run under the waveform on its time axis."""

    def __init__(self, session: Session, parent: QWidget | None = None, *,
                 navigator: Any = None, lipsync: Any = None) -> None:
        from app.time_axis import OverviewStrip, Playhead, TimeNavigator

        super().__init__(session, parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        self.mel_box = QCheckBox("mel", self)    # in the navigator's row: no row of its own
        self.mel_box.setToolTip("show the mel spectrogram (the style encoder's input) instead "
                                "of the waveform")
        keyboard_reachable(self.mel_box, "show the mel spectrogram")
        self.mel_box.toggled.connect(self.set_mel)
        nav = QHBoxLayout()                 # the whole clip: overview strip, follow, all
        self.navigator = navigator if navigator is not None else TimeNavigator(session, self)
        self.follow_box = QCheckBox("follow", self)
        keyboard_reachable(self.follow_box, "time panels follow the playhead")
        self.follow_box.setChecked(True)
        self.follow_box.setToolTip("the time panels page with the playhead; a zoom or pan "
                                   "(wheel, drag) stops that until playback starts")
        self.follow_box.toggled.connect(self.navigator.set_follow)
        self.navigator.changed.connect(lambda lo, hi: self._sync_follow())
        self.all_btn = QToolButton(self)
        self.all_btn.setText("all")
        keyboard_reachable(self.all_btn, "show the whole clip")
        self.all_btn.setToolTip("show the whole clip in the time panels")
        self.all_btn.clicked.connect(self.navigator.show_all)
        self.overview = OverviewStrip(session, self.navigator, self)
        nav.addWidget(self.overview, 1)
        nav.addWidget(self.mel_box)
        nav.addWidget(self.follow_box)
        nav.addWidget(self.all_btn)
        lay.addLayout(nav)
        self.widget = pg.GraphicsLayoutWidget(self)
        self.widget.setMinimumHeight(MIN_PLOT_HEIGHT)
        self.plot = _plain_plot(self.widget.addPlot(row=0, col=0))
        self.plot.setLabel("bottom", "time", units="s")
        self.plot.setLabel("left", "amplitude")
        self.curve = pg.PlotDataItem(pen=pg.mkPen("#3b6ea5"))
        self.curve.setClipToView(True)
        self.curve.setDownsampling(auto=True, method="peak")
        self.plot.addItem(self.curve)
        self.mel = pg.ImageItem()
        mel_cmap = _cmap("magma") if self._has("magma") else _cmap(HEAT_CMAP)
        self.mel.setColorMap(mel_cmap)
        self.mel.setVisible(False)
        self.plot.addItem(self.mel)
        self.mel_bar = pg.ColorBarItem(values=(-80.0, 0.0), colorMap=mel_cmap,
                                       label="power (dB)", interactive=False, width=10)
        self.mel_bar.setImageItem(self.mel, insert_in=self.plot)
        self.mel_bar.setVisible(False)
        self.region = pg.LinearRegionItem(movable=False, brush=pg.mkBrush(255, 200, 0, 50))
        self.region.setVisible(False)
        self.region.setZValue(5)
        self.plot.addItem(self.region)
        self.playhead = Playhead()
        self.plot.addItem(self.playhead, ignoreBounds=True)
        lay.addWidget(self.widget, 1)
        _click_to_seek(self.plot, lambda x: session.seek_time(max(0.0, x)))
        hover(self.plot, self._hover_text, self.readout.emit)
        self._mel_cache: tuple[int, np.ndarray] | None = None
        self._ylim = (-1.0, 1.0)
        self.tracks = None
        if lipsync is not None:
            from app.lipsync import LipTrackRows

            self.plot.hideAxis("bottom")            # the lip-gap plot's time axis is below
            self.tracks = LipTrackRows(self.widget, self.plot, session, lipsync, self.navigator,
                                       self.readout.emit)
            self.plot.setMinimumHeight(MIN_VIEW_HEIGHT + 6)
            self.tracks.plot.setMinimumHeight(MIN_PLOT_HEIGHT)
            need = self.widget.ci.effectiveSizeHint(Qt.SizeHint.MinimumSize).height()
            self.widget.setMinimumHeight(int(np.ceil(need)) + 4)     # the three rows, no less
        self.on("audio", lambda p: self._on_audio())
        self.on_frame(self._on_frame)
        self.on("loop", self._on_loop)
        self._on_audio()
        self.navigator.add_plot(self.plot, 1.0)

    def _sync_follow(self) -> None:
        if self.follow_box.isChecked() != self.navigator.follow:
            self.follow_box.blockSignals(True)
            self.follow_box.setChecked(self.navigator.follow)
            self.follow_box.blockSignals(False)

    def detach(self) -> None:
        super().detach()
        self.overview.detach()
        if self.tracks is not None:
            self.tracks.detach()
        if self.navigator.parent() is self:
            self.navigator.detach()

    @staticmethod
    def _has(name: str) -> bool:
        try:
            pg.colormap.get(name)
            return True
        except Exception:  # noqa: BLE001
            return False

    def _hover_text(self, x: float, y: float) -> str | None:
        wav = self.session.audio
        if wav is None or not 0 <= x < wav.size / SAMPLE_RATE:
            return None
        fps = self.session.fps
        text = f"{x:.3f} s   {frame_text(int(x * fps), self.session.n_frames)}"
        if self.mel_box.isChecked() and self._mel_cache is not None:
            m = self._mel_cache[1]
            col = min(m.shape[0] - 1, int(x * 100.0))
            band = int(np.clip((y + 1.0) / 2.0 * m.shape[1], 0, m.shape[1] - 1))
            return text + f"   mel band {band} of {m.shape[1]}: {m[col, band]:.1f} dB"
        i = min(wav.size - 1, int(x * SAMPLE_RATE))
        lo, hi = max(0, i - 80), min(wav.size, i + 80)
        return text + f"   amplitude {float(np.abs(wav[lo:hi]).max()):.3f} (peak of 10 ms)"

    def _on_audio(self) -> None:
        wav = self.session.audio
        self._mel_cache = None
        if wav is None:
            self.curve.setData([], [])
            self.mel.clear()
            return
        dur = wav.size / SAMPLE_RATE
        # min/max envelope fine enough for a zoomed-in window (400 bins per second); the
        # curve draws only the visible part, peak-downsampled to the plot's width
        bins = int(min(wav.size, max(4000, dur * ENVELOPE_BINS_PER_S)))
        edges = np.linspace(0, wav.size, bins + 1).astype(np.int64)
        lo = np.minimum.reduceat(wav, edges[:-1])
        hi = np.maximum.reduceat(wav, edges[:-1])
        t = (edges[:-1] + edges[1:]) / 2.0 / SAMPLE_RATE
        x = np.repeat(t, 2)
        y = np.stack([lo, hi], axis=1).reshape(-1)
        self.curve.setData(x, y)
        peak = float(max(1e-3, -float(wav.min()), float(wav.max())))
        self._ylim = (-peak * 1.05, peak * 1.05)
        self.playhead.set_span(-peak * 2, peak * 2)
        if self.mel_box.isChecked():
            self._show_mel()
        else:
            self.plot.setYRange(*self._ylim, padding=0)

    def _show_mel(self) -> None:
        wav = self.session.audio
        if wav is None:
            return
        if self._mel_cache is None or self._mel_cache[0] != id(wav):
            feats, engine = self.session.features, self.session.engine
            if (feats is not None and feats.complete and engine is not None
                    and engine.config.variant == "compact"):
                m = feats.mel.numpy()              # the style encoder's input: this log_mel(wav)
            else:
                from memorytalker.media.audio import log_mel

                m = log_mel(wav)                   # (F, 80) dB at 100 Hz
            self._mel_cache = (id(wav), m)
        m = self._mel_cache[1]
        img = m.T                                   # (80, F): rows = mel bands (y)
        top = float(img.max())
        self.mel.setImage(img, levels=(top - 80.0, top))
        self.mel_bar.setLevels((top - 80.0, top))
        dur = wav.size / SAMPLE_RATE
        self.mel.setRect(0.0, -1.0, dur, 2.0)
        self.plot.setYRange(-1.0, 1.0, padding=0)
        self.playhead.set_span(-2.0, 2.0)

    def set_mel(self, on: bool) -> None:
        """Show the log-mel spectrogram (memorytalker.media.audio.log_mel) instead of the waveform."""
        if self.mel_box.isChecked() != on:
            self.mel_box.setChecked(on)
            return
        self.mel.setVisible(on)
        self.mel_bar.setVisible(on)
        self.curve.setVisible(not on)
        self.plot.setLabel("left", "mel band (low to high)" if on else "amplitude")
        self.plot.getAxis("left").setStyle(showValues=not on)
        self.playhead.setPen(pg.mkPen("#00e5ff", width=2) if on else PLAYHEAD_PEN)  # visible on magma
        if self.tracks is not None:
            self.tracks.match_right(self.mel_bar if on else None)
        if on:
            self._show_mel()
        elif self.session.audio is not None:
            self.plot.setYRange(*self._ylim, padding=0)
            self.playhead.set_span(self._ylim[0] * 2, self._ylim[1] * 2)

    def _on_frame(self, frame: int) -> None:
        self.playhead.setValue(frame / self.session.fps)
        if self.tracks is not None:
            self.tracks.move(frame)

    def _on_loop(self, state) -> None:
        loop, lo, hi = state
        self.region.setVisible(bool(loop) and self.session.n_frames > 0)
        fps = self.session.fps
        self.region.setRegion((lo / fps, (hi + 1) / fps))


# --------------------------------------------------------------------------------------------
# Heatmap helper
# --------------------------------------------------------------------------------------------
class _Heatmap:
    """An ImageItem (rows x frames) in a PlotItem with a playhead line, a colour bar with
    its unit, named axes and click-to-seek."""

    def __init__(self, layout: pg.GraphicsLayoutWidget, session: Session | ComparisonPane, title: tuple[str, str],
                 cmap: str = HEAT_CMAP, row: int = 0, col: int = 0, *, units: str = "",
                 rows_name: str = "slot") -> None:
        from app.time_axis import Playhead

        self.plot = _plain_plot(layout.addPlot(row=row, col=col))
        set_title(self.plot, *title)
        self.plot.setLabel("left", rows_name)
        self.plot.setLabel("bottom", "frame")
        self.image = pg.ImageItem()
        self.image.setColorMap(_cmap(cmap))
        self.plot.addItem(self.image)
        self.bar = pg.ColorBarItem(values=(0.0, 1.0), colorMap=_cmap(cmap), label=units,
                                   interactive=False, width=10)
        self.bar.setImageItem(self.image, insert_in=self.plot)
        self.playhead = Playhead()
        self.plot.addItem(self.playhead, ignoreBounds=True)
        self.data = np.zeros((0, 0), np.float32)
        self.levels = (0.0, 1.0)
        self._range: tuple[int, int] | None = None
        _click_to_seek(self.plot, lambda x: session.seek(int(np.floor(max(0.0, x)))))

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


# --------------------------------------------------------------------------------------------
# Key addresses
# --------------------------------------------------------------------------------------------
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
                 navigator: Any = None) -> None:
        super().__init__(session, parent, own_readout=own_readout, navigator=navigator)
        self.on_slot = on_slot
        self.heat = _Heatmap(self.glw, session, (
            "Key address: which memory slot each frame reads", "K = softmax(\u03ba \u00b7 logits)"),
            units="weight (column sums to 1)")
        self.heat.plot.showAxis("right")
        self.bars_plot = _plain_plot(self.glw.addPlot(row=0, col=1))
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
        from app.help import install_help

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
        r = self.session.result
        if r is None or not 0 <= slot < r.key_address.shape[1]:
            return None
        f = min(self.session.frame, r.n_frames - 1)
        return f"slot {slot_name(self._labels, slot)}   {self._time(f)}   K = {r.key_address[f, slot]:.3f}"

    def _on_result(self, result) -> None:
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

    def _show_frame(self, r: Any, frame: int) -> None:
        self.bars.set(r.key_address[frame])


# --------------------------------------------------------------------------------------------
# Style
# --------------------------------------------------------------------------------------------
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

    def paintEvent(self, ev) -> None:  # noqa: N802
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


class StylePanel(_Panel):
    """Predicted and used style weights per slot, the style scale (slider, numeric entry,
    marks at the prediction and 1.0), the lip opening at this frame with the overrides and
    as predicted, single-slot overrides (click a bar or pick a slot), the generic-memory
    toggle, the difference colouring, reset.

    Every change calls a Session command, which re-runs only ``Engine.decode`` off the GUI
    thread; playback continues.

    Args:
        on_slot: called with the slot of a clicked bar (the main window opens the inspector).
    """

    def __init__(self, session: Session, actions: Any, parent: QWidget | None = None, *,
                 on_slot: Callable[[int], None] | None = None) -> None:
        super().__init__(session, parent)
        self.on_slot = on_slot
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 2, 4, 2)
        self.widget = pg.PlotWidget(self)
        self.widget.setMinimumHeight(MIN_PLOT_HEIGHT + 6)    # + the top axis of slot names
        self.plot = _plain_plot(self.widget.getPlotItem())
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
        for aid in ("style.generic", "style.reset", "view.difference", "style.closure"):
            if aid in actions:
                b = QToolButton(self)
                b.setDefaultAction(actions[aid])
                keyboard_reachable(b, actions[aid].text())
                buttons.addWidget(b)
        self.generic_btn = buttons.itemAt(0).widget()
        self.reset_btn = buttons.itemAt(1).widget()
        self.pending_label = QLabel("", self)
        buttons.addWidget(self.pending_label, 1)
        grid.addLayout(buttons, 4, 0, 1, 5)
        lay.addLayout(grid)
        from app.help import install_help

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
        from memorytalker.model.inference import OVERRIDE_LIMIT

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

    def _on_reference(self, ref) -> None:
        self._show_lip(self.session.frame)

    def _show_lip(self, frame: int) -> None:
        """The lip opening at ``frame`` (mm), with the overrides and as predicted: one frame
        of each result (:meth:`memorytalker.media.face.FaceAsset.lip_gap`), so long clips
        stay cheap."""
        from memorytalker.media.face import bundled_face_for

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


# --------------------------------------------------------------------------------------------
# Retrieved memory features
# --------------------------------------------------------------------------------------------
class RetrievedPanel(_HeatmapPanel):
    """Retrieved memory features over time (channels x frames), the stylised minus generic
    retrieval, and the current frame's vectors."""

    def __init__(self, session: Session, parent: QWidget | None = None, *, navigator: Any = None) -> None:
        super().__init__(session, parent, navigator=navigator)
        self.heat = _Heatmap(self.glw, session, (
            "Retrieved memory: what the decoder reads", "K \u00b7 diag(w_s) \u00b7 M"),
            row=0, units="feature value", rows_name="channel")
        self.heat.plot.hideAxis("bottom")              # the frame axis is shown once, below
        self.diff = _Heatmap(self.glw, session, (
            "What the style changes: stylised minus generic", "K\u00b7diag(w_s)\u00b7M \u2212 K\u00b7M"),
            DIFF_CMAP, row=1, units="difference", rows_name="channel")
        self.vec_plot = _plain_plot(self.glw.addPlot(row=2, col=0))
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
            hover(h.plot, lambda x, y, h=h: self._hover_heat(h, x, y), self.readout.emit)
        hover(self.vec_plot, self._hover_vec, self.readout.emit)
        from app.help import install_help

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
        r = self.session.result
        ch = int(round(x))
        if r is None or not 0 <= ch < r.retrieved.shape[1]:
            return None
        f = min(self.session.frame, r.n_frames - 1)
        return (f"channel {ch}   {self._time(f)}   stylised {r.retrieved[f, ch]:+.4f}   "
                f"generic {r.generic_retrieved[f, ch]:+.4f}")

    def _on_result(self, r) -> None:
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

    def _show_frame(self, r: Any, frame: int) -> None:
        self.curve.set(r.retrieved[frame])
        self.generic_curve.set(r.generic_retrieved[frame])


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
