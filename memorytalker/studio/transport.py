"""The transport of the studio (Qt-free): playhead, play/pause/step/seek, loop, speed, A/V
offset and every-frame mode over one clip on a :class:`~memorytalker.studio.clock.Clock`.

:class:`Transport` knows only the clip's ``n_frames``, ``fps`` and ``audio`` ((N,) float32 at
16 kHz, what the audio clock plays); :class:`memorytalker.studio.session.Session` derives from
it and supplies them from its current result. Audio is the master clock while it plays (1x,
real time); other speeds and every-frame mode are silent stepping on a :class:`TimerClock`.
The GUI calls :meth:`Transport.tick` from a timer; tests call it directly.

Events (``subscribe(name, callback)``; callbacks get the listed argument):

============  ===========================================================================
``frame``     the playhead frame (int)
``playing``   bool
``loop``      (loop: bool, loop_in: int, loop_out: int)
``speed``     float
``offset``    A/V offset in ms (float)
``mode``      True for "every frame" playback, False for real time
``status``    a short status-bar message (str), e.g. warnings
============  ===========================================================================
"""

from __future__ import annotations

import logging

import numpy as np
import numpy.typing as npt

from memorytalker.media.audio import SAMPLE_RATE
from memorytalker.studio.clock import Clock, TimerClock, make_clock
from memorytalker.utils.events import Observable
from memorytalker.utils.timeline import frame_at_time, held_frame

log = logging.getLogger(__name__)

__all__ = ["Transport", "TRANSPORT_EVENTS", "SPEEDS", "AV_OFFSET_LIMIT_MS"]

TRANSPORT_EVENTS = ("frame", "playing", "loop", "speed", "offset", "mode", "status")

SPEEDS = (0.1, 0.25, 0.5, 1.0, 2.0)

#: The A/V offset range (ms) of :meth:`Transport.set_av_offset` (and of the studio's box).
AV_OFFSET_LIMIT_MS = 500.0


def _finite(value: object, what: str) -> bool:
    try:
        ok = bool(np.isfinite(float(value)))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        ok = False
    if not ok:
        log.warning("%s %r ignored: not a finite number", what, value)
    return ok


class Transport(Observable):
    """Playback state and commands of one clip (see the module docstring).

    Args:
        clock: playback clock; default :func:`~memorytalker.studio.clock.make_clock` (audio
            device or silent timer; ``clock_status`` then says why it is silent).
    """

    EVENT_NAMES: tuple[str, ...] = TRANSPORT_EVENTS
    audio: npt.NDArray[np.float32] | None = None                   # what the audio clock plays

    def __init__(self, clock: Clock | None = None) -> None:
        super().__init__()
        self.frame = 0
        self.playing = False
        self.loop = False
        self.loop_in = 0
        self.loop_out: int | None = None              # inclusive; None = last frame
        self.speed = 1.0                              # silent stepping speed (audio: always 1x)
        self.av_offset_ms = 0.0                       # >0: the face lags the audio by this much
        self.every_frame = False                      # True: never skip a frame (silent)
        self.clock_status: str | None = None
        if clock is None:
            clock, self.clock_status = make_clock()
        self._audio_clock: Clock | None = clock if clock.audible else None
        self._silent_clock: Clock = clock if not clock.audible else TimerClock()
        self.clock: Clock = clock

    # -- the clip on the clock (Session supplies them) -------------------------------------
    @property
    def n_frames(self) -> int:
        return 0

    @property
    def fps(self) -> float:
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

    def _set_frame(self, frame: int, force: bool = False) -> None:
        frame = held_frame(frame, self.n_frames)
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
            clock.start(self.audio, SAMPLE_RATE, at_s, self.speed)
        except Exception as err:  # PortAudioError/OSError: the device failed; go silent
            if clock is self._silent_clock:
                raise
            log.warning("audio playback failed (%s); falling back to a silent clock", err)
            self._audio_clock = None
            self.clock_status = f"audio playback failed ({err}); playback is silent"
            self.emit("status", self.clock_status)
            clock = self._silent_clock
            clock.start(self.audio, SAMPLE_RATE, at_s, self.speed)
        self.clock = clock

    def _frame_time(self, frame: int) -> float:
        """Clip time (s) at which ``frame`` is shown, including the A/V offset (negative before
        the audio starts: a clock started there plays silence until 0)."""
        return frame / self.fps + self.av_offset_ms / 1000.0

    def play(self) -> None:
        """Start playback from the playhead (from the loop start if looping outside it)."""
        if self.playing or self.n_frames == 0:
            return
        lo, hi = self.loop_range
        frame = self.frame
        if self.loop and not lo <= frame <= hi:
            frame = lo
        elif not self.loop and frame >= self.n_frames - 1:
            frame = 0
        self._set_frame(frame)
        self._start_clock(self._frame_time(frame))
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
        """Move the playhead to ``frame``; playback continues from there if playing. A frame
        that is not a finite number is ignored (with a log line)."""
        if not _finite(frame, "seek to frame"):
            return
        self._set_frame(int(frame))
        if self.playing:
            self._start_clock(self._frame_time(self.frame))

    def seek_time(self, seconds: float) -> None:
        """Move the playhead to the frame shown at ``seconds`` of clip time (a non-finite
        time is ignored)."""
        if _finite(seconds, "seek to time"):
            self.seek(frame_at_time(seconds, self.fps))

    def home(self) -> None:
        self.seek(0)

    def end(self) -> None:
        self.seek(self.n_frames - 1)

    def set_loop(self, loop: bool) -> None:
        self.loop = bool(loop)
        self.emit("loop", (self.loop, *self.loop_range))

    def set_loop_in(self, frame: int | None = None) -> None:
        """Loop start at ``frame`` (default: the playhead). After the loop end, the end moves
        to the clip's end (and a status message says so)."""
        self.loop_in = self.frame if frame is None else int(frame)
        if self.loop_out is not None and self.loop_out < self.loop_in:
            self.loop_out = None
            self.emit("status", f"loop in {self.loop_in} is after the loop out: loop out moved "
                                "to the last frame")
        self.emit("loop", (self.loop, *self.loop_range))

    def set_loop_out(self, frame: int | None = None) -> None:
        """Loop end (inclusive) at ``frame`` (default: the playhead). Before the loop start,
        the start moves to the first frame (and a status message says so)."""
        self.loop_out = self.frame if frame is None else int(frame)
        if self.loop_out < self.loop_in:
            self.emit("status", f"loop out {self.loop_out} is before the loop in {self.loop_in}: "
                                "loop in moved to the first frame")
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
        """A/V offset in ms: positive shows each frame later relative to the audio. Clamped to
        +-``AV_OFFSET_LIMIT_MS``; a value that is not a finite number is refused (the offset
        stays, a status message says why)."""
        try:
            value = float(ms)
        except (TypeError, ValueError):
            value = float("nan")
        if not np.isfinite(value):
            self.emit("status", f"A/V offset {ms!r} ms is not a number; kept {self.av_offset_ms:g} ms")
            return
        clamped = float(np.clip(value, -AV_OFFSET_LIMIT_MS, AV_OFFSET_LIMIT_MS))
        if clamped != value:
            self.emit("status", f"A/V offset {value:g} ms is out of range; using {clamped:g} ms")
        self.av_offset_ms = clamped
        self.emit("offset", self.av_offset_ms)

    def tick(self) -> int:
        """Advance the playhead from the clock (call it from a timer while playing)."""
        if not self.playing or self.n_frames == 0:
            return self.frame
        frame = frame_at_time(self.clock.position() - self.av_offset_ms / 1000.0, self.fps)
        if self.every_frame and frame > self.frame + 1:   # never skip: one frame per tick,
            frame = self.frame + 1                        # and the clock restarts from it
            self._start_clock(self._frame_time(frame))
        lo, hi = self.loop_range
        end = hi if self.loop else self.n_frames - 1
        if frame > end:
            if self.loop:
                self._set_frame(lo)
                self._start_clock(self._frame_time(lo))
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
            except Exception:
                log.debug("closing clock failed", exc_info=True)
