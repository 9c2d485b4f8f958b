"""Time navigation of the studio's time panels: one visible time range that follows the
playhead, zooms and pans with the mouse, and an overview strip of the whole clip.

:class:`TimeNavigator` holds the range (seconds) of a window's time panels (the waveform in
seconds, the key-address and retrieved heatmaps in frames: each plot is registered with its
units per second) and keeps them in step. It follows the playhead a page at a time
(:func:`memorytalker.utils.timeline.follow_window`: the content stays still between pages,
so a frame only moves the playhead lines). The mouse wheel zooms about the cursor, a drag
pans; doing either stops the following until playback starts again or :meth:`set_follow`
(the "follow" box) turns it back on. :class:`OverviewStrip` draws the whole clip's envelope
over a clock-time axis, with the visible range (drag it to pan) and the playhead (click to
seek there).
:class:`Playhead` is the cheap vertical line all of them move per frame (a plain
``QGraphicsLineItem``: moving it is one C++ call, where pyqtgraph's ``InfiniteLine``
recomputes its bounds in Python); :func:`cache_static` keeps the curves it passes over in
pixmaps, so a move repaints a strip a few pixels wide from memory.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QObject, QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QFont, QPen, QPixmapCache
from PySide6.QtWidgets import QGraphicsItem, QGraphicsLineItem

from memorytalker.media.audio import SAMPLE_RATE
from memorytalker.utils.timeline import follow_window
from memorytalker_studio.covered import gate_frames

if TYPE_CHECKING:
    from memorytalker.studio.compare import ComparisonPane
    from memorytalker.studio.session import Session

DEFAULT_SPAN_S = 10.0     # what a time panel shows: 10 s, the playhead a page at a time
MIN_SPAN_S = 0.25
PLAYHEAD_COLOR = "#d62728"


class Playhead(QGraphicsLineItem):
    """A vertical line at ``value()`` (data x) over the y extent set by :meth:`set_span`.

    Add it with ``plot.addItem(line, ignoreBounds=True)``; :meth:`setValue` moves it (one
    C++ ``setPos``); ``setPen`` as for any graphics item (cosmetic widths in pixels)."""

    def __init__(self, color: str = PLAYHEAD_COLOR, width: float = 2.0, z: float = 10.0) -> None:
        super().__init__()
        self._pad = 1.0
        self._rect = QRectF()
        self.setPen(pg.mkPen(color, width=width))
        self.setZValue(z)
        self._x = 0.0
        self.set_span(-1.0, 1.0)

    def setPen(self, pen) -> None:  # noqa: N802 - Qt name
        pen = QPen(pen)
        pen.setCosmetic(True)
        self.prepareGeometryChange()
        self._pad = pen.widthF() / 2.0 + 1.0       # pixels either side of the line
        super().setPen(pen)

    def set_span(self, y0: float, y1: float) -> None:
        self.setLine(0.0, float(y0), 0.0, float(y1))
        self._rect = QRectF(0.0, min(y0, y1), 0.0, abs(float(y1) - float(y0)))

    def boundingRect(self) -> QRectF:  # noqa: N802 - Qt name
        """The line padded by its pen in pixels: Qt's pads by the pen width in data units,
        which for a cosmetic pen of 2 px on a waveform in seconds is 2 s, so each move
        repainted a strip ~100 px wide. The padding follows the scale, which changes only
        with the transforms of the plot (Qt asks for the rect again then); pyqtgraph's scene
        units are the view's pixels."""
        t = self.sceneTransform()
        px = self._pad / max(abs(t.m11()), 1e-12)
        py = self._pad / max(abs(t.m22()), 1e-12)
        return self._rect.adjusted(-px, -py, px, py)

    def setValue(self, x: float) -> None:  # noqa: N802 - the InfiniteLine name
        x = float(x)
        if x != self._x:
            self._x = x
            self.setPos(QPointF(x, 0.0))

    def value(self) -> float:
        return self._x


CACHED_ITEMS = (pg.PlotCurveItem, pg.LinearRegionItem, pg.InfiniteLine)
"""The pyqtgraph items :func:`cache_static` draws once into pixmaps: a curve strokes its
whole path for every strip a playhead exposes. Not axes and images (drawn clipped to the
strip, cheap; the cache would cut the last pixel of an axis line and round an image's
column edges differently), nor ScatterPlotItem / TextItem (they paint in the view's
pixels, not in their own coordinates)."""
PIXMAP_CACHE_KB = 64 * 1024
"""Qt's pixmap cache, which holds the item caches: its default 10 MB could evict them and
then draw an item twice per frame (the main window's cached items take ~2 MB)."""


class _CacheChildren:
    """pyqtgraph's view-box child group calls :meth:`itemsChanged` when an item is added."""

    def __init__(self, group: QGraphicsItem) -> None:
        self.group = group

    def itemsChanged(self) -> None:  # noqa: N802 - pyqtgraph's name
        todo = list(self.group.childItems())
        while todo:
            item = todo.pop()
            todo.extend(item.childItems())           # a PlotDataItem's curve, a region's lines
            if isinstance(item, CACHED_ITEMS) and item.cacheMode() == QGraphicsItem.CacheMode.NoCache:
                item.setCacheMode(QGraphicsItem.CacheMode.DeviceCoordinateCache)


def cache_static(plot: pg.PlotItem) -> None:
    """Draw the :data:`CACHED_ITEMS` in ``plot``'s view box (now and added later) once into
    pixmaps (Qt's device-coordinate cache): a :class:`Playhead` moving over a curve then
    repaints its strip from the pixmap instead of stroking the curve again. Qt draws an item
    again when it calls ``update()`` (new data, pen) or its transform to the screen changes
    (a new range, a resize); playheads, bars and other per-frame items are plain Qt items
    and stay uncached."""
    if QPixmapCache.cacheLimit() < PIXMAP_CACHE_KB:
        QPixmapCache.setCacheLimit(PIXMAP_CACHE_KB)
    group = plot.getViewBox().childGroup
    listeners = getattr(group, "itemsChangedListeners", None)
    if listeners is not None and not any(isinstance(x, _CacheChildren) for x in listeners):
        listener = _CacheChildren(group)
        plot.static_cache = listener               # the listeners list holds weak references
        listeners.append(listener)
        listener.itemsChanged()


class TimeNavigator(QObject):
    """The visible time range of a window's time panels (see the module docstring).

    Args:
        session: the Session (or a comparison pane) whose playhead they follow; its
            ``audio`` / ``n_frames`` / ``fps`` give the clip's duration.
        span_s: the width of the range a new clip starts with.
    Signals:
        changed(float, float): the range (seconds) changed.
    Attributes:
        follow: whether the range pages with the playhead.
    """

    changed = Signal(float, float)

    def __init__(self, session: Session | ComparisonPane, parent: QObject | None = None, *,
                 span_s: float = DEFAULT_SPAN_S) -> None:
        super().__init__(parent)
        self.session = session
        self.span = float(span_s)
        self.follow = True
        self.lo, self.hi = 0.0, self.span
        self._plots: list[tuple[pg.PlotItem, float]] = []    # (plot, units per second)
        self._applying = False
        self._unsub = [session.subscribe("frame", self._on_frame),
                       session.subscribe("result", lambda r: self._on_clip())]
        for ev in ("audio", "playing"):
            if ev in getattr(session, "EVENT_NAMES", ()):
                self._unsub.append(session.subscribe(ev, getattr(self, f"_on_{ev}")))

    # -- registration ----------------------------------------------------------------------
    def add_plot(self, plot: pg.PlotItem, units_per_second: float | None = None) -> None:
        """Keep ``plot``'s x range on the shared range; its x axis counts
        ``units_per_second`` per second (1: seconds; None: the clip's fps, i.e. frames)."""
        vb = plot.getViewBox()
        plot.setMouseEnabled(x=True, y=False)
        vb.setMouseMode(pg.ViewBox.PanMode)
        entry = [plot, units_per_second]
        self._plots.append(entry)   # type: ignore[arg-type]
        vb.sigRangeChangedManually.connect(lambda *_a, e=entry: self._manual(e))
        self._apply_limits()
        self._apply()

    def detach(self) -> None:
        for u in self._unsub:
            u()
        self._unsub = []

    # -- the range -------------------------------------------------------------------------
    @property
    def duration(self) -> float:
        """Seconds of the clip: its audio, else its frames."""
        s = self.session
        wav = getattr(s, "audio", None)
        if wav is not None:
            return wav.size / SAMPLE_RATE
        n = int(getattr(s, "n_frames", 0) or 0)
        return n / float(getattr(s, "fps", 30.0) or 30.0)

    def visible(self) -> tuple[float, float]:
        """The range now shown, seconds."""
        return self.lo, self.hi

    def set_range(self, lo: float, hi: float, *, manual: bool = False) -> None:
        """Show ``lo..hi`` seconds (clamped to the clip); ``manual`` stops following."""
        dur = max(self.duration, MIN_SPAN_S)
        width = min(max(float(hi) - float(lo), MIN_SPAN_S), dur)
        lo = min(max(float(lo), 0.0), dur - width)
        if manual:
            self.follow = False
            self.span = width
        if (lo, lo + width) != (self.lo, self.hi):
            self.lo, self.hi = lo, lo + width
            self._apply()
            self.changed.emit(self.lo, self.hi)

    def zoom(self, factor: float, center_s: float | None = None) -> None:
        """Zoom by ``factor`` (> 1: show less) about ``center_s`` (default the playhead)."""
        c = self._playhead_s() if center_s is None else float(center_s)
        w = (self.hi - self.lo) / float(factor)
        a = (c - self.lo) / max(self.hi - self.lo, 1e-9)
        self.set_range(c - a * w, c - a * w + w, manual=True)

    def show_all(self) -> None:
        self.set_range(0.0, self.duration, manual=True)

    def set_follow(self, on: bool) -> None:
        """Page with the playhead (again), keeping the current width."""
        self.follow = bool(on)
        if self.follow:
            self._follow_playhead()

    # -- internals ---------------------------------------------------------------------------
    def _playhead_s(self) -> float:
        s = self.session
        return int(getattr(s, "frame", 0)) / float(getattr(s, "fps", 30.0) or 30.0)

    def _scale(self, units: float | None) -> float:
        return float(units) if units is not None else float(getattr(self.session, "fps", 30.0) or 30.0)

    def _apply(self) -> None:
        self._applying = True
        try:
            for plot, units in self._plots:
                k = self._scale(units)
                plot.getViewBox().setXRange(self.lo * k, self.hi * k, padding=0)
        finally:
            self._applying = False

    def _apply_limits(self) -> None:
        dur = max(self.duration, MIN_SPAN_S)
        for plot, units in self._plots:
            k = self._scale(units)
            plot.getViewBox().setLimits(xMin=0.0, xMax=dur * k, minXRange=MIN_SPAN_S * k,
                                        maxXRange=dur * k)

    def _manual(self, entry) -> None:
        if self._applying:
            return
        plot, units = entry
        k = self._scale(units)
        lo, hi = plot.getViewBox().viewRange()[0]
        self.set_range(lo / k, hi / k, manual=True)

    def _follow_playhead(self) -> None:
        lo, hi = follow_window(self.lo, self.lo + self.span, self._playhead_s(), self.duration)
        self.set_range(lo, hi)

    def _on_frame(self, frame: int) -> None:
        if self.follow:
            self._follow_playhead()

    def _on_clip(self) -> None:
        self._apply_limits()
        if self.follow:
            self._follow_playhead()
        else:
            self.set_range(self.lo, self.hi)
        self._apply()

    def _on_audio(self, _path) -> None:
        self.follow = True
        self.lo, self.hi = -1.0, -1.0           # a new clip: start from its beginning
        self._apply_limits()
        self.set_range(0.0, self.span)
        self._follow_playhead()

    def _on_playing(self, playing: bool) -> None:
        if playing and not self.follow:
            self.set_follow(True)


def clock_text(seconds: float, step: float, minutes: bool) -> str:
    """A time tick: "1:30" / "1:30.5" (``minutes``, for clips of a minute or more) or "12 s" /
    "2.5 s"; decimals as fine as the tick ``step`` (seconds) needs."""
    decimals = 0 if step >= 1 else (1 if step >= 0.1 else 2)
    if not minutes:
        return f"{seconds:.{decimals}f} s"
    m, s = divmod(round(seconds, decimals), 60.0)
    width = 2 if decimals == 0 else 3 + decimals
    return f"{int(m)}:{s:0{width}.{decimals}f}"


class ClockAxis(pg.AxisItem):
    """A time axis in seconds labelled as clock times (:func:`clock_text`)."""

    def __init__(self, orientation: str = "bottom", **kw) -> None:
        super().__init__(orientation, **kw)
        self.minutes = False

    def tickStrings(self, values, scale, spacing):  # noqa: N802 - pyqtgraph's name
        return [clock_text(v * scale, spacing * scale, self.minutes) for v in values]


class OverviewStrip(pg.PlotWidget):
    """The whole clip's waveform envelope over a time axis ("0:00 1:00 2:00 ..."), the range
    the time panels show (drag it to pan) and the playhead (click to seek there)."""

    AXIS_HEIGHT = 18
    HEIGHT = 64 + AXIS_HEIGHT   # a data area of 60 px: readable like every plot (tests/gui/test_layout.py)

    def __init__(self, session: Session, navigator: TimeNavigator, parent=None) -> None:
        super().__init__(parent)
        self.session = session
        self.navigator = navigator
        self.setFixedHeight(self.HEIGHT)
        self.plot = self.getPlotItem()
        self.plot.setMenuEnabled(False)
        self.plot.hideButtons()
        self.plot.setMouseEnabled(x=False, y=False)
        self.plot.hideAxis("left")
        self.axis = ClockAxis("bottom")
        self.plot.setAxisItems({"bottom": self.axis})
        font = QFont()
        font.setPointSize(7)
        self.axis.setStyle(tickFont=font, tickLength=-4, tickTextOffset=2)
        self.axis.setHeight(self.AXIS_HEIGHT)
        self.plot.showAxis("bottom")
        cache_static(self.plot)
        self.plot.getViewBox().setDefaultPadding(0.0)
        self.setToolTip("the whole clip: the shaded range is what the time panels show (drag it); "
                        "click to seek")
        self.curve = pg.PlotCurveItem(pen=pg.mkPen("#7f9cbf"))
        self.plot.addItem(self.curve)
        self.region = pg.LinearRegionItem(movable=True, brush=pg.mkBrush(59, 110, 165, 50),
                                          pen=pg.mkPen("#3b6ea5"))
        for line in self.region.lines:        # the range is panned whole; zoom is the wheel's
            line.setMovable(False)
        self.region.setZValue(5)
        self.plot.addItem(self.region, ignoreBounds=True)
        self.region.sigRegionChanged.connect(self._region_dragged)
        self.playhead = Playhead()
        self.plot.addItem(self.playhead, ignoreBounds=True)
        self._setting = False
        self.plot.scene().sigMouseClicked.connect(self._clicked)
        self._unsub = [session.subscribe("frame", gate_frames(self, session, self._on_frame))]
        if "audio" in getattr(session, "EVENT_NAMES", ()):
            self._unsub.append(session.subscribe("audio", lambda p: self._on_audio()))
        navigator.changed.connect(self._on_range)
        self._on_audio()

    def detach(self) -> None:
        for u in self._unsub:
            u()
        self._unsub = []

    def _on_audio(self) -> None:
        wav = getattr(self.session, "audio", None)
        if wav is None or wav.size == 0:
            self.curve.setData([], [])
            return
        bins = int(min(1200, wav.size))
        edges = np.linspace(0, wav.size, bins + 1).astype(np.int64)
        peak = np.maximum(np.abs(np.maximum.reduceat(wav, edges[:-1])),
                          np.abs(np.minimum.reduceat(wav, edges[:-1])))
        t = (edges[:-1] + edges[1:]) / 2.0 / SAMPLE_RATE
        x = np.repeat(t, 2)
        y = np.stack([-peak, peak], axis=1).reshape(-1)
        self.curve.setData(x, y, connect="pairs")
        top = float(max(1e-3, peak.max()))
        dur = wav.size / SAMPLE_RATE
        self.axis.minutes = dur >= 60.0
        self.plot.setXRange(0.0, dur, padding=0)
        self.plot.setYRange(-top, top, padding=0.05)
        self.playhead.set_span(-top * 1.1, top * 1.1)
        self._on_range(*self.navigator.visible())
        self._on_frame(getattr(self.session, "frame", 0))

    def _on_range(self, lo: float, hi: float) -> None:
        self._setting = True
        try:
            self.region.setRegion((lo, hi))
        finally:
            self._setting = False

    def _region_dragged(self) -> None:
        if self._setting:
            return
        lo, hi = self.region.getRegion()
        self.navigator.set_range(lo, hi, manual=True)

    def _on_frame(self, frame: int) -> None:
        self.playhead.setValue(int(frame) / float(getattr(self.session, "fps", 30.0) or 30.0))

    def _clicked(self, ev) -> None:
        if ev.button() != Qt.MouseButton.LeftButton or ev.isAccepted():
            return
        vb = self.plot.getViewBox()
        if not vb.sceneBoundingRect().contains(ev.scenePos()):
            return
        t = float(vb.mapSceneToView(ev.scenePos()).x())
        self.session.seek_time(max(0.0, t))
        ev.accept()
