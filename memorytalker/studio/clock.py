"""Playback clocks of the studio (Qt-free).

:class:`AudioClock` plays the clip through PortAudio (``sounddevice``) and the audio device's
time drives the playhead; :class:`TimerClock` is a silent ``time.monotonic`` clock used when
no audio device exists, and for speeds other than 1x (audio always plays at 1x). A clock is
``start(wav, sr, at_s, speed)`` / ``position()`` (clip seconds) / ``stop()``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from memorytalker.media.audio import SAMPLE_RATE

log = logging.getLogger(__name__)

__all__ = ["Clock", "TimerClock", "AudioClock", "make_clock"]


class Clock:
    """Playback time source. ``start(wav, sr, at_s, speed)`` begins at ``at_s`` seconds of the
    clip (negative: that long before the clip's start, silent until then); ``position()`` is
    the current clip time in seconds; ``stop()`` halts it."""

    name = "clock"
    audible = False

    def start(self, wav: npt.NDArray[np.float32] | None, sr: int, at_s: float, speed: float = 1.0) -> None:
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

    def start(self, wav: npt.NDArray[np.float32] | None, sr: int, at_s: float, speed: float = 1.0) -> None:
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
        import sounddevice as sd  # here: OSError when PortAudio is missing (the TimerClock fallback)

        self._sd = sd
        dev = sd.query_devices(kind="output")  # PortAudioError / ValueError without a device
        if not dev:
            raise OSError("no audio output device")
        self.device_name = str(dev.get("name", "default")) if isinstance(dev, dict) else "default"
        self._stream = None
        self._wav: npt.NDArray[np.float32] | None = None
        self._sr = SAMPLE_RATE
        self._next = 0              # next sample to hand to the device
        self._mark = (0, 0.0)       # (sample index, DAC time) of the last buffer start
        self._lock = threading.Lock()
        self._at = 0.0
        self._fallback_t0 = 0.0
        self._warned = False

    def _callback(self, outdata: npt.NDArray[np.float32], frames: int, time_info: Any,
                  status: Any) -> None:  # audio thread: (frames, 1) out; sounddevice's cffi structs
        wav = self._wav
        start = self._next                 # negative: silence until the clip's sample 0
        lead = min(frames, max(0, -start))
        lo = max(0, start)
        chunk = wav[lo:lo + frames - lead] if wav is not None else np.zeros(0, np.float32)
        outdata[:lead, 0] = 0.0
        outdata[lead:lead + len(chunk), 0] = chunk
        outdata[lead + len(chunk):, 0] = 0.0
        self._next = start + frames
        dac = float(getattr(time_info, "outputBufferDacTime", 0.0) or 0.0)
        with self._lock:
            self._mark = (start, dac)

    def start(self, wav: npt.NDArray[np.float32] | None, sr: int, at_s: float, speed: float = 1.0) -> None:
        self.stop()
        sd = self._sd
        self._wav = np.ascontiguousarray(wav if wav is not None else np.zeros(1, np.float32),
                                         dtype=np.float32)
        self._sr = int(sr)
        self._next = int(round(at_s * sr))      # < 0: starts with silence (a negative A/V offset)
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
            except Exception:  # device vanished; the clock is stopped anyway
                log.debug("closing the audio stream failed", exc_info=True)

    def position_of(self, stream: Any) -> float:   # a sounddevice.OutputStream (untyped)
        with self._lock:
            sample, dac = self._mark
        try:
            now = float(stream.time)
        except Exception:  # noqa: BLE001
            now = 0.0
        wall = self._at + (time.monotonic() - self._fallback_t0)
        if dac <= 0.0 or now <= 0.0:  # host API gives no timing: estimate from the wall clock
            return wall
        dev = sample / self._sr + max(0.0, now - dac)    # < 0 in a leading silence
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
    except Exception as err:  # noqa: BLE001 - OSError, PortAudioError, ValueError: no library or no device
        return TimerClock(), f"no audio device ({err}); playback is silent"
