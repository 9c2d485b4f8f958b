"""Streaming inference: audio chunks in, mesh frames out, with bounded look-back.

Offline, :class:`~memorytalker.model.inference.Engine` sees the whole clip at once: the
content backbone attends over all of it, the style encoder pools over all of it and the
decoder's self-attention spans every frame. A live stream cannot wait for the end, so
:class:`StreamingEngine` makes frame ``g`` (at ``g / fps`` s of the stream) from

* the **backbone window**: the last ``lookback_s`` seconds of audio up to
  ``lookahead_frames`` frames (plus ``margin_s`` of receptive field) after frame ``g``,
  encoded by :meth:`ContentBackbone.stream_window` as a short clip of its own;
* the **decoder window**: the content features of the previous ``decoder_frames`` frames
  (each kept as it was when that frame was shown), frame ``g``'s and the
  ``lookahead_frames`` after it (from the current backbone window); the periodic positional
  code keeps counting from the stream's first frame;
* the **style window**: style features re-estimated every ``style_every`` frames over the
  last ``style_window_s`` seconds (or pinned with :meth:`StreamingEngine.pin_style`).

Every window is fixed by the frame index and the config, never by how the audio was cut
into chunks, so a stream's frames do not depend on the chunk size (unless
``catch_up_frames`` > 1 lets a stream that fell behind make several frames from one window). Audio before the first
sample is ``preroll_s`` of silence, so the first frames are not at the start of a
backbone window (offline, frame 0 sits at position 0 of the backbone, where the default
model opens the mouth: the start-of-clip artefact).

Time base: mesh frame ``g`` sits at backbone position ``g * rate / fps`` (50/30 for the
default), the physical time. Offline, :func:`~memorytalker.backbones.to_frames` stretches
the last frame of a clip onto the last backbone frame (``align_corners``), 0.67 backbone
frames (13 ms) later than that; for the default model, which moves up to 9 mm per frame,
this alone gives a few mm of deviation from offline at fast lip motion
(``tests/test_streaming.py`` and ``bench/live.py`` state both figures).

Look-ahead against deviation (default checkpoint, vertices vs ``Engine.infer``, max / lip
mean in mm, ``sample.wav`` | ``sample_quiet.wav``; the wait is what a frame waits for after
its own instant): 0 frames + 20 ms (waits 20 ms): 7.9 / 1.31 | 9.4 / 1.44; 1 + 20 ms
(60 ms, the default): 8.1 / 1.07 | 9.1 / 1.23; 2 + 20 ms (100 ms): 7.9 / 0.93 | 9.5 / 1.11;
3 + 20 ms (120 ms): 8.0 / 0.82 | 8.4 / 1.02; 6 + 20 ms (220 ms): 6.3 / 0.66 | 7.7 / 0.80.
The look-back (1 to 3 s) and the decoder window (30 to 150 frames) move the lip mean by
about 0.1 mm or less: the backbone's missing future is what costs.

Memory is bounded: ``lookback_s`` and ``style_window_s`` of audio, ``decoder_frames``
frames of content features; compute per frame is one backbone pass over the look-back
window and one decoder pass over the decoder window.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from memorytalker.backbones import resample_at
from memorytalker.errors import AudioError, MemoryTalkerError
from memorytalker.media.audio import SAMPLE_RATE, n_frames_for
from memorytalker.model.frontend import require_compact, stream_window_hidden, style_mel
from memorytalker.model.inference import Engine, InferenceResult, Overrides, _ro

if TYPE_CHECKING:
    from memorytalker.model.memorytalker import StyleOutput

# torch is imported where the stream starts: StreamConfig is read at the top by the studio.

log = logging.getLogger(__name__)

__all__ = ["StreamConfig", "LiveFrame", "StreamingEngine", "stream_wav", "result_from_frames"]


@dataclass(frozen=True)
class StreamConfig:
    """Windows of a live stream (seconds of audio, mesh frames).

    lookback_s: backbone look-back window (audio before the newest frame).
    lookahead_frames: future mesh frames the backbone and the decoder see; each adds one
        frame period (33 ms at 30 fps) of latency.
    margin_s: audio after the last look-ahead frame (the backbone's receptive field).
    decoder_frames: frames before the newest one in the decoder's self-attention.
    style_window_s: audio the style encoder pools over; style_every: frames between
        re-estimates.
    preroll_s: silence before the stream's first sample.
    catch_up_frames: at most this many frames that are ready at once (a stream that fell
        behind) are made from one backbone window, the newest one; 1: every frame from its
        own window, so the frames do not depend on how the audio arrived.
    drop_behind_s: None: every frame is made, however late. A number: when more than this
        many seconds of frames are ready at once (the audio came in faster than the frames
        were made: a loaded machine), the older ones are dropped (not made; their ranges in
        :attr:`StreamingEngine.dropped`) and the newest ``catch_up_frames`` are made, so a live
        stream stays in real time instead of falling ever further behind.
    """

    lookback_s: float = 1.5
    lookahead_frames: int = 1
    margin_s: float = 0.02
    decoder_frames: int = 150
    style_window_s: float = 4.0
    style_every: int = 10
    preroll_s: float = 0.5
    catch_up_frames: int = 1
    drop_behind_s: float | None = None

    def __post_init__(self) -> None:
        checks = {
            "lookback_s": 0.2 <= self.lookback_s <= 30.0,
            "lookahead_frames": 0 <= self.lookahead_frames <= 60,
            "margin_s": 0.0 <= self.margin_s <= 1.0,
            "decoder_frames": 0 <= self.decoder_frames <= 540,
            "style_window_s": 0.2 <= self.style_window_s <= 60.0,
            "style_every": self.style_every >= 1,
            "preroll_s": 0.0 <= self.preroll_s <= 10.0,
            "catch_up_frames": 1 <= self.catch_up_frames <= 60,
            "drop_behind_s": self.drop_behind_s is None or 0.0 < self.drop_behind_s <= 60.0,
        }
        for name, ok in checks.items():
            if not ok:
                raise MemoryTalkerError(f"stream setting {name}={getattr(self, name)!r} is out of range")

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class LiveFrame:
    """One streamed mesh frame and the internals of the pass that made it (numpy float32).

    index: frame number from the stream's first sample (time ``index / fps`` s).
    vertices (V, 3) metres; content_logits, key_address (n,); retrieved,
    generic_retrieved (c,); style_weights (n,) used, predicted_style_weights (n,),
    style_features (n,) f_s of the current style estimate; closure: the frame's bilabial
    closure weight (:mod:`memorytalker.model.closure`, the same step as offline; it reads
    the content head one frame ahead, which the default look-ahead has); audio_end: stream samples the
    frame waited for; compute_s: seconds spent making it (backbone + decoder + style; a
    pass that made several frames shares its time among them); timings: the pass's
    backbone / style / decode seconds, its frame count and ``cpu``, the CPU seconds of this
    thread per frame (what the work costs, whatever else the machine runs).
    """

    index: int
    vertices: np.ndarray
    content_logits: np.ndarray
    key_address: np.ndarray
    retrieved: np.ndarray
    generic_retrieved: np.ndarray
    style_features: np.ndarray
    predicted_style_weights: np.ndarray
    style_weights: np.ndarray
    predicted_style_scale: float
    style_scale: float
    overrides: Overrides
    audio_end: int
    compute_s: float
    timings: Mapping[str, float] = field(default_factory=dict)
    closure: float | None = None     # the bilabial closure weight of this frame (None: step off)


class StreamingEngine:
    """Frame-by-frame inference of an :class:`Engine` on a growing audio stream.

    ``push(samples)`` appends 16 kHz mono float32 audio and returns the frames it made
    ready; ``flush()`` ends the stream (the frames up to the offline frame count).
    ``overrides`` (and :meth:`pin_style`) may change between pushes from any thread; the
    next frame uses them. Not thread-safe otherwise: one thread pushes.
    """

    def __init__(self, engine: Engine, config: StreamConfig | None = None,
                 overrides: Overrides | None = None, *, template: np.ndarray | None = None) -> None:
        import torch

        require_compact(engine.config, "live streaming")
        self.engine = engine
        self.template = engine.template if template is None else engine.check_template(template)
        self._template = torch.tensor(np.asarray(self.template, dtype=np.float32),
                                      device=getattr(engine, "device", "cpu"))
        self.config = config or StreamConfig()
        self.overrides = overrides or Overrides()
        self._torch = torch
        cfg = engine.config
        self.fps = float(cfg.fps)
        self.k = int(cfg.frames_per_content)
        bb = engine.backbone
        self._backbone = bb
        self.hop = int(round(SAMPLE_RATE / bb.rate))           # samples per backbone frame
        c = self.config
        self._lookback = max(1, int(round(c.lookback_s * SAMPLE_RATE / self.hop))) * self.hop
        self._preroll = int(math.ceil(c.preroll_s * SAMPLE_RATE / self.hop)) * self.hop
        self._style_len = int(round(c.style_window_s * SAMPLE_RATE))
        self._keep = max(self._lookback, self._style_len) + 4 * self.hop
        self._pinned: StyleOutput | None = None
        self._lock = threading.Lock()
        self.reset()

    # -- state ------------------------------------------------------------------------------
    def reset(self) -> None:
        """Start a new stream (sample 0 = the next pushed sample)."""
        self._buf = np.zeros(self._preroll, np.float32)    # stream samples [buf_start, n_samples)
        self._buf_start = -self._preroll
        self.n_samples = 0
        self.next_frame = 0
        self._bb_state: dict[str, Any] = {}
        self._cache: list[Any] = []      # content hidden (k, d) of frames [cache_lo, next_frame)
        self._cache_lo = 0
        self._style: StyleOutput | None = None
        self._style_frame = -10**9
        self._finished = False
        self._last_frame = 10**12       # known at flush: the clip's last frame
        self.dropped: list[tuple[int, int]] = []   # [start, end) frame ranges not made

    def pin_style(self, style: StyleOutput | None) -> None:
        """Use this StyleOutput (batch 1) instead of re-estimating (None: estimate again)."""
        self._pinned = style
        self._style_frame = -10**9

    @property
    def latency_s(self) -> float:
        """Algorithmic latency: audio after a frame's time that the frame waits for (s)."""
        return (self._window_end(0)) / SAMPLE_RATE

    def window_end(self, frame: int) -> int:
        """Stream sample (exclusive) up to which frame ``frame`` needs audio."""
        return self._window_end(frame)

    def _window_end(self, g: int) -> int:
        t = (g + self.config.lookahead_frames) / self.fps + self.config.margin_s
        return int(math.ceil(t * SAMPLE_RATE / self.hop - 1e-9)) * self.hop

    # -- input ------------------------------------------------------------------------------
    def push(self, samples: np.ndarray) -> list[LiveFrame]:
        """Append audio ((N,) float32 at 16 kHz) and return the frames now ready."""
        if self._finished:
            raise MemoryTalkerError("the stream has ended (flush was called); reset() starts a new one")
        x = np.asarray(samples, dtype=np.float32).reshape(-1)
        if x.size and not np.isfinite(x).all():
            raise AudioError("live audio contains NaN or infinite samples")
        self._buf = np.concatenate([self._buf, x])
        self.n_samples += x.size
        out: list[LiveFrame] = []
        while self._window_end(self.next_frame) <= self.n_samples:
            self._drop_late_frames()
            g1 = self.next_frame + 1                 # frames ready now: catch up in one pass
            while g1 - self.next_frame < self.config.catch_up_frames and \
                    self._window_end(g1) <= self.n_samples:
                g1 += 1
            out += self._steps(self.next_frame, g1, self._window_end(g1 - 1))
        self._trim()
        return out

    def ready_frames(self) -> int:
        """Frames whose audio is in but that are not made yet (0 when in real time)."""
        g = max(self.next_frame, int(math.floor(
            (self.n_samples / SAMPLE_RATE - self.config.margin_s) * self.fps)) - self.config.lookahead_frames)
        while g >= self.next_frame and self._window_end(g) > self.n_samples:
            g -= 1
        while self._window_end(g + 1) <= self.n_samples:
            g += 1
        return max(0, g + 1 - self.next_frame)

    @property
    def n_dropped(self) -> int:
        """Frames dropped so far (``config.drop_behind_s``)."""
        return sum(e - s for s, e in self.dropped)

    def _drop_late_frames(self) -> None:
        """``config.drop_behind_s``: skip to the newest ``catch_up_frames`` ready frames when
        more than that many seconds of frames are ready. The decoder's past-frame cache starts
        again after the gap (as at the stream's start); the style estimate goes on."""
        limit = self.config.drop_behind_s
        if limit is None:
            return
        ready = self.ready_frames()
        if ready / self.fps <= limit:
            return
        start, end = self.next_frame, self.next_frame + ready - self.config.catch_up_frames
        if end <= start:
            return
        if self.dropped and self.dropped[-1][1] == start:
            self.dropped[-1] = (self.dropped[-1][0], end)
        else:
            self.dropped.append((start, end))
        self.next_frame = end
        self._cache = []
        self._cache_lo = end
        log.debug("stream behind by %d frames: dropped frames %d-%d", ready, start, end - 1)

    def flush(self) -> list[LiveFrame]:
        """End of input: the remaining frames up to ``n_frames_for(n_samples)``, each from
        the audio there is (as offline inference of the same samples counts them)."""
        out = []
        if self.n_samples > 0:
            total = n_frames_for(self.n_samples, self.fps)
            self._last_frame = total - 1
            while self.next_frame < total:
                end = min(self._window_end(self.next_frame), self.n_samples)
                out += self._steps(self.next_frame, self.next_frame + 1, end)
        self._finished = True
        return out

    def _trim(self) -> None:
        drop = (self.n_samples - self._keep) - self._buf_start
        if drop > 0:
            self._buf = self._buf[drop:]
            self._buf_start += drop

    def _audio(self, start: int, end: int) -> np.ndarray:
        """Stream samples [start, end) (zeros before the preroll)."""
        a, b = start - self._buf_start, end - self._buf_start
        if a >= 0:
            return self._buf[a:b]
        return np.concatenate([np.zeros(-a, np.float32), self._buf[:max(0, b)]])

    # -- one frame --------------------------------------------------------------------------
    def _estimate_style(self, end: int) -> StyleOutput:
        start = max(0, end - self._style_len)
        wav = self._audio(start, end) if end > start else np.zeros(self.hop, np.float32)
        return self.engine.style_of(style_mel(self.engine.config, wav))

    def _steps(self, g0: int, g1: int, end: int) -> list[LiveFrame]:
        """Frames g0 .. g1 - 1 from one backbone window ending at stream sample ``end``."""
        torch = self._torch

        t0 = time.perf_counter()
        cpu0 = time.thread_time()
        model, c, k = self.engine.model, self.config, self.k
        overrides = self.overrides
        n = g1 - g0
        with torch.inference_mode():
            start = max(end - self._lookback, -self._preroll)
            start -= start % self.hop
            hidden50 = stream_window_hidden(self.engine.config, self._backbone, self._audio(start, end),
                                            self._bb_state)
            t1 = time.perf_counter()
            # decoder window [first, g1 - 1 + lookahead]: frames before the cache (the
            # preroll, at the start) and g0.. from this backbone window, the cached past
            # frames between
            lo = g0 - c.decoder_frames
            c_lo = max(lo, self._cache_lo) if self._cache else g0
            n_cached = g0 - c_lo
            pre_lo = min(c_lo, max(lo, math.ceil(start / SAMPLE_RATE * self.fps - 1e-9)))
            hi = min(g1 - 1 + c.lookahead_frames, self._last_frame)
            cf = np.concatenate([np.arange(pre_lo * k, c_lo * k), np.arange(g0 * k, (hi + 1) * k)])
            pos = (cf / (self.fps * k) * SAMPLE_RATE - start) / self.hop
            fresh = resample_at(hidden50, pos)                  # (m, d)
            n_pre = (c_lo - pre_lo) * k
            parts = [fresh[:n_pre]]
            if n_cached:
                parts.append(torch.cat(self._cache[len(self._cache) - n_cached:], 0))
            parts.append(fresh[n_pre:])
            hidden = torch.cat(parts, 0)
            first = pre_lo
            r0 = g0 - first
            if self._pinned is not None:
                style = self._pinned
            elif self._style is None or g0 - self._style_frame >= c.style_every:
                self._style = self._estimate_style(max(0, end))
                self._style_frame = g0
                style = self._style
            else:
                style = self._style
            t2 = time.perf_counter()
            content = self.engine.content_of(hidden)
            predicted = model.style_weights(style)[0]
            pred_scale = float(style.scale[0])
            weights, scale = self.engine.style_weights(style, overrides)
            out = model.decode(content, None if overrides.generic else weights.unsqueeze(0),
                               first_frame=first, rows=slice(r0, r0 + n))
            frame_content = model.mesh_rate(content)
            keys = frame_content.key_address[0, r0:r0 + n]
            closure = self.engine.closure(overrides.closure)
            seal = None
            assert out.offsets is not None    # decode's head (the default) makes them
            offsets = out.offsets[0]
            if closure is not None:
                seal = closure.weights(content)[r0:r0 + n]
                offsets = torch.from_numpy(closure.apply(offsets.cpu().numpy(), seal, self.template)).to(offsets.device)
            vertices = self._template[None] + offsets
            generic = keys @ model.memory.memory
            # keep the new frames' content features as they are now (they are shown with them)
            for j in range(n):
                self._cache.append(fresh[n_pre + j * k:n_pre + (j + 1) * k].clone())
            del self._cache[:max(0, len(self._cache) - c.decoder_frames)]
            self._cache_lo = g1 - len(self._cache)
            t3 = time.perf_counter()
        self.next_frame = g1
        shared: dict[str, Any] = dict(style_features=_ro(style.features[0], copy=True),
                      predicted_style_weights=_ro(predicted, copy=True),
                      style_weights=_ro(weights, copy=True), predicted_style_scale=pred_scale,
                      style_scale=float(scale), overrides=overrides, audio_end=int(end),
                      compute_s=(t3 - t0) / n,
                      timings={"backbone": t1 - t0, "style": t2 - t1, "decode": t3 - t2, "frames": n,
                               "cpu": (time.thread_time() - cpu0) / n})
        return [LiveFrame(index=g0 + j, vertices=_ro(vertices[j]),
                          content_logits=_ro(frame_content.logits[0, r0 + j], copy=True),
                          key_address=_ro(keys[j], copy=True),
                          retrieved=_ro(out.retrieved[0, r0 + j], copy=True),
                          generic_retrieved=_ro(generic[j], copy=True),
                          closure=None if seal is None else float(seal[j]), **shared)
                for j in range(n)]


def stream_wav(engine: Engine, wav: np.ndarray, config: StreamConfig | None = None, *,
               block: int = 320, overrides: Overrides | None = None, style: StyleOutput | None = None
               ) -> list[LiveFrame]:
    """Feed a whole (N,) 16 kHz waveform through a StreamingEngine in blocks of ``block``
    samples (as fast as possible) and flush: the frames a live stream of it would show.
    ``style`` pins a StyleOutput (e.g. the offline clip's, to compare like with like)."""
    stream = StreamingEngine(engine, config, overrides)
    if style is not None:
        stream.pin_style(style)
    frames: list[LiveFrame] = []
    for i in range(0, len(wav), max(1, int(block))):
        frames += stream.push(wav[i:i + block])
    return frames + stream.flush()


def result_from_frames(frames: Iterable[LiveFrame], engine: Engine, *, template: np.ndarray | None = None,
                       timings: Mapping[str, float] | None = None) -> InferenceResult:
    """An InferenceResult of a streamed take, so it replays, compares and exports like a clip.

    Per-frame arrays are stacked; the per-clip style fields are those of the last frame (the
    stream re-estimates them as it goes; a take's per-frame weights are its frames').
    """
    frames = list(frames)
    if not frames:
        raise MemoryTalkerError("the live take has no frames yet")
    last = frames[-1]
    memory = engine.model.memory.memory.detach().cpu().numpy()
    weights = np.asarray(last.style_weights, dtype=np.float32)

    def stack(name: str) -> np.ndarray:
        return _ro(np.stack([getattr(f, name) for f in frames]))

    return InferenceResult(
        vertices=stack("vertices"), template=_ro(engine.template if template is None else template, copy=True),
        fps=float(engine.config.fps),
        content_logits=stack("content_logits"), key_address=stack("key_address"),
        style_features=_ro(last.style_features, copy=True),
        predicted_style_weights=_ro(last.predicted_style_weights, copy=True),
        style_weights=_ro(weights, copy=True), predicted_style_scale=float(last.predicted_style_scale),
        style_scale=float(last.style_scale), stylised_memory=_ro(memory * weights[:, None]),
        generic_memory=_ro(memory, copy=True), retrieved=stack("retrieved"),
        generic_retrieved=stack("generic_retrieved"), value_address=None, overrides=last.overrides,
        timings=MappingProxyType(dict(timings or {"live compute": float(np.median([f.compute_s for f in frames]))})),
        closure=None if any(f.closure is None for f in frames)
        else _ro(np.array([f.closure for f in frames], np.float32)))
