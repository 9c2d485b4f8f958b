"""The waveform panel: the clip's waveform (a min/max envelope, amplitude in [-1, 1]) or its
log-mel spectrogram ((80 bands, F frames at 100 Hz), dB), on a time axis in seconds, with the
playhead, the loop range and the overview strip of the whole clip; with a lip-sync model the
phone strip and the lip-gap curve (mm) run under it (:class:`memorytalker_studio.lipsync.LipTrackRows`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QCheckBox, QHBoxLayout, QToolButton, QVBoxLayout, QWidget

from memorytalker.media.audio import SAMPLE_RATE, log_mel
from memorytalker.utils.timeline import frame_text
from memorytalker_studio.lipsync import LipTrackRows
from memorytalker_studio.panels.base import Panel, keyboard_reachable
from memorytalker_studio.plotkit import (
    HEAT_CMAP,
    MIN_PLOT_HEIGHT,
    MIN_VIEW_HEIGHT,
    PLAYHEAD_PEN,
    click_to_seek,
    colormap,
    hover,
    plain_plot,
)
from memorytalker_studio.time_axis import OverviewStrip, Playhead, TimeNavigator

if TYPE_CHECKING:
    from memorytalker.studio.lipsync import LipSync
    from memorytalker.studio.session import Session

ENVELOPE_BINS_PER_S = 400
"""Bins per second of the waveform's min/max envelope (fine enough for a zoomed-in window)."""


class WaveformPanel(Panel):
    """The clip's waveform (min/max envelope) or log-mel spectrogram, with the playhead and
    the loop range, over the :class:`~memorytalker_studio.time_axis.OverviewStrip` of the whole clip; click
    to seek; wheel to zoom, drag to pan (its ``navigator``, shared with the other time
    panels; "follow" pages with the playhead). With ``lipsync`` (a
    :class:`memorytalker.studio.lipsync.LipSync`) the phone strip and the lip-gap curve
    (:class:`memorytalker_studio.lipsync.LipTrackRows`, ``tracks``) run under the waveform on its time axis."""

    session: Session

    def __init__(self, session: Session, parent: QWidget | None = None, *,
                 navigator: TimeNavigator | None = None, lipsync: LipSync | None = None) -> None:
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
        self.plot = plain_plot(self.widget.addPlot(row=0, col=0))
        self.plot.setLabel("bottom", "time", units="s")
        self.plot.setLabel("left", "amplitude")
        self.curve = pg.PlotDataItem(pen=pg.mkPen("#3b6ea5"))
        self.curve.setClipToView(True)
        self.curve.setDownsampling(auto=True, method="peak")
        self.plot.addItem(self.curve)
        self.mel = pg.ImageItem()
        mel_cmap = colormap("magma") if self._has("magma") else colormap(HEAT_CMAP)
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
        click_to_seek(self.plot, lambda x: session.seek_time(max(0.0, x)))
        hover(self.plot, self._hover_text, self.readout.emit)
        self._mel_cache: tuple[int, np.ndarray] | None = None
        self._ylim = (-1.0, 1.0)
        self.tracks: LipTrackRows | None = None
        if lipsync is not None:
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

    def _on_loop(self, state: tuple[bool, int, int]) -> None:
        loop, lo, hi = state
        self.region.setVisible(bool(loop) and self.session.n_frames > 0)
        fps = self.session.fps
        self.region.setRegion((lo / fps, (hi + 1) / fps))
