"""The studio's plotting toolkit: what every pyqtgraph plot of the GUI shares.

:func:`configure_pyqtgraph` sets pyqtgraph's global options (white background, black text,
images indexed like numpy arrays); the studio calls it once at start (``memorytalker_studio.main``), the GUI
tests once per session (``tests/gui/conftest.py``), before any plot exists. The rest:

* sizes: :data:`MIN_VIEW_HEIGHT`, :data:`PLOT_CHROME`, :data:`MIN_PLOT_HEIGHT` (pixels; the
  layout keeps every plot at least this tall), :data:`SLOT_LABEL_PX`;
* pens and colour maps: :data:`PLAYHEAD_PEN`, :data:`SELECTED_PEN`, :data:`HEAT_CMAP`,
  :data:`DIFF_CMAP`, :func:`colormap`;
* plots: :func:`plain_plot` (no menu, no mouse pan/zoom, small tick font, cached static
  items), :func:`set_title` (words first, the formula after them or in the tooltip),
  :func:`label_every_slot`, :func:`slot_name`, :func:`small_font`;
* cheap items that rewrite one path per update: :class:`Bars` (:func:`bar_path`),
  :class:`Steps`;
* mouse: :func:`hover` (a read-out line in data units), :func:`on_click`,
  :func:`click_to_seek`; :func:`unsubscribe_all` for the session subscriptions of a view.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QPointF, Qt
from PySide6.QtGui import QBrush, QColor, QFont, QFontMetrics, QPainterPath, QPen
from PySide6.QtWidgets import QGraphicsPathItem

from memorytalker_studio.time_axis import cache_static

PLAYHEAD_PEN = pg.mkPen("#d62728", width=2)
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


def configure_pyqtgraph() -> None:
    """Set pyqtgraph's global options for the studio's plots: white background and black
    text (``background``/``foreground``, read when a plot widget or axis is made), images
    indexed (row, column) like the numpy arrays the panels hand over (``imageAxisOrder``), no
    antialiasing (cheap redraws). Call it once before the first plot is made."""
    pg.setConfigOptions(antialias=False, imageAxisOrder="row-major", background="w", foreground="k")


def colormap(name: str) -> pg.ColorMap:
    """pyqtgraph's colour map ``name`` (e.g. :data:`HEAT_CMAP`); black to white where this
    pyqtgraph lacks it."""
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


def _title_metrics() -> QFontMetrics:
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


def small_font() -> QFont:
    """The 7 pt font of tick labels and slot names."""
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
        ax.setStyle(tickFont=small_font(), tickLength=3)


def plain_plot(plot: pg.PlotItem) -> pg.PlotItem:
    """``plot`` made a studio plot and returned: no context menu, no auto-range button, no
    mouse pan/zoom (the time navigator owns those), small tick labels without SI prefixes,
    and its static items cached (:func:`memorytalker_studio.time_axis.cache_static`: a playhead moves over
    pixmaps)."""
    plot.setMenuEnabled(False)
    plot.hideButtons()
    plot.setMouseEnabled(x=False, y=False)
    for name in ("left", "bottom", "right", "top"):
        ax = plot.getAxis(name)
        ax.setStyle(tickFont=small_font())
        ax.enableAutoSIPrefix(False)       # values as they are, not "(x0.001)"
    cache_static(plot)                     # a playhead moves over pixmaps
    return plot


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

    def moved(pos: QPointF) -> None:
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

    def clicked(ev: Any) -> None:     # pyqtgraph's MouseClickEvent
        if ev.button() != Qt.MouseButton.LeftButton:
            return
        vb = plot.getViewBox()
        if not vb.sceneBoundingRect().contains(ev.scenePos()):
            return
        p = vb.mapSceneToView(ev.scenePos())
        fn(float(p.x()), float(p.y()))
        ev.accept()

    plot.scene().sigMouseClicked.connect(clicked)


def click_to_seek(plot: pg.PlotItem, seek: Callable[[float], None]) -> None:
    """Left click in ``plot``'s view box calls ``seek(x)`` (x in the plot's data units)."""
    on_click(plot, lambda x, _y: seek(x))
