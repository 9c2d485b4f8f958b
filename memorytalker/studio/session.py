"""The Qt-free session model of MemoryTalker Studio.

A :class:`Session` holds everything the debugger shows: the :class:`~memorytalker.model.inference.Engine`,
the audio clip (``wav`` (N,) float32 at 16 kHz), the cached
:class:`~memorytalker.model.inference.ClipFeatures`, the :class:`~memorytalker.model.inference.Overrides`, the
current :class:`~memorytalker.model.inference.InferenceResult`, and the transport state (playhead frame,
playing, loop and loop range, silent-stepping speed, A/V offset). Every user command is one method
of it; widgets observe it through :meth:`Session.subscribe`.

Heavy work (loading audio, a checkpoint, ``Engine.encode``/``decode``) goes through a *runner*
(:class:`SyncRunner` in plain tests and scripts; the GUI passes a Qt thread-pool runner that
delivers the callbacks on the GUI thread), so this module never imports Qt. Stale work is
dropped: a new clip or checkpoint bumps a generation counter, and override changes are coalesced
so at most one decode runs and only the latest requested overrides are applied.

Time comes from a :class:`Clock`: :class:`AudioClock` plays the clip through PortAudio
(``sounddevice``) and the audio device's time drives the playhead; :class:`TimerClock` is a silent
``time.monotonic`` clock used when no audio device exists, and for speeds other than 1x (audio is
always played at 1x; other speeds are silent stepping). The GUI calls :meth:`Session.tick` from a
timer; tests call it directly.

Events (``subscribe(name, callback)``; callbacks get the listed argument):

============  ===========================================================================
``engine``    the Engine (a checkpoint was loaded)
``template``  the template path (or None)
``audio``     the audio path
``result``    the new InferenceResult
``frame``     the playhead frame (int)
``playing``   bool
``loop``      (loop: bool, loop_in: int, loop_out: int)
``speed``     float
``offset``    A/V offset in ms (float)
``mode``      True for "every frame" playback, False for real time
``overrides`` the new Overrides
``busy``      (busy: bool, label: str)
``error``     the user-facing message (str); nothing loaded before is lost
``status``    a short status-bar message (str), e.g. warnings
============  ===========================================================================
"""

from __future__ import annotations

import logging
import math
import threading
import time
import traceback
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np

from memorytalker.utils.events import Observable
from memorytalker.errors import MemoryTalkerError, TemplateError

log = logging.getLogger(__name__)

__all__ = ["Session", "Runner", "SyncRunner", "ThreadRunner", "Clock", "TimerClock", "AudioClock",
           "make_clock", "EVENTS", "load_template"]

EVENTS = ("engine", "template", "audio", "result", "frame", "playing", "loop", "speed", "offset",
          "mode", "overrides", "busy", "error", "status")

SPEEDS = (0.1, 0.25, 0.5, 1.0, 2.0)


# -- runners -------------------------------------------------------------------------------------
class Runner(Protocol):
    """Runs ``fn()`` somewhere and calls ``on_done(value)`` or ``on_error(exc)`` on the
    thread that owns the session (the GUI thread)."""

    def submit(self, fn: Callable[[], Any], on_done: Callable[[Any], None],
               on_error: Callable[[BaseException], None], label: str = "") -> None: ...


class SyncRunner:
    """Runs the job immediately in the caller's thread (tests, scripts, benchmarks)."""

    def submit(self, fn: Callable[[], Any], on_done: Callable[[Any], None],
               on_error: Callable[[BaseException], None], label: str = "") -> None:
        try:
            value = fn()
        except BaseException as err:  # noqa: BLE001 - routed to the session's error handler
            on_error(err)
            return
        on_done(value)


class ThreadRunner:
    """Runs jobs in daemon threads and hands the callbacks to ``deliver`` (default: call them
    in the worker thread). A GUI toolkit passes its "call on the main thread" as ``deliver``."""

    def __init__(self, deliver: Callable[[Callable[[], None]], None] | None = None) -> None:
        self._deliver = deliver or (lambda f: f())

    def submit(self, fn: Callable[[], Any], on_done: Callable[[Any], None],
               on_error: Callable[[BaseException], None], label: str = "") -> None:
        def work() -> None:
            try:
                value = fn()
            except BaseException as err:  # noqa: BLE001
                self._deliver(lambda e=err: on_error(e))
                return
            self._deliver(lambda: on_done(value))

        threading.Thread(target=work, name=f"session-{label or 'job'}", daemon=True).start()


# -- clocks --------------------------------------------------------------------------------------
class Clock:
    """Playback time source. ``start(wav, sr, at_s, speed)`` begins at ``at_s`` seconds of the
    clip; ``position()`` is the current clip time in seconds; ``stop()`` halts it."""

    name = "clock"
    audible = False

    def start(self, wav: np.ndarray | None, sr: int, at_s: float, speed: float = 1.0) -> None:
        raise NotImplementedError

    def stop(self) -> None:
        raise NotImplementedError

    def position(self) -> float:
        raise NotImplementedError

    def close(self) -> None:
        self.stop()


class TimerClock(Clock):
    """Silent clock from ``time.monotonic`` (or the given ``now``), scaled by ``speed``."""

    name = "silent timer"

    def __init__(self, now: Callable[[], float] = time.monotonic) -> None:
        self._now = now
        self._t0 = 0.0
        self._at = 0.0
        self._speed = 1.0
        self._running = False

    def start(self, wav: np.ndarray | None, sr: int, at_s: float, speed: float = 1.0) -> None:
        self._t0 = self._now()
        self._at = float(at_s)
        self._speed = float(speed)
        self._running = True

    def stop(self) -> None:
        if self._running:
            self._at = self.position()
        self._running = False

    def position(self) -> float:
        if not self._running:
            return self._at
        return self._at + (self._now() - self._t0) * self._speed


class AudioClock(Clock):
    """Plays the clip through a ``sounddevice.OutputStream``; the device's time drives the clock.

    The stream callback records which sample went to the device at which DAC time; the
    position is that sample plus the stream time elapsed since (seconds of clip time), so the
    face follows what is heard. Raises ``OSError`` (no PortAudio) or ``sounddevice.PortAudioError``
    (no device) from ``__init__``/``start``; the session then falls back to :class:`TimerClock`.
    """

    name = "audio device"
    audible = True
    MAX_DRIFT_S = 0.5   # beyond this the device time is not trusted (e.g. an unpaced null sink)

    def __init__(self) -> None:
        import sounddevice as sd  # OSError when PortAudio is missing

        self._sd = sd
        dev = sd.query_devices(kind="output")  # PortAudioError / ValueError without a device
        if not dev:
            raise OSError("no audio output device")
        self.device_name = str(dev.get("name", "default")) if isinstance(dev, dict) else "default"
        self._stream = None
        self._wav: np.ndarray | None = None
        self._sr = 16000
        self._next = 0              # next sample to hand to the device
        self._mark = (0, 0.0)       # (sample index, DAC time) of the last buffer start
        self._lock = threading.Lock()
        self._at = 0.0
        self._fallback_t0 = 0.0
        self._warned = False

    def _callback(self, outdata, frames, time_info, status) -> None:  # audio thread
        wav = self._wav
        start = self._next
        chunk = wav[start:start + frames] if wav is not None else np.zeros(0, np.float32)
        outdata[:len(chunk), 0] = chunk
        outdata[len(chunk):, 0] = 0.0
        self._next = start + frames
        dac = float(getattr(time_info, "outputBufferDacTime", 0.0) or 0.0)
        with self._lock:
            self._mark = (start, dac)

    def start(self, wav: np.ndarray | None, sr: int, at_s: float, speed: float = 1.0) -> None:
        self.stop()
        sd = self._sd
        self._wav = np.ascontiguousarray(wav if wav is not None else np.zeros(1, np.float32),
                                         dtype=np.float32)
        self._sr = int(sr)
        self._next = max(0, int(round(at_s * sr)))
        self._at = float(at_s)
        self._mark = (self._next, 0.0)
        self._fallback_t0 = time.monotonic()
        stream = sd.OutputStream(samplerate=sr, channels=1, dtype="float32", callback=self._callback)
        stream.start()
        self._stream = stream

    def stop(self) -> None:
        stream, self._stream = self._stream, None
        if stream is not None:
            self._at = self.position_of(stream)
            try:
                stream.stop()
                stream.close()
            except Exception:  # noqa: BLE001 - device vanished; the clock is stopped anyway
                log.debug("closing the audio stream failed", exc_info=True)

    def position_of(self, stream) -> float:
        with self._lock:
            sample, dac = self._mark
        try:
            now = float(stream.time)
        except Exception:  # noqa: BLE001
            now = 0.0
        wall = self._at + (time.monotonic() - self._fallback_t0)
        if dac <= 0.0 or now <= 0.0:  # host API gives no timing: estimate from the wall clock
            return wall
        dev = max(0.0, sample / self._sr + max(0.0, now - dac))
        if abs(dev - wall) > self.MAX_DRIFT_S:  # a device that is not paced in real time
            if not self._warned:
                self._warned = True
                log.warning("audio device %s is not paced in real time (%.1f s off); the "
                            "playhead follows the wall clock", self.device_name, dev - wall)
            return wall
        return dev

    def position(self) -> float:
        stream = self._stream
        if stream is None:
            return self._at
        return self.position_of(stream)


def make_clock() -> tuple[Clock, str | None]:
    """An :class:`AudioClock` when PortAudio and an output device exist, else a
    :class:`TimerClock`; the second value is a status message explaining a fallback."""
    try:
        return AudioClock(), None
    except Exception as err:  # OSError, PortAudioError, ValueError: no library or no device
        return TimerClock(), f"no audio device ({err}); playback is silent"


# -- templates -----------------------------------------------------------------------------------
def load_template(path: str | Path) -> np.ndarray:
    """Read a neutral template (V, 3) float32 from .npy/.obj/.ply (via ``memorytalker.media.face``).

    Raises TemplateError for missing or unreadable files.
    """
    p = Path(path)
    if not p.exists():
        raise TemplateError(f"{p}: no such file")
    try:
        from memorytalker.media.face import load_template_file
    except ImportError:  # pragma: no cover - face.py is part of the core
        load_template_file = None
    if load_template_file is not None:
        return np.asarray(load_template_file(p), dtype=np.float32)
    try:
        arr = np.load(p, allow_pickle=False)
    except Exception as err:
        raise TemplateError(f"{p}: not a readable template ({err})") from err
    return np.asarray(arr, dtype=np.float32).reshape(-1, 3)


# -- the session ---------------------------------------------------------------------------------
class Session(Observable):
    """The state and commands of one debugging session (see the module docstring).

    Args:
        runner: where loading/encoding/decoding runs (default :class:`SyncRunner`).
        clock: playback clock; default :func:`make_clock` (audio device or silent timer).
        engine: an already loaded Engine (optional).
    """

    EVENT_NAMES = EVENTS

    def __init__(self, runner: Runner | None = None, clock: Clock | None = None,
                 engine: Any = None) -> None:
        super().__init__()
        from memorytalker.model.inference import Overrides

        self.runner: Runner = runner or SyncRunner()
        self.engine = engine
        self.audio: np.ndarray | None = None          # (N,) float32 at 16 kHz
        self.audio_path: Path | None = None
        self.template_path: Path | None = None
        self.features = None                          # ClipFeatures of the current clip
        self.overrides = Overrides()
        self.result = None                            # InferenceResult
        self.frame = 0
        self.playing = False
        self.loop = False
        self.loop_in = 0
        self.loop_out: int | None = None              # inclusive; None = last frame
        self.speed = 1.0                              # silent stepping speed (audio: always 1x)
        self.av_offset_ms = 0.0                       # >0: the face lags the audio by this much
        self.every_frame = False                      # True: never skip a frame (silent)
        self.last_error: str | None = None
        self.clock_status: str | None = None
        if clock is None:
            clock, self.clock_status = make_clock()
        self._audio_clock: Clock | None = clock if clock.audible else None
        self._silent_clock: Clock = clock if not clock.audible else TimerClock()
        self.clock: Clock = clock
        self._gen = 0              # bumped by every new clip/engine/template: stale jobs drop
        self._ckpt_gen = 0         # per-kind counters: only the latest job of a kind applies
        self._audio_gen = 0
        self._encode_gen = 0
        self._decode_busy = False
        self._decode_wanted: tuple | None = None
        self._busy = 0
        self.timings: dict[str, float] = {}

    # -- derived -----------------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return self.result.n_frames if self.result is not None else 0

    @property
    def fps(self) -> float:
        if self.result is not None:
            return float(self.result.fps)
        if self.engine is not None:
            return float(self.engine.config.fps)
        return 30.0

    @property
    def time_s(self) -> float:
        """Clip time of the playhead frame in seconds."""
        return self.frame / self.fps

    @property
    def loop_range(self) -> tuple[int, int]:
        """(first, last) frame of the loop, inclusive, clamped to the clip."""
        last = max(0, self.n_frames - 1)
        lo = min(max(0, self.loop_in), last)
        hi = last if self.loop_out is None else min(max(lo, self.loop_out), last)
        return lo, hi

    @property
    def audible(self) -> bool:
        return self.clock.audible

    def status_text(self) -> str:
        """One line for the status bar: model, backbone, timings."""
        parts = []
        if self.engine is None:
            parts.append("no model")
        else:
            e = self.engine
            name = Path(e.checkpoint_path).name if e.checkpoint_path else "model"
            parts.append(f"{name} ({e.config.backbone.name}, {e.config.n_slots} slots, "
                         f"{e.config.n_vertices} vertices)")
        if self.audio is not None:
            parts.append(f"{self.audio_path.name if self.audio_path else 'audio'} "
                         f"{self.audio.size / 16000:.2f} s")
        t = dict(self.timings)
        if t:
            parts.append("  ".join(f"{k} {v * 1000:.0f} ms" for k, v in t.items()))
        parts.append(f"clock: {self.clock.name}")
        return " | ".join(parts)

    # -- busy/error helpers ------------------------------------------------------------------
    def _set_busy(self, delta: int, label: str = "") -> None:
        self._busy = max(0, self._busy + delta)
        self.emit("busy", (self._busy > 0, label))

    def _fail(self, err: BaseException, what: str) -> None:
        if isinstance(err, MemoryTalkerError):
            msg = str(err)
            log.warning("%s failed: %s", what, msg)
        else:
            msg = f"{what} failed with an internal error: {type(err).__name__}: {err}"
            log.error("%s failed:\n%s", what, "".join(traceback.format_exception(err)))
        self.last_error = msg
        self.emit("error", msg)

    # -- open commands -----------------------------------------------------------------------
    def open_checkpoint(self, path: str | Path | None) -> None:
        """Load a checkpoint (None: the bundled default) and its backbone; re-run the current
        clip with it. On failure emits ``error`` and keeps the previous engine."""
        from memorytalker.model.inference import Engine

        wav = self.audio
        overrides = self.overrides
        self._ckpt_gen += 1
        gen = self._ckpt_gen

        def job():
            engine = Engine.from_checkpoint(path)
            _ = engine.backbone          # load + check the backbone now, not at first play
            feats = result = None
            if wav is not None:
                feats = engine.encode(wav)
                result = engine.decode(feats, overrides)
            return engine, feats, result

        def done(value) -> None:
            self._set_busy(-1)
            if gen != self._ckpt_gen:
                return
            engine, feats, result = value
            self.pause()
            self.engine = engine
            self.template_path = None
            self._gen += 1
            self.features = None
            self.emit("engine", engine)
            self.emit("template", None)
            if self.audio is not None:
                if result is not None and wav is self.audio:
                    self._encode_gen += 1      # supersedes any pending re-encode
                    self._apply_clip(self.audio, self.audio_path, feats, result, keep_frame=True)
                else:                          # the clip changed while loading
                    self._reencode()
            self.emit("status", f"loaded {engine.checkpoint_path}")

        def failed(err) -> None:
            self._set_busy(-1)
            self._fail(err, "opening the checkpoint")

        self._set_busy(+1, f"loading checkpoint {path or 'default'}")
        self.runner.submit(job, done, failed, "checkpoint")

    def open_audio(self, path: str | Path) -> None:
        """Load an audio file (any rate/format load_audio reads), encode and decode it.

        On failure emits ``error`` and keeps the previous clip and result."""
        from memorytalker.media.audio import load_audio

        path = Path(path)
        engine = self.engine
        overrides = self.overrides
        self._audio_gen += 1
        gen = self._audio_gen

        def job():
            wav = load_audio(path)
            feats = result = None
            if engine is not None:
                feats = engine.encode(wav)
                result = engine.decode(feats, overrides)
            return wav, feats, result

        def done(value) -> None:
            self._set_busy(-1)
            if gen != self._audio_gen:
                return
            wav, feats, result = value
            self._encode_gen += 1              # supersedes any pending re-encode
            if engine is not self.engine:  # the checkpoint changed meanwhile: redo with it
                self.stop()
                self.audio, self.audio_path = wav, path
                self.features, self.result = None, None
                self.loop_in, self.loop_out = 0, None
                self.emit("audio", path)
                self._reencode()
                return
            self.stop()
            self._apply_clip(wav, path, feats, result, keep_frame=False)
            if engine is None:
                self.emit("status", "audio loaded; open a checkpoint to animate it")

        def failed(err) -> None:
            self._set_busy(-1)
            self._fail(err, f"opening {path.name}")

        self._set_busy(+1, f"loading {path.name}")
        self.runner.submit(job, done, failed, "audio")

    def open_template(self, path: str | Path) -> None:
        """Use another neutral template (.npy/.obj/.ply); re-decodes the clip.

        On failure (unreadable, wrong vertex count) emits ``error`` and keeps the old one."""
        path = Path(path)
        engine = self.engine
        if engine is None:
            self._fail(TemplateError(f"{path}: open a checkpoint before a template"), "opening the template")
            return
        feats = self.features
        overrides = self.overrides

        def job():
            tpl = load_template(path)
            engine.set_template(tpl, name=str(path))   # TemplateError: nothing changed
            return engine.decode(feats, overrides) if feats is not None else None

        def done(result) -> None:
            self._set_busy(-1)
            if engine is not self.engine:
                return
            self.template_path = path
            self.emit("template", path)
            self._gen += 1
            if result is not None:
                self._set_result(result, keep_frame=True)
            self.emit("status", f"template {path.name}")

        def failed(err) -> None:
            self._set_busy(-1)
            self._fail(err, f"opening the template {path.name}")

        self._set_busy(+1, f"loading template {path.name}")
        self.runner.submit(job, done, failed, "template")

    def load_wav(self, wav: np.ndarray, name: str = "audio", sr: int = 16000) -> None:
        """Use in-memory audio (validated like a file) as the clip."""
        from memorytalker.media.audio import validate_waveform

        try:
            wav = validate_waveform(wav, sr, name=name)
        except MemoryTalkerError as err:
            self._fail(err, name)
            return
        self.stop()
        self.audio, self.audio_path = wav, Path(name)
        self.emit("audio", self.audio_path)
        self._reencode()

    def _reencode(self) -> None:
        engine, wav, overrides = self.engine, self.audio, self.overrides
        if engine is None or wav is None:
            return
        self._encode_gen += 1
        gen = self._encode_gen

        def job():
            feats = engine.encode(wav)
            return feats, engine.decode(feats, overrides)

        def done(value) -> None:
            self._set_busy(-1)
            if gen != self._encode_gen or engine is not self.engine:
                return
            feats, result = value
            self._apply_clip(self.audio, self.audio_path, feats, result, keep_frame=False)

        def failed(err) -> None:
            self._set_busy(-1)
            self._fail(err, "encoding the audio")

        self._set_busy(+1, "encoding")
        self.runner.submit(job, done, failed, "encode")

    def _apply_clip(self, wav, path, feats, result, keep_frame: bool) -> None:
        new_audio = wav is not self.audio
        self.audio, self.audio_path = wav, path
        self.features = feats
        self._gen += 1
        if new_audio:
            self.loop_in, self.loop_out = 0, None
            self.emit("audio", path)
        if result is not None:
            self._set_result(result, keep_frame=keep_frame)
        if result is not None and result.overrides != self.overrides:
            self._request_decode()   # overrides changed while loading
        self.last_error = None

    def _set_result(self, result, keep_frame: bool = True) -> None:
        self.result = result
        self.timings = {k: float(v) for k, v in result.timings.items()}
        self.emit("result", result)
        self.emit("loop", (self.loop, *self.loop_range))
        frame = min(self.frame, result.n_frames - 1) if keep_frame else 0
        self._set_frame(frame, force=True)

    # -- overrides: decode only --------------------------------------------------------------
    def set_overrides(self, overrides) -> None:
        """Replace all overrides and re-decode (only ``Engine.decode``) in the runner."""
        if overrides == self.overrides:
            return
        self.overrides = overrides
        self.emit("overrides", overrides)
        self._request_decode()

    def set_style_scale(self, scale: float | None) -> None:
        """Override the predicted style scale (None: use the prediction)."""
        self.set_overrides(replace(self.overrides, style_scale=None if scale is None else float(scale)))

    def set_slot_weight(self, slot: int, weight: float | None) -> None:
        """Override the style weight of one slot (None: remove that override)."""
        n = self.engine.config.n_slots if self.engine is not None else None
        if n is not None and not 0 <= int(slot) < n:
            self._fail(MemoryTalkerError(f"slot {slot} is out of range 0..{n - 1}"), "setting a slot weight")
            return
        self.set_overrides(self.overrides.with_slot(int(slot), weight))

    def set_generic(self, generic: bool) -> None:
        """Use the generic (stage-1) memory without stylisation, or go back."""
        self.set_overrides(replace(self.overrides, generic=bool(generic)))

    def reset_overrides(self) -> None:
        from memorytalker.model.inference import Overrides

        self.set_overrides(Overrides())

    def _request_decode(self) -> None:
        if self.engine is None or self.features is None:
            return
        self._decode_wanted = (self.overrides, self.features, self.engine, self._gen)
        if not self._decode_busy:
            self._start_decode()

    def _start_decode(self) -> None:
        overrides, feats, engine, gen = self._decode_wanted
        self._decode_wanted = None
        self._decode_busy = True
        t0 = time.perf_counter()

        def done(result) -> None:
            self._decode_busy = False
            stale = gen != self._gen or self._decode_wanted is not None
            if not stale:
                self.timings = {k: float(v) for k, v in result.timings.items()}
                self.timings["override"] = time.perf_counter() - t0
                self.result = result
                self.emit("result", result)
                self._set_frame(min(self.frame, result.n_frames - 1), force=True)
            if self._decode_wanted is not None:
                self._start_decode()

        def failed(err) -> None:
            self._decode_busy = False
            self._fail(err, "decoding with the overrides")
            if self._decode_wanted is not None:
                self._start_decode()

        self.runner.submit(lambda: engine.decode(feats, overrides), done, failed, "decode")

    @property
    def decode_pending(self) -> bool:
        """True while an override decode is running or queued."""
        return self._decode_busy or self._decode_wanted is not None

    # -- transport ---------------------------------------------------------------------------
    def _set_frame(self, frame: int, force: bool = False) -> None:
        n = self.n_frames
        frame = int(min(max(0, frame), max(0, n - 1)))
        if frame != self.frame or force:
            self.frame = frame
            self.emit("frame", frame)

    def _clock_for_speed(self) -> Clock:
        if self.speed == 1.0 and not self.every_frame and self._audio_clock is not None:
            return self._audio_clock
        return self._silent_clock

    def _start_clock(self, at_s: float) -> None:
        clock = self._clock_for_speed()
        try:
            clock.start(self.audio, 16000, at_s, self.speed)
        except Exception as err:  # PortAudioError/OSError: the device failed; go silent
            if clock is self._silent_clock:
                raise
            log.warning("audio playback failed (%s); falling back to a silent clock", err)
            self._audio_clock = None
            self.clock_status = f"audio playback failed ({err}); playback is silent"
            self.emit("status", self.clock_status)
            clock = self._silent_clock
            clock.start(self.audio, 16000, at_s, self.speed)
        self.clock = clock

    def _frame_time(self, frame: int) -> float:
        """Clip time (s) at which ``frame`` is shown, including the A/V offset."""
        return frame / self.fps + self.av_offset_ms / 1000.0

    def play(self) -> None:
        """Start playback from the playhead (from the loop start if looping outside it)."""
        if self.playing or self.result is None:
            return
        lo, hi = self.loop_range
        frame = self.frame
        if self.loop and not lo <= frame <= hi:
            frame = lo
        elif not self.loop and frame >= self.n_frames - 1:
            frame = 0
        self._set_frame(frame)
        self._start_clock(max(0.0, self._frame_time(frame)))
        self.playing = True
        self.emit("playing", True)

    def pause(self) -> None:
        if not self.playing:
            return
        self.clock.stop()
        self.playing = False
        self.emit("playing", False)

    def toggle_play(self) -> None:
        self.pause() if self.playing else self.play()

    def stop(self) -> None:
        """Pause and return to the first frame (the loop start while looping)."""
        self.pause()
        self._set_frame(self.loop_range[0] if self.loop else 0)

    def step(self, n: int = 1) -> None:
        """Move ``n`` frames (negative: back); pauses playback."""
        self.pause()
        self._set_frame(self.frame + int(n))

    def seek(self, frame: int) -> None:
        """Move the playhead to ``frame``; playback continues from there if playing."""
        self._set_frame(frame)
        if self.playing:
            self._start_clock(max(0.0, self._frame_time(self.frame)))

    def seek_time(self, seconds: float) -> None:
        self.seek(int(math.floor(seconds * self.fps + 1e-6)))

    def home(self) -> None:
        self.seek(0)

    def end(self) -> None:
        self.seek(self.n_frames - 1)

    def set_loop(self, loop: bool) -> None:
        self.loop = bool(loop)
        self.emit("loop", (self.loop, *self.loop_range))

    def set_loop_in(self, frame: int | None = None) -> None:
        """Loop start at ``frame`` (default: the playhead); the end moves after it if needed."""
        self.loop_in = self.frame if frame is None else int(frame)
        if self.loop_out is not None and self.loop_out < self.loop_in:
            self.loop_out = None
        self.emit("loop", (self.loop, *self.loop_range))

    def set_loop_out(self, frame: int | None = None) -> None:
        """Loop end (inclusive) at ``frame`` (default: the playhead)."""
        self.loop_out = self.frame if frame is None else int(frame)
        if self.loop_out < self.loop_in:
            self.loop_in = 0
        self.emit("loop", (self.loop, *self.loop_range))

    def set_speed(self, speed: float) -> None:
        """Playback speed; anything but 1x is silent (audio always plays at 1x)."""
        speed = float(speed)
        if not speed > 0:
            raise ValueError("speed must be > 0")
        if speed == self.speed:
            return
        playing = self.playing
        self.pause()
        self.speed = speed
        self.emit("speed", speed)
        if speed != 1.0 and self._audio_clock is not None:
            self.emit("status", f"{speed:g}x: silent stepping (audio plays at 1x only)")
        if playing:
            self.play()

    def set_every_frame(self, on: bool) -> None:
        """Every-frame playback (each frame is shown, slower than real time when rendering
        cannot keep up; silent) instead of real time (frames are dropped to keep sync)."""
        on = bool(on)
        if on == self.every_frame:
            return
        playing = self.playing
        self.pause()
        self.every_frame = on
        self.emit("mode", on)
        if playing:
            self.play()

    def set_av_offset(self, ms: float) -> None:
        """A/V offset in ms: positive shows each frame later relative to the audio."""
        self.av_offset_ms = float(ms)
        self.emit("offset", self.av_offset_ms)

    def tick(self) -> int:
        """Advance the playhead from the clock (call it from a timer while playing)."""
        if not self.playing or self.result is None:
            return self.frame
        t = self.clock.position() - self.av_offset_ms / 1000.0
        frame = int(math.floor(t * self.fps + 1e-6))
        if self.every_frame and frame > self.frame + 1:   # never skip: one frame per tick,
            frame = self.frame + 1                        # and the clock restarts from it
            self._start_clock(max(0.0, self._frame_time(frame)))
        lo, hi = self.loop_range
        end = hi if self.loop else self.n_frames - 1
        if frame > end:
            if self.loop:
                self._set_frame(lo)
                self._start_clock(max(0.0, self._frame_time(lo)))
                return self.frame
            self._set_frame(self.n_frames - 1)
            self.pause()
            return self.frame
        self._set_frame(max(frame, lo if self.loop else 0) if frame >= 0 else self.frame)
        return self.frame

    def close(self) -> None:
        """Stop playback and release the audio device."""
        self.pause()
        for c in {id(c): c for c in (self._audio_clock, self._silent_clock, self.clock) if c}.values():
            try:
                c.close()
            except Exception:  # noqa: BLE001
                log.debug("closing clock failed", exc_info=True)
