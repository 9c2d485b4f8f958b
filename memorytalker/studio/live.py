"""Live mode, Qt-free: an audio source feeds a StreamingEngine in a worker thread.

:class:`LiveRun` reads :class:`~memorytalker.media.audio_input.AudioBlock` s from an
:class:`~memorytalker.media.audio_input.AudioSource`, pushes them through a
:class:`~memorytalker.model.streaming.StreamingEngine` and hands every
:class:`~memorytalker.model.streaming.LiveFrame` to ``on_frame`` (in the worker thread: a
GUI marshals it to its own thread). It keeps a bounded history of recent frames for the
scrolling panels, measures latency, and records takes:

* **latency** of frame g: the time it was ready minus the time the sound at its instant
  (``g / fps`` s of the stream) was captured, from the blocks' capture times; it includes
  the block wait, the stream's look-ahead and the compute (:class:`LiveStats`). A viewer
  that reports when it showed a frame (:meth:`LiveRun.mark_shown`) adds the on-screen
  latency.
* **recording**: :meth:`LiveRun.start_recording` .. :meth:`LiveRun.stop_recording` keeps
  the audio and the frames in between as a :class:`LiveTake` (frames re-numbered from 0,
  the wav cut to the same span), which becomes a clip like any other
  (:meth:`LiveTake.result`).
* **under load** (a machine too busy to make frames in real time) the live config drops the
  frames that fell more than ``LIVE_CONFIG.drop_behind_s`` behind and makes the newest
  (:class:`~memorytalker.model.streaming.StreamConfig`), so the face stays in real time
  instead of drifting seconds behind; every block waiting is taken in at once. The run says
  so (:attr:`LiveStats.dropped`, :attr:`LiveRun.behind_s`); a take keeps every frame (a
  dropped one holds the frame shown before it, :attr:`LiveTake.dropped` counts them) and all
  of its audio, and the whole run's audio stays (:meth:`LiveRun.audio`, up to
  :data:`KEEP_RUN_S`): :meth:`LiveMode.stop` opens it as a clip, decoded offline.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import soundfile as sf

from memorytalker.errors import MemoryTalkerError
from memorytalker.media.audio import SAMPLE_RATE
from memorytalker.media.audio_input import AudioBlock, AudioSource
from memorytalker.media.export import ExportPlan, export_command, shell_join
from memorytalker.model.decode_options import DecodeOptions
from memorytalker.model.inference import Engine, InferenceResult, Overrides
from memorytalker.model.streaming import LiveFrame, StreamConfig, StreamingEngine, result_from_frames
from memorytalker.paths import takes_dir
from memorytalker.utils.device import limit_torch_threads
from memorytalker.utils.events import Observable
from memorytalker.utils.files import atomic_output

if TYPE_CHECKING:  # pragma: no cover
    from memorytalker.studio.session import Session

log = logging.getLogger(__name__)

__all__ = ["LiveMode", "LiveRun", "LiveStats", "LiveTake", "LIVE_CONFIG", "percentiles"]

#: The live run's windows: the defaults; a stream that fell behind (compute slower than
#: real time for a while) catches up with up to 8 frames per backbone pass, and one more than
#: 0.5 s behind drops the older frames (stays in real time).
LIVE_CONFIG = StreamConfig(catch_up_frames=8, drop_behind_s=0.5)
#: At most this many waiting blocks (20 ms each) go into one push (a stream that drops late
#: frames takes every waiting block: they would only wait).
MAX_BLOCKS_PER_PUSH = 25
#: Seconds of a live run's audio kept for :meth:`LiveRun.audio` (16 kHz float32: 3.8 MB a minute).
KEEP_RUN_S = 1800.0
#: A run this far behind (seconds of audio in, frames not made yet) says so.
BEHIND_S = 0.25


def percentiles(values: Iterable[float], qs: Sequence[int] = (50, 95, 100)) -> dict[str, float]:
    """{"p50": .., "p95": .., "max": ..} of ``values`` (NaN when empty)."""
    arr = np.asarray(list(values), dtype=np.float64)
    names = {100: "max"}
    if arr.size == 0:
        return {names.get(q, f"p{q}"): float("nan") for q in qs}
    return {names.get(q, f"p{q}"): float(np.percentile(arr, q)) for q in qs}


@dataclass
class LiveStats:
    """Per-frame figures of a live run (seconds), bounded to the last ``keep`` frames."""

    keep: int = 100_000
    latency: deque[float] = field(default_factory=deque)     # audio captured -> frame ready
    shown: deque[float] = field(default_factory=deque)       # audio captured -> frame on screen
    compute: deque[float] = field(default_factory=deque)     # StreamingEngine work per frame
    frames: int = 0
    dropped: int = 0                                  # frames not made (too late)
    max_behind_s: float = 0.0                         # the most it fell behind

    def add(self, latency: float | None, compute: float) -> None:
        self.frames += 1
        for q, v in ((self.latency, latency), (self.compute, compute)):
            if v is not None:
                q.append(v)
                if len(q) > self.keep:
                    q.popleft()

    def add_shown(self, latency: float) -> None:
        self.shown.append(latency)
        if len(self.shown) > self.keep:
            self.shown.popleft()

    def summary(self) -> dict[str, float | dict[str, float]]:
        return {"frames": self.frames, "dropped": self.dropped, "max_behind_s": self.max_behind_s,
                "latency_s": percentiles(self.latency), "shown_s": percentiles(self.shown),
                "compute_s": percentiles(self.compute)}


@dataclass
class LiveTake:
    """A recorded stretch of a live run: ``wav`` (N,) float32 16 kHz and its ``frames``
    (indices from 0, frame i at ``i / fps`` s of ``wav``); ``path``: the WAV file it was
    saved as (None: not saved); ``missing``: frames the stream had not computed when the
    take ended (0 for a whole take)."""

    wav: npt.NDArray[np.float32]
    frames: list[LiveFrame]
    fps: float
    config: StreamConfig
    path: Path | None = None
    missing: int = 0
    dropped: int = 0          # frames the stream dropped: each holds the frame before it

    @property
    def n_frames(self) -> int:
        return len(self.frames)

    def result(self, engine: Engine, template: npt.NDArray[np.float32] | None = None) -> InferenceResult:
        """The take as an InferenceResult (what was shown, frame by frame)."""
        return result_from_frames(self.frames, engine, template=template)


class LiveRun:
    """Source -> StreamingEngine in a worker thread (see the module docstring).

    Args:
        engine: a loaded :class:`~memorytalker.model.inference.Engine`.
        source: an AudioSource (not yet started; :meth:`start` starts it).
        config: stream windows; overrides: initial overrides (change with
            :meth:`set_overrides`).
        on_frame(frame): called for every frame, in the worker thread.
        on_end(reason): called once when the run ends (``None``: the source finished or
            :meth:`stop`; a message: the device or the stream failed).
        history: frames kept for the panels (:attr:`history`).
        threads: torch threads of the worker (None: torch's default); on 2 cores, 1 leaves
            the other core to the renderer.
    """

    def __init__(self, engine: Engine, source: AudioSource, config: StreamConfig | None = None,
                 overrides: Overrides | None = None, *,
                 on_frame: Callable[[LiveFrame], None] | None = None,
                 on_end: Callable[[str | None], None] | None = None,
                 history: int = 300, threads: int | None = None,
                 template: npt.NDArray[np.float32] | None = None) -> None:
        self.engine = engine
        self.source = source
        self.stream = StreamingEngine(engine, config or LIVE_CONFIG, overrides, template=template)
        self.config = self.stream.config
        self.fps = self.stream.fps
        self.on_frame = on_frame
        self.on_end = on_end
        keep = max(1, int(history))
        self.history: deque[LiveFrame] = deque(maxlen=keep)
        self.stats = LiveStats()
        # (start, end, t_end) of recent blocks
        self._blocks: deque[tuple[int, int, float]] = deque(maxlen=4096)
        # (start, samples): the last history's audio
        self._recent: deque[tuple[int, npt.NDArray[np.float32]]] = deque()
        self._keep_samples = int(round((keep + 8) * SAMPLE_RATE / self.fps))
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rec_audio: list[npt.NDArray[np.float32]] | None = None
        self._rec_frames: list[LiveFrame] = []
        self._rec_start = 0             # stream sample where the recording's audio starts
        self._rec_first = 0             # stream frame of the take's frame 0
        self._booked_end = 0            # stream sample where the audio taken in so far ends
        self._ready_at: dict[int, float] = {}
        self._run_audio: deque[npt.NDArray[np.float32]] = deque()   # every block's samples (KEEP_RUN_S of them)
        self._run_samples = 0
        self.behind_s = 0.0                     # audio in that no frame was made of yet (s)
        self.error: str | None = None
        self.threads = threads

    # -- control ----------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def overrides(self) -> Overrides:
        return self.stream.overrides

    def set_overrides(self, overrides: Overrides) -> None:
        """Overrides for the next frames (any thread)."""
        self.stream.overrides = overrides

    def start(self) -> None:
        """Start the source and the worker (AudioInputError if the source cannot start)."""
        if self.running:
            return
        self._stop.clear()
        self.source.start()
        self._thread = threading.Thread(target=self._work, name="live-stream", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the worker and the source (idempotent)."""
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
        self.source.stop()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the run to end (a finite source); True if it ended."""
        thread = self._thread
        if thread is None:
            return True
        thread.join(timeout)
        return not thread.is_alive()

    # -- recording --------------------------------------------------------------------------
    @property
    def recording(self) -> bool:
        return self._rec_audio is not None

    def start_recording(self) -> None:
        """Keep the audio and frames from the next frame on."""
        with self._lock:
            g = self.stream.next_frame
            self._rec_first = g
            self._rec_start = start = int(round(g * SAMPLE_RATE / self.fps))
            # the take's audio that already came in (frame g waits for look-ahead audio)
            self._rec_audio = [b[max(0, start - s):] for s, b in self._recent if s + b.size > start]
            self._rec_frames = []

    def stop_recording(self, timeout: float = 10.0) -> LiveTake:
        """End the recording: the take of all the audio captured until now (read by the
        worker or still waiting in the source; MemoryTalkerError if it has no frame). A stream
        behind (a loaded machine) has not computed the frames of the last audio yet: they
        are waited for, up to ``timeout``
        seconds (the worker goes on meanwhile); what is still missing then is cut off, with
        a warning, and counted in :attr:`LiveTake.missing`."""
        with self._lock:
            if self._rec_audio is None:
                raise MemoryTalkerError("not recording")
            end = max(self._booked_end, getattr(self.source, "captured", None) or 0)
        want = max(0, int(round((end - self._rec_start) * self.fps / SAMPLE_RATE)))
        deadline = time.monotonic() + max(0.0, float(timeout))
        while self.running and time.monotonic() < deadline:
            with self._lock:
                made = self._rec_frames[-1].index - self._rec_first + 1 if self._rec_frames else 0
                if made >= want:                  # dropped frames leave gaps: count to the last
                    break
            time.sleep(0.005)
        with self._lock:
            audio = np.concatenate(self._rec_audio) if self._rec_audio else np.zeros(0, np.float32)
            frames = [f for f in self._rec_frames if f.index - self._rec_first < want]
            self._rec_audio, self._rec_frames = None, []
        if not frames:
            raise MemoryTalkerError("the take is empty: record for at least one frame")
        # every frame from the first to the last made; a dropped one holds the one before it
        by_index = {f.index: f for f in frames}
        first, last = frames[0].index, frames[-1].index
        held, shown = 0, frames[0]
        full = []
        for g in range(first, last + 1):
            if g in by_index:
                shown = by_index[g]
            else:
                held += 1
            full.append(replace(shown, index=g - self._rec_first))
        n = len(full)
        missing = max(0, want - (last - self._rec_first + 1))
        if missing:
            log.warning("the take lost its last %d frames (%.2f s): the stream was %.1f s behind "
                        "the audio when it ended", missing, missing / self.fps, timeout)
        length = int(round(n * SAMPLE_RATE / self.fps))
        wav = np.zeros(length, np.float32)
        wav[:min(length, audio.size)] = audio[:length]
        return LiveTake(wav, full, self.fps, self.config, missing=missing, dropped=held)

    def audio(self) -> npt.NDArray[np.float32]:
        """The whole run's audio so far, (N,) float32 16 kHz from its first sample (the last
        :data:`KEEP_RUN_S` seconds of a longer run)."""
        with self._lock:
            blocks = list(self._run_audio)
        return np.concatenate(blocks) if blocks else np.zeros(0, np.float32)

    def recent_audio(self, start: int, end: int) -> npt.NDArray[np.float32]:
        """Stream samples [start, end) of the last ``history`` frames' span (zeros where
        none came in or they are no longer kept)."""
        out = np.zeros(max(0, end - start), np.float32)
        with self._lock:
            blocks = list(self._recent)
        for s0, b in blocks:
            a, z = max(start, s0), min(end, s0 + b.size)
            if a < z:
                out[a - start:z - start] = b[a - s0:z - s0]
        return out

    # -- viewer feedback --------------------------------------------------------------------
    def capture_time(self, sample: int) -> float | None:
        """``time.monotonic()`` at which stream sample ``sample`` was captured (None if
        that block is no longer known)."""
        with self._lock:
            for start, end, t_end in reversed(self._blocks):
                if start <= sample < end:
                    return t_end - (end - 1 - sample) / SAMPLE_RATE
        return None

    def mark_shown(self, index: int, t: float | None = None) -> None:
        """A viewer showed frame ``index`` at ``t`` (default now): on-screen latency."""
        t = time.monotonic() if t is None else t
        cap = self.capture_time(int(round(index * SAMPLE_RATE / self.fps)))
        if cap is not None:
            self.stats.add_shown(t - cap)

    # -- worker -----------------------------------------------------------------------------
    def _work(self) -> None:
        reason = None
        if self.threads:
            limit_torch_threads(int(self.threads))      # this thread's pool only
        try:
            while not self._stop.is_set():
                block = self.source.read(timeout=0.1)
                if block is None:
                    if self.source.finished:
                        reason = self.source.error
                        if reason is None:
                            self._emit(self.stream.flush())
                        break
                    continue
                blocks = [block]     # take every block already waiting (a stream behind)
                limit = MAX_BLOCKS_PER_PUSH if self.config.drop_behind_s is None else 1 << 30
                while len(blocks) < limit and (more := self.source.read(timeout=0)) is not None:
                    blocks.append(more)
                with self._lock:
                    for b in blocks:
                        self._take_in(b)
                samples = np.concatenate([b.samples for b in blocks])
                self._note_behind(samples.size)
                dropped = self.stream.n_dropped
                made = self.stream.push(samples)
                if self.stream.n_dropped > dropped:
                    self.stats.dropped = self.stream.n_dropped
                    log.info("live: %d frame(s) too late, dropped (%d in all)",
                             self.stream.n_dropped - dropped, self.stream.n_dropped)
                self._emit(made)
        except MemoryTalkerError as err:
            reason = str(err)
        except Exception as err:  # a bug or device failure: end the run, say why
            log.exception("live stream failed")
            reason = f"the live stream failed: {err}"
        finally:
            self.error = reason
            self.source.stop()
            if self.on_end is not None:
                self.on_end(reason)

    def _note_behind(self, incoming: int) -> None:
        """How far the frames lag the audio (s) as ``incoming`` more samples arrive: the audio
        in beyond what the next frame waits for (about one block when in real time)."""
        ahead = self.stream.n_samples + int(incoming) - self.stream.window_end(self.stream.next_frame)
        self.behind_s = max(0.0, ahead / SAMPLE_RATE)
        self.stats.max_behind_s = max(self.stats.max_behind_s, self.behind_s)

    def _take_in(self, block: AudioBlock) -> None:
        """Book a block (under the lock): its capture time, the recent audio, the run's audio,
        a recording."""
        self._run_audio.append(block.samples)
        self._run_samples += block.samples.size
        while self._run_samples > KEEP_RUN_S * SAMPLE_RATE and len(self._run_audio) > 1:
            self._run_samples -= self._run_audio.popleft().size
        self._blocks.append((block.start, block.end, block.t_end))
        self._booked_end = max(self._booked_end, block.end)
        self._recent.append((block.start, block.samples))
        while self._recent and self._recent[0][0] + self._recent[0][1].size < block.end - self._keep_samples:
            self._recent.popleft()
        if self._rec_audio is not None:
            self._rec_audio.append(block.samples[max(0, self._rec_start - block.start):])

    def _emit(self, frames: list[LiveFrame]) -> None:
        for f in frames:
            t = time.monotonic()
            cap = self.capture_time(int(round(f.index * SAMPLE_RATE / self.fps)))
            self.stats.add(None if cap is None else t - cap, f.compute_s)
            self.history.append(f)
            with self._lock:
                if self._rec_audio is not None and f.index >= self._rec_first:
                    self._rec_frames.append(f)
            if self.on_frame is not None:
                self.on_frame(f)


def take_command(path: Path, session: Session) -> str:
    """The ``memorytalker export`` command that decodes a saved take's audio offline with the
    session's checkpoint, template and overrides (the live frames came from the stream)."""
    engine = session.engine
    options = DecodeOptions(getattr(engine, "checkpoint_path", None), session.template_path,
                            session.overrides)
    return shell_join(export_command(ExportPlan(npz=Path(path).with_suffix(".npz")), path, options))


class LiveMode(Observable):
    """Live mode of a :class:`~memorytalker.studio.session.Session` (Qt-free).

    :meth:`start` runs a :class:`LiveRun` on the session's engine, template and overrides;
    the session's override commands reach the stream (``overrides`` events). :meth:`poll`
    (the GUI's timer, or a test loop, on the session's thread) takes the frames the worker
    made, emits ``frame`` with the newest and, at most every ``panel_interval_s``, shows the
    last ``window_s`` seconds in the session (:meth:`Session.show_window`), so every internals
    panel (waveform, key addresses, style, retrieved memory) scrolls with the stream.
    :meth:`stop_recording` opens the take as the session's clip (:meth:`Session.open_take`)
    and ends live mode: it then replays, compares and exports like any clip. :meth:`stop` (and
    the end of the source) opens the whole run's audio as the clip, decoded offline (only
    the last ``window_s`` were shown in the session while live).

    Events: ``running`` (bool), ``frame`` (the newest LiveFrame), ``recording`` (bool),
    ``take`` (the LiveTake), ``ended`` (None, or why the stream stopped).
    """

    EVENT_NAMES = ("running", "frame", "recording", "take", "ended")

    def __init__(self, session: Session, *, window_s: float = 5.0, panel_interval_s: float = 0.25) -> None:
        super().__init__()
        self.session = session
        self.window_frames = max(2, int(round(window_s * session.fps)))
        self.panel_interval_s = float(panel_interval_s)
        self.run: LiveRun | None = None
        self.takes = 0
        self.runs = 0
        self._new: deque[LiveFrame] = deque()
        self._ended: deque[str | None] = deque()
        self._last_panels = 0.0
        self._shown_index = -1
        self.window_start = 0            # stream frame of row 0 of the window the session shows
        self._unsub = session.subscribe("overrides", self._on_overrides)

    @property
    def running(self) -> bool:
        return self.run is not None

    @property
    def recording(self) -> bool:
        return self.run is not None and self.run.recording

    def start(self, source: AudioSource, config: StreamConfig | None = None, *, threads: int | None = 1) -> bool:
        """Start streaming from ``source`` (an AudioSource); False (and the session's
        ``error`` event) if there is no model or the source cannot start."""
        s = self.session
        if self.run is not None:
            self.stop(keep_audio=False)
        if s.engine is None:
            s.report(MemoryTalkerError("open a checkpoint before starting live mode"), "live mode")
            return False
        try:
            run = LiveRun(s.engine, source, config, s.overrides, on_frame=self._new.append,
                          on_end=self._ended.append, history=self.window_frames + 30,
                          threads=threads, template=s.template)
            run.start()
        except MemoryTalkerError as err:
            source.stop()
            s.report(err, "starting live mode")
            return False
        s.pause()
        self.run = run
        self._new.clear()
        self._ended.clear()
        self._shown_index = -1
        self.emit("running", True)
        s.emit("status", f"live: {getattr(source, 'name', 'audio input')} "
                         f"(latency {run.stream.latency_s * 1000:.0f} ms + compute)")
        return True

    def stop(self, keep_audio: bool = True) -> None:
        """End the stream; a recording is dropped. ``keep_audio``: the whole run's audio (not
        only the last window that was shown) becomes the session's clip "live run N", decoded
        offline; False: the session keeps its last window."""
        run, self.run = self.run, None
        if run is None:
            return
        run.stop()
        if run.recording:
            self.emit("recording", False)
        self.emit("running", False)
        wav = run.audio() if keep_audio else None
        if wav is not None and wav.size >= SAMPLE_RATE / run.fps:
            self.runs += 1
            self.session.load_wav(wav, f"live run {self.runs}")

    def close(self) -> None:
        self.stop(keep_audio=False)
        self._unsub()

    def start_recording(self) -> None:
        if self.run is None or self.run.recording:
            return
        self.run.start_recording()
        self.emit("recording", True)

    def stop_recording(self) -> LiveTake | None:
        """End the recording: the take becomes the session's clip and live mode stops."""
        run = self.run
        if run is None or not run.recording:
            return None
        try:
            take = run.stop_recording()
        except MemoryTalkerError as err:
            self.emit("recording", False)
            self.session.report(err, "recording")
            return None
        self.emit("recording", False)
        self.stop(keep_audio=False)
        self.takes += 1
        take.path = self._save_take(take)
        name = str(take.path) if take.path is not None else f"live take {self.takes}"
        self.session.open_take(take.wav, take.result(run.engine, self.session.template), name)
        self.emit("take", take)
        return take

    def _save_take(self, take: LiveTake) -> Path | None:
        """Write the take's audio as ``takes_dir()/take-DATE-TIME.wav`` (16 kHz PCM16; atomic)
        and log it with the command that decodes the same audio offline; None (and the
        session's ``error`` event) when it cannot be written."""
        folder = takes_dir()
        stamp = time.strftime("%Y%m%d-%H%M%S")
        path = folder / f"take-{stamp}.wav"
        k = 1
        while path.exists():
            k += 1
            path = folder / f"take-{stamp}-{k}.wav"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with atomic_output(path) as tmp:
                sf.write(str(tmp), np.clip(take.wav, -1.0, 1.0), SAMPLE_RATE, subtype="PCM_16", format="WAV")
        except (OSError, MemoryTalkerError) as err:
            self.session.report(MemoryTalkerError(f"the take could not be saved in {folder}: "
                                                  f"{getattr(err, 'strerror', None) or err}"), "recording")
            return None
        log.info("take saved as %s; the same audio decoded offline: %s", path, take_command(path, self.session))
        return path

    def toggle_recording(self) -> None:
        self.stop_recording() if self.recording else self.start_recording()

    def poll(self, now: float | None = None) -> int:
        """Take the worker's new frames (see the class docstring); returns how many came."""
        run = self.run
        n = 0
        newest = None
        while self._new:
            newest = self._new.popleft()
            n += 1
        if newest is not None:
            self.emit("frame", newest)
        if run is not None:
            now = time.monotonic() if now is None else now
            if newest is not None and now - self._last_panels >= self.panel_interval_s:
                self._last_panels = now
                self._show_window(run)
        while self._ended:
            reason = self._ended.popleft()
            if run is not None and run is self.run:
                if run.recording:       # the source ended during a take: keep what was recorded
                    self.stop_recording()
                else:
                    self.stop()
                if reason:
                    self.session.report(MemoryTalkerError(reason), "live mode")
                self.emit("ended", reason)
        return n

    def _show_window(self, run: LiveRun) -> None:
        frames = list(run.history)[-self.window_frames:]
        if not frames or frames[-1].index == self._shown_index:
            return
        self._shown_index = frames[-1].index
        first = self.window_start = frames[0].index
        a = int(round(first * SAMPLE_RATE / run.fps))
        b = int(round((frames[-1].index + 1) * SAMPLE_RATE / run.fps))
        result = result_from_frames(frames, run.engine, template=self.session.template)
        self.session.show_window(run.recent_audio(a, b), result, "live")

    def _on_overrides(self, overrides: Overrides) -> None:
        if self.run is not None:
            self.run.set_overrides(overrides)
