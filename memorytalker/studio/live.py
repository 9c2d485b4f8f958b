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
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from memorytalker.errors import MemoryTalkerError
from memorytalker.media.audio import SAMPLE_RATE
from memorytalker.model.inference import Overrides
from memorytalker.model.streaming import LiveFrame, StreamConfig, StreamingEngine, result_from_frames

log = logging.getLogger(__name__)

__all__ = ["LiveRun", "LiveStats", "LiveTake", "percentiles"]


def percentiles(values, qs=(50, 95, 100)) -> dict[str, float]:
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
    latency: deque = field(default_factory=deque)     # audio captured -> frame ready
    shown: deque = field(default_factory=deque)       # audio captured -> frame on screen
    compute: deque = field(default_factory=deque)     # StreamingEngine work per frame
    frames: int = 0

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

    def summary(self) -> dict:
        return {"frames": self.frames, "latency_s": percentiles(self.latency),
                "shown_s": percentiles(self.shown), "compute_s": percentiles(self.compute)}


@dataclass
class LiveTake:
    """A recorded stretch of a live run: ``wav`` (N,) float32 16 kHz and its ``frames``
    (indices from 0, frame i at ``i / fps`` s of ``wav``)."""

    wav: np.ndarray
    frames: list[LiveFrame]
    fps: float
    config: StreamConfig

    @property
    def n_frames(self) -> int:
        return len(self.frames)

    def result(self, engine, template: np.ndarray | None = None):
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

    def __init__(self, engine, source, config: StreamConfig | None = None,
                 overrides: Overrides | None = None, *,
                 on_frame: Callable[[LiveFrame], None] | None = None,
                 on_end: Callable[[str | None], None] | None = None,
                 history: int = 300, threads: int | None = None) -> None:
        self.engine = engine
        self.source = source
        self.stream = StreamingEngine(engine, config, overrides)
        self.config = self.stream.config
        self.fps = self.stream.fps
        self.on_frame = on_frame
        self.on_end = on_end
        self.history: deque[LiveFrame] = deque(maxlen=max(1, int(history)))
        self.stats = LiveStats()
        self._blocks: deque = deque(maxlen=4096)   # (start, end, t_end) of recent blocks
        self._recent: deque = deque(maxlen=64)     # (start, samples) of the last blocks
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rec_audio: list[np.ndarray] | None = None
        self._rec_frames: list[LiveFrame] = []
        self._rec_start = 0             # stream sample where the recording's audio starts
        self._rec_first = 0             # stream frame of the take's frame 0
        self._ready_at: dict[int, float] = {}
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

    def stop_recording(self) -> LiveTake:
        """End the recording: the take (MemoryTalkerError if it has no frame yet)."""
        with self._lock:
            if self._rec_audio is None:
                raise MemoryTalkerError("not recording")
            audio = np.concatenate(self._rec_audio) if self._rec_audio else np.zeros(0, np.float32)
            frames = self._rec_frames
            self._rec_audio, self._rec_frames = None, []
        if not frames:
            raise MemoryTalkerError("the take is empty: record for at least one frame")
        n = len(frames)
        length = int(round(n * SAMPLE_RATE / self.fps))
        wav = np.zeros(length, np.float32)
        wav[:min(length, audio.size)] = audio[:length]
        from dataclasses import replace

        frames = [replace(f, index=f.index - self._rec_first) for f in frames]
        return LiveTake(wav, frames, self.fps, self.config)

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
            import torch

            torch.set_num_threads(int(self.threads))      # this thread's pool only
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
                with self._lock:
                    self._blocks.append((block.start, block.end, block.t_end))
                    self._recent.append((block.start, block.samples))
                    if self._rec_audio is not None:
                        self._rec_audio.append(block.samples[max(0, self._rec_start - block.start):])
                self._emit(self.stream.push(block.samples))
        except MemoryTalkerError as err:
            reason = str(err)
        except Exception as err:  # noqa: BLE001 - a bug or device failure: end the run, say why
            log.exception("live stream failed")
            reason = f"the live stream failed: {err}"
        finally:
            self.error = reason
            self.source.stop()
            if self.on_end is not None:
                self.on_end(reason)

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
