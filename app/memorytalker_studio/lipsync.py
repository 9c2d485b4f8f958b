"""Lip sync in the studio: the phone strip and the lip-gap curve under the waveform, and the
lip-sync check panel.

All three show a :class:`memorytalker.studio.lipsync.LipSync` (the phones of the clip and the
report of :func:`memorytalker.evaluation.lipsync.check_lipsync`):

- :class:`LipTrackRows` adds two rows under the waveform plot, in the same layout and on the
  same time axis (x-linked, equal axis widths: a phone sits exactly under its sound): the
  **phone strip** (words above, phones below; bilabials orange, open vowels green, a bilabial
  that did not close or an open vowel that did not open outlined in red) and the **lip gap**
  (mm per frame, a step per frame, with the 2.5 mm line a bilabial must reach and a red mark
  on each failure's extreme frame). Both follow the navigator's time range and the playhead
  (per frame only their playhead lines move; the strip paints only the phones under what
  changed); hover reads out the phone, its word and its extreme, or the lip gap at that frame;
  a click seeks.
- :class:`LipSyncPanel` (the "Lip sync" dock): where the phones come from, the four figures,
  and the table of the bilabials that did not close and the open vowels that did not open
  (time, frame, word, phone, gap, target; every bilabial and open vowel with "show all"); a
  click on a row seeks to its frame.
"""

from __future__ import annotations

import bisect
import html
import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QRectF, Qt
from PySide6.QtGui import QBrush, QColor, QFont, QFontMetrics, QPen
from PySide6.QtWidgets import (
    QAbstractItemView,
    QCheckBox,
    QGraphicsItem,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QTableWidget,
    QTableWidgetItem,
    QToolButton,
    QVBoxLayout,
    QWidget,
)

from memorytalker.evaluation.speech_proxies import BILABIAL_CLOSED_MM
from memorytalker.evaluation.speech_proxies import phone_kind as speech_phone_kind
from memorytalker.utils.timeline import frame_text
from memorytalker_studio.help import install_help
from memorytalker_studio.panels.base import Panel
from memorytalker_studio.plotkit import MIN_VIEW_HEIGHT, hover, on_click, plain_plot, set_title
from memorytalker_studio.time_axis import Playhead

if TYPE_CHECKING:
    from memorytalker.studio.lipsync import LipSync
    from memorytalker.studio.session import Session

log = logging.getLogger(__name__)

__all__ = ["PhoneStripItem", "LipTrackRows", "LipSyncPanel", "LEFT_AXIS_PX", "phone_kind"]

LEFT_AXIS_PX = 52
"""Width of the left axis of the waveform, phone strip and lip-gap plots: equal widths keep
their data areas, and so their time axes, one above the other."""
STRIP_PX = MIN_VIEW_HEIGHT + 2
"""Height of the phone strip's data area: a row of words over a row of phones."""
COLORS = {"bilabial": ("#fdd0a2", "#d9480f"), "open vowel": ("#c7e9c0", "#2b8a3e"),
          "other": ("#eeeeee", "#9a9a9a")}
"""(fill, outline) of a phone box by kind."""
FAIL = "#d62728"
WORD_FILLS = ("#f7f7f7", "#e6e6e6")


def phone_kind(phone: str) -> str:
    """"bilabial", "open vowel" (:func:`memorytalker.evaluation.speech_proxies.phone_kind`),
    "silence" or "other"."""
    return speech_phone_kind(phone) or ("silence" if phone == "sil" else "other")


def _font(size: int, bold: bool = False) -> QFont:
    f = QFont()
    f.setPointSize(size)
    f.setBold(bold)
    return f


class PhoneStripItem(pg.GraphicsObject):
    """The phones (row y 0..1) and words (row y 1..2) of a clip as boxes over time (x in
    seconds), labelled where the label fits; a failing phone is outlined in red.

    ``set(phones, failing)``: ``phones`` a ClipPhones (or None), ``failing`` the ids of its
    Phone objects whose check failed. Painting draws only the boxes in the exposed part of the
    view, so the playhead moving over it repaints a few boxes, not the strip."""

    def __init__(self) -> None:
        super().__init__()
        self.setFlag(QGraphicsItem.GraphicsItemFlag.ItemUsesExtendedStyleOption, True)
        self.setCacheMode(QGraphicsItem.CacheMode.DeviceCoordinateCache)   # as cache_static
        self.phones: list[Any] = []
        self.starts: list[float] = []
        self.words: list[tuple[float, float, str]] = []
        self.word_starts: list[float] = []
        self.failing: set[int] = set()
        self.duration = 1.0
        self.phone_font, self.bold_font, self.word_font = _font(7), _font(7, True), _font(7)
        self._fm = QFontMetrics(self.phone_font)
        self._fm_bold = QFontMetrics(self.bold_font)

    def set(self, phones, failing: set[int], duration: float) -> None:
        self.prepareGeometryChange()
        self.phones = [p for p in (phones.phones if phones is not None else ()) if p.end_s > p.start_s]
        self.starts = [p.start_s for p in self.phones]
        words: list[list] = []
        for p in self.phones:
            if p.word is None:
                continue
            if words and words[-1][2] == p.word and abs(words[-1][1] - p.start_s) < 1e-6:
                words[-1][1] = p.end_s
            else:
                words.append([p.start_s, p.end_s, p.word])
        self.words = [tuple(w) for w in words]
        self.word_starts = [w[0] for w in self.words]
        self.failing = set(failing)
        self.duration = max(float(duration), max((p.end_s for p in self.phones), default=0.0), 1e-3)
        self.update()

    def boundingRect(self) -> QRectF:  # noqa: N802 - Qt name
        return QRectF(0.0, 0.0, self.duration, 2.0)

    @staticmethod
    def _span(starts: list[float], items: list, a: float, b: float) -> range:
        """Indices of ``items`` (sorted by start) that overlap ``a..b``."""
        i = max(0, bisect.bisect_right(starts, a) - 1)
        j = bisect.bisect_right(starts, b)
        return range(i, min(j, len(items)))

    def paint(self, painter, option, widget=None) -> None:  # QGraphicsItem.paint
        exposed = option.exposedRect if option.exposedRect.isValid() else self.boundingRect()
        a, b = exposed.left(), exposed.right()
        to_px = painter.transform()
        thin = QPen(QColor("#9a9a9a"))
        thin.setCosmetic(True)
        for k in self._span(self.word_starts, self.words, a, b):
            s, e, w = self.words[k]
            painter.setPen(thin)
            painter.setBrush(QBrush(QColor(WORD_FILLS[k % 2])))
            painter.drawRect(QRectF(s, 1.0, e - s, 1.0))
        for k in self._span(self.starts, self.phones, a, b):
            p = self.phones[k]
            kind = phone_kind(p.phone)
            if kind == "silence":
                continue
            fill, line = COLORS[kind]
            pen = QPen(QColor(FAIL if id(p) in self.failing else line))
            pen.setCosmetic(True)
            pen.setWidthF(2.5 if id(p) in self.failing else 1.0)
            painter.setPen(pen)
            painter.setBrush(QBrush(QColor(fill)))
            painter.drawRect(QRectF(p.start_s, 0.06, p.end_s - p.start_s, 0.88))
        # labels in pixels, where they fit
        painter.save()
        painter.resetTransform()
        painter.setPen(QColor("#222222"))
        painter.setFont(self.word_font)
        for k in self._span(self.word_starts, self.words, a, b):
            s, e, w = self.words[k]
            r = to_px.mapRect(QRectF(s, 1.0, e - s, 1.0))
            text = self._fm.elidedText(w, Qt.TextElideMode.ElideRight, int(r.width()) - 2)
            if text and text != "\u2026":
                painter.drawText(r, Qt.AlignmentFlag.AlignCenter, text)
        for k in self._span(self.starts, self.phones, a, b):
            p = self.phones[k]
            kind = phone_kind(p.phone)
            if kind == "silence":
                continue
            r = to_px.mapRect(QRectF(p.start_s, 0.0, p.end_s - p.start_s, 1.0))
            marked = kind != "other"
            fm = self._fm_bold if marked else self._fm
            if fm.horizontalAdvance(p.phone) + 2 > r.width():
                continue
            painter.setFont(self.bold_font if marked else self.phone_font)
            painter.setPen(QColor(FAIL if id(p) in self.failing else ("#222222" if marked else "#555555")))
            painter.drawText(r, Qt.AlignmentFlag.AlignCenter, p.phone)
        painter.restore()

    def phone_at(self, t: float):
        k = bisect.bisect_right(self.starts, float(t)) - 1
        if 0 <= k < len(self.phones) and self.phones[k].start_s <= t < self.phones[k].end_s:
            return self.phones[k]
        return None


class LipTrackRows:
    """The phone strip and the lip-gap plot as rows ``row`` and ``row + 1`` of the waveform's
    ``layout`` (a GraphicsLayoutWidget), x-linked to ``above`` (the waveform plot) and on
    ``navigator``'s range (see the module docstring).

    Args:
        session: the Session (playhead, seeks).
        lipsync: the LipSync whose phones and report are shown.
        sink: where hover read-outs go (the panel's ``readout.emit``).
    """

    def __init__(self, layout: pg.GraphicsLayoutWidget, above: pg.PlotItem, session: Session, lipsync: LipSync,
                 navigator: Any, sink: Callable[[str], None], row: int = 1) -> None:
        self.session, self.lipsync = session, lipsync
        self.strip = plain_plot(layout.addPlot(row=row, col=0))
        self.strip.hideAxis("bottom")
        self.strip.setLabel("left", "phones")
        self.strip.getAxis("left").setTicks([[(0.5, "phone"), (1.5, "word")], []])
        self.strip.setYRange(0.0, 2.0, padding=0)
        self.strip.setMinimumHeight(STRIP_PX)
        self.strip.setMaximumHeight(STRIP_PX)
        self.strip.layout.setRowFixedHeight(0, 0)          # no title row
        self.item = PhoneStripItem()
        self.strip.addItem(self.item)
        self.strip_playhead = Playhead()
        self.strip_playhead.set_span(0.0, 2.0)
        self.strip.addItem(self.strip_playhead, ignoreBounds=True)

        self.plot = plain_plot(layout.addPlot(row=row + 1, col=0))
        set_title(self.plot, "Lip gap: upper to lower lip on the midline",
                  f"a bilabial closes at <= {BILABIAL_CLOSED_MM:g} mm (dashed); shaded: sealed by "
                  "the bilabial closure step")
        self.plot.setLabel("left", "lip gap (mm)")
        self.plot.setLabel("bottom", "time", units="s")
        # where the decode's bilabial closure step sealed (its weight, 1 = the plot's height)
        self.sealed = pg.PlotCurveItem(np.zeros(1), np.zeros(0), pen=None, stepMode="center",
                                       fillLevel=0.0, brush=pg.mkBrush(217, 72, 15, 45))
        self.plot.addItem(self.sealed)
        self.curve = pg.PlotCurveItem(np.zeros(1), np.zeros(0), pen=pg.mkPen("#333333", width=1.5),
                                      stepMode="center")
        self.plot.addItem(self.curve)
        self.closed_line = pg.InfiniteLine(BILABIAL_CLOSED_MM, angle=0, movable=False,
                                           pen=pg.mkPen("#d9480f", width=1, style=Qt.PenStyle.DashLine),
                                           label=f"{BILABIAL_CLOSED_MM:g} mm",
                                           labelOpts={"position": 0.02, "color": "#d9480f",
                                                      "anchors": [(0, 1), (0, 1)]})
        self.plot.addItem(self.closed_line, ignoreBounds=True)
        self.marks = pg.ScatterPlotItem(size=9, symbol="x", pen=pg.mkPen(FAIL, width=2), brush=None)
        self.plot.addItem(self.marks)
        self.playhead = Playhead()
        self.plot.addItem(self.playhead, ignoreBounds=True)
        self.note = pg.TextItem("", color="#777777", anchor=(0, 0))
        self.note.setFont(_font(8))
        self.plot.addItem(self.note, ignoreBounds=True)
        for p in (above, self.strip, self.plot):
            p.getAxis("left").setWidth(LEFT_AXIS_PX)
        self.strip.setXLink(above)
        self.plot.setXLink(above)
        navigator.add_plot(self.strip, 1.0)
        navigator.add_plot(self.plot, 1.0)
        hover(self.strip, self._hover_strip, sink)
        hover(self.plot, self._hover_gap, sink)
        on_click(self.strip, lambda x, y: self._seek_phone(x))
        on_click(self.plot, lambda x, y: session.seek_time(max(0.0, x)))
        self.plots = (self.strip, self.plot)
        self._spacers = []
        for p in self.plots:                 # room for the waveform's mel colour bar (col 5)
            spacer = pg.GraphicsWidget()
            spacer.setVisible(False)
            p.layout.addItem(spacer, 2, 5)
            p.layout.setColumnFixedWidth(4, 5)
            self._spacers.append(spacer)
        self._unsub = [lipsync.subscribe("phones", lambda p: self.show()),
                       lipsync.subscribe("report", lambda r: self.show())]
        self.show()

    def detach(self) -> None:
        for u in self._unsub:
            u()
        self._unsub = []

    def match_right(self, bar: Any = None) -> None:
        """Keep the data areas' right edges under the waveform's: as wide a gap as its mel
        colour bar ``bar`` (None: no bar shown)."""
        width = 0.0 if bar is None else float(bar.effectiveSizeHint(Qt.SizeHint.PreferredSize).width())
        for spacer in self._spacers:
            spacer.setFixedWidth(width)
            spacer.setVisible(bar is not None)

    # -- static content (per phones / report) ----------------------------------------------
    def show(self) -> None:
        ls, s = self.lipsync, self.session
        rep = ls.report
        wav = s.audio
        duration = wav.size / 16000.0 if wav is not None else (rep.n_frames / rep.fps if rep else 1.0)
        failing: set[int] = {id(e.phone) for e in rep.failures} if rep is not None else set()
        self.item.set(ls.phones, failing, duration)
        if rep is None:
            self.curve.setData(np.zeros(1), np.zeros(0))
            self.sealed.setData(np.zeros(1), np.zeros(0))
            self.marks.setData([], [])
            self.note.setText(ls.problem or ("" if s.result is None else "checking the lip sync..."))
            self.note.setPos(0.0, 10.0)
            self.plot.setYRange(0.0, 10.0, padding=0)
            self.playhead.set_span(-100.0, 100.0)
            return
        self.note.setText("")
        gap, fps = rep.gap_mm, rep.fps
        self.curve.setData(np.arange(gap.size + 1) / fps, gap)
        bad = rep.failures
        self.marks.setData([(e.frame + 0.5) / fps for e in bad], [e.gap_mm for e in bad])
        lo, hi = min(0.0, float(gap.min())), max(10.0, float(gap.max()))
        self.plot.setYRange(lo, hi * 1.08, padding=0)
        w = self._closure(gap.size)
        if w is None:
            self.sealed.setData(np.zeros(1), np.zeros(0))
        else:
            self.sealed.setData(np.arange(gap.size + 1) / fps, w * hi * 1.08)
        self.playhead.set_span(lo - 100.0, hi * 2 + 100.0)

    def _closure(self, n: int) -> np.ndarray | None:
        """(n,) the bilabial closure step's weights of the shown result (None: step off or
        another clip's)."""
        r = self.session.result
        w = None if r is None else getattr(r, "closure", None)
        return None if w is None or len(w) != n else np.asarray(w, np.float64)

    # -- per frame ---------------------------------------------------------------------------
    def move(self, frame: int) -> None:
        """Move both playheads to ``frame`` (frame / fps seconds, as the waveform's)."""
        t = int(frame) / self.session.fps
        self.strip_playhead.setValue(t)
        self.playhead.setValue(t)

    # -- hover and clicks --------------------------------------------------------------------
    def _event_of(self, phone):
        rep = self.lipsync.report
        return rep.event_of(phone) if rep is not None else None

    def _hover_strip(self, x: float, y: float) -> str | None:
        p = self.item.phone_at(x)
        if p is None:
            return None
        fps = self.session.fps
        n = self.session.n_frames
        a, b = int(np.floor(p.start_s * fps)), max(int(np.ceil(p.end_s * fps)) - 1, int(np.floor(p.start_s * fps)))
        text = (f"'{p.phone}'" + (f' of "{p.word}"' if p.word else "") +
                f"   {p.start_s:.3f}-{p.end_s:.3f} s (frames {a}-{min(b, max(n - 1, 0))})")
        e = self._event_of(p)
        if e is not None:
            text += f"   {e.kind}: {e.verdict()}"
        src = self.lipsync.phones
        return text + (f"   [{src.source}]" if src is not None else "")

    def _hover_gap(self, x: float, y: float) -> str | None:
        rep = self.lipsync.report
        if rep is None or not 0.0 <= x < rep.n_frames / rep.fps:
            return None
        f = int(x * rep.fps)
        text = f"{f / rep.fps:.3f} s   {frame_text(f, rep.n_frames)}   lip gap {rep.gap_mm[f]:.2f} mm"
        w = self._closure(rep.n_frames)
        if w is not None and w[f] > 0:
            text += f"   sealed by the closure step (weight {w[f]:.2f})"
        p = rep.phones.at((f + 0.5) / rep.fps)
        if p is not None and p.phone != "sil":
            text += f"   in '{p.phone}'" + (f' of "{p.word}"' if p.word else "")
        return text

    def _seek_phone(self, x: float) -> None:
        """A click on a phone seeks to its extreme frame (bilabial, open vowel) or its start."""
        p = self.item.phone_at(x)
        e = self._event_of(p)
        if e is not None:
            self.session.seek(e.frame)
        else:
            self.session.seek_time(max(0.0, x))


class LipSyncPanel(Panel):
    """The lip-sync check of the clip: the phone source, the four figures, and the table of
    failures (see the module docstring). ``actions``: the window's registry (the buttons are
    its ``lipsync.*`` actions)."""

    COLUMNS = ("time (s)", "frame", "word", "phone", "result", "gap (mm)", "target")

    def __init__(self, session: Session, lipsync: LipSync, actions: Any = None,
                 parent: QWidget | None = None) -> None:
        super().__init__(session, parent)
        self.lipsync = lipsync
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 2, 4, 2)
        self.source = QLabel("", self)
        self.source.setWordWrap(True)
        self.source.setStyleSheet("color: #444;")
        lay.addWidget(self.source)
        row = QHBoxLayout()
        for aid in ("lipsync.open_alignment", "lipsync.align_transcript", "lipsync.content_head"):
            if actions is not None and aid in actions:
                b = QToolButton(self)
                b.setDefaultAction(actions[aid])
                b.setFocusPolicy(Qt.FocusPolicy.NoFocus)
                row.addWidget(b)
        row.addStretch(1)
        self.show_all = QCheckBox("show all", self)
        self.show_all.setToolTip("list every bilabial and open vowel, not only the failures")
        self.show_all.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        self.show_all.toggled.connect(lambda _on: self._fill())
        row.addWidget(self.show_all)
        lay.addLayout(row)
        self.summary = QLabel("", self)
        self.summary.setTextFormat(Qt.TextFormat.RichText)
        self.summary.setWordWrap(True)
        lay.addWidget(self.summary)
        self.table = QTableWidget(0, len(self.COLUMNS), self)
        self.table.setHorizontalHeaderLabels(list(self.COLUMNS))
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.table.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        self.table.setMouseTracking(True)
        header = self.table.horizontalHeader()
        header.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        header.setSectionResizeMode(2, QHeaderView.ResizeMode.Stretch)     # the word gives way
        self.table.setTextElideMode(Qt.TextElideMode.ElideRight)
        self.table.cellClicked.connect(lambda r, _c: self.seek_row(r))
        self.table.cellEntered.connect(lambda r, _c: self._hover_row(r))
        self.table.setMinimumHeight(120)
        lay.addWidget(self.table, 1)
        install_help(self, "lipsync")
        self.rows: list[Any] = []              # the LipEvent of each table row
        self._unsub.extend([lipsync.subscribe("phones", lambda p: self._show_source()),
                            lipsync.subscribe("report", lambda r: self._fill())])
        self._show_source()
        self._fill()

    def _show_source(self) -> None:
        p = self.lipsync.phones
        if p is None:
            self.source.setText("phones: none yet (open a clip)")
            return
        words = p.n_words
        self.source.setText(f"phones from the {p.describe()}: {len(p.phones)} phones"
                            + (f", {words} words" if words else ", no words"))
        self.source.setToolTip(str(p.path) if p.path is not None else p.detail)

    def _fill(self) -> None:
        rep = self.lipsync.report
        self._show_source()
        if rep is None:
            self.summary.setText(html.escape(self.lipsync.problem) or (
                "no clip" if self.session.result is None else "checking..."))
            self.rows = []
            self.table.setRowCount(0)
            return
        lines = rep.summary_lines()
        n_bad = len(rep.failures)
        head = (f"<b style='color:{FAIL}'>{n_bad} failure{'s' if n_bad != 1 else ''}</b>" if n_bad
                else "<b style='color:#2b8a3e'>no failures</b>")
        self.summary.setText(head + "<br>" + "<br>".join(html.escape(line) for line in lines))
        self.rows = list(rep.events if self.show_all.isChecked() else rep.failures)
        self.table.setRowCount(len(self.rows))
        for r, e in enumerate(self.rows):
            cells = (f"{e.time_s:.3f}", str(e.frame), e.phone.word or "-", e.phone.phone, e.result,
                     f"{e.gap_mm:.2f}", ("\u2264 " if e.kind == "bilabial" else "\u2265 ") + f"{e.limit_mm:g}")
            for c, text in enumerate(cells):
                item = QTableWidgetItem(text)
                if c in (0, 1, 5, 6):
                    item.setTextAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
                if not e.ok:
                    item.setForeground(QBrush(QColor(FAIL)))
                item.setToolTip(f"{e.describe()}; click to go to frame {e.frame}")
                self.table.setItem(r, c, item)

    def seek_row(self, row: int) -> None:
        """Go to the extreme frame of the table's row ``row`` (the click on a row)."""
        if 0 <= row < len(self.rows):
            self.session.seek(self.rows[row].frame)

    def _hover_row(self, row: int) -> None:
        if 0 <= row < len(self.rows):
            e = self.rows[row]
            self.readout.emit(f"{frame_text(e.frame, self.session.n_frames)} ({e.time_s:.3f} s)   {e.describe()}")
