"""Live audio input: one interface, a microphone (sounddevice) and a file-fed source.

An :class:`AudioSource` delivers 16 kHz mono float32 audio in :class:`AudioBlock` s::

    with MicrophoneSource(device=None) as mic:      # or FileSource("a.wav", realtime=True)
        while (block := mic.read(timeout=0.5)) is not None or not mic.finished:
            ...

Each block carries the wall time (``time.monotonic()``) at which its last sample was
captured, so latency can be measured from the moment a sound entered the system:

* :class:`MicrophoneSource`: a ``sounddevice.InputStream``; the time is taken in the
  PortAudio callback (the device's input latency, ``input_latency_s``, comes before it).
  Devices that cannot capture at 16 kHz are opened at their own rate and resampled
  (``soxr`` streaming resampler).
* :class:`FileSource`: a wav (or an array) cut into blocks; ``realtime=True`` hands block
  ``k`` out no earlier than ``t0 + (k + 1) * block / 16000`` (when a microphone would have
  delivered it), ``realtime=False`` as fast as the reader asks.

:func:`input_devices` lists the capture devices ([] without PortAudio or a device: this
machine has neither a sound card nor a microphone).
"""

from __future__ import annotations

import logging
import queue
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soxr

from memorytalker.errors import AudioInputError
from memorytalker.media.audio import SAMPLE_RATE, load_audio, validate_waveform

log = logging.getLogger(__name__)

__all__ = ["AudioBlock", "AudioSource", "InputDevice", "FileSource", "MicrophoneSource",
           "input_devices", "BLOCK"]

#: Default block: 20 ms (320 samples), one backbone frame: a live stream's windows end on
#: multiples of it, so a frame is computed the moment the block it waited for arrives.
BLOCK = 320


@dataclass(frozen=True)
class AudioBlock:
    """``samples`` (n,) float32 at 16 kHz, stream samples ``start .. start + n - 1``;
    ``t_end``: ``time.monotonic()`` when the last sample was captured (or was due)."""

    samples: np.ndarray
    start: int
    t_end: float

    @property
    def end(self) -> int:
        return self.start + int(self.samples.shape[0])


@dataclass(frozen=True)
class InputDevice:
    """A PortAudio capture device."""

    index: int
    name: str
    channels: int
    default_samplerate: float

    def label(self) -> str:
        return f"{self.index}: {self.name} ({self.channels} ch, {self.default_samplerate:g} Hz)"


def _sounddevice():
    """The sounddevice module; AudioInputError when PortAudio is missing."""
    try:
        import sounddevice as sd  # here: OSError without PortAudio (a module import would fail)
    except OSError as err:  # PortAudio library not found
        raise AudioInputError(f"no audio input: PortAudio is not available ({err})") from None
    return sd


def input_devices() -> list[InputDevice]:
    """Capture devices PortAudio reports ([] when PortAudio or every input is missing)."""
    try:
        sd = _sounddevice()
        devices = sd.query_devices()
    except Exception as err:  # noqa: BLE001 - AudioInputError, PortAudioError: nothing to list
        log.info("no audio input devices: %s", err)
        return []
    return [InputDevice(i, str(d.get("name", f"device {i}")), int(d.get("max_input_channels", 0)),
                        float(d.get("default_samplerate", SAMPLE_RATE)))
            for i, d in enumerate(devices) if int(d.get("max_input_channels", 0)) > 0]


class AudioSource(ABC):
    """A live stream of 16 kHz mono audio blocks (see the module docstring)."""

    sample_rate = SAMPLE_RATE
    name = "audio source"

    def __init__(self) -> None:
        self.error: str | None = None   # set when the device failed mid-stream
        self._running = False

    @property
    def running(self) -> bool:
        return self._running

    @abstractmethod
    def start(self) -> None:
        """Begin capturing (AudioInputError if the device cannot be opened)."""

    @abstractmethod
    def read(self, timeout: float | None = None) -> AudioBlock | None:
        """The next block, waiting up to ``timeout`` s (None: until one comes); None when
        none came in time or the stream has ended (see :attr:`finished`)."""

    @abstractmethod
    def stop(self) -> None:
        """Stop capturing and release the device (idempotent)."""

    @property
    def finished(self) -> bool:
        """True when no more blocks will come (end of file, stopped, device failed)."""
        return not self._running

    @property
    def captured(self) -> int | None:
        """Stream samples captured so far, read or still waiting to be read (a reader that
        fell behind has not seen them all); None when the source cannot tell."""
        return None

    def __enter__(self) -> AudioSource:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


#: The longest file *Live from File* streams (s): a stream has no 10-minute limit of an offline
#: clip (:data:`memorytalker.media.audio.MAX_SECONDS`); an hour at 16 kHz is 230 MB in memory.
LIVE_FILE_MAX_SECONDS = 3600.0


class FileSource(AudioSource):
    """Blocks of a wav file (any format :func:`load_audio` reads, up to
    :data:`LIVE_FILE_MAX_SECONDS`) or a (N,) array.

    Args:
        audio: path, or (N,) samples at ``sr`` Hz.
        block: samples per block at 16 kHz.
        realtime: pace blocks like a microphone (block k due at ``t0 + (k+1) * block / sr``);
            False: each ``read`` returns the next block at once.
        loop: start over at the end instead of finishing.
        clock, sleep: injectable time functions (tests).
    Raises AudioError for audio that cannot be read.
    """

    def __init__(self, audio, *, sr: int = SAMPLE_RATE, block: int = BLOCK, realtime: bool = True,
                 loop: bool = False, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        super().__init__()
        if isinstance(audio, (str, Path)):
            self.path: Path | None = Path(audio)
            self.wav = load_audio(audio, max_seconds=LIVE_FILE_MAX_SECONDS)
            self.name = f"file {self.path.name}"
        else:
            self.path = None
            self.wav = validate_waveform(audio, sr, name="live audio", min_seconds=0.0)  # streamed
            self.name = "audio array"
        if int(block) < 1:
            raise AudioInputError(f"block size must be at least 1 sample, got {block}")
        self.block = int(block)
        self.realtime = bool(realtime)
        self.loop = bool(loop)
        self._clock, self._sleep = clock, sleep
        self._next = 0      # next stream sample
        self._t0 = 0.0

    def start(self) -> None:
        self._next = 0
        self._t0 = self._clock()
        self._running = True

    @property
    def captured(self) -> int:
        """Real time: the samples due by now (a microphone would have captured them); else
        the samples read."""
        if not self.realtime:
            return self._next
        due = max(self._next, int((self._clock() - self._t0) * SAMPLE_RATE))
        return due if self.loop else min(due, int(self.wav.shape[0]))

    def read(self, timeout: float | None = None) -> AudioBlock | None:
        if not self._running:
            return None
        n = self.wav.shape[0]
        pos = self._next % n if self.loop else self._next
        if pos >= n:
            self._running = False
            return None
        chunk = self.wav[pos:pos + self.block]
        if self.loop and chunk.shape[0] < self.block:   # wrap around
            chunk = np.concatenate([chunk, self.wav[:self.block - chunk.shape[0]]])
        end = self._next + chunk.shape[0]
        due = self._t0 + end / SAMPLE_RATE
        if self.realtime:
            wait = due - self._clock()
            if wait > 0:
                if timeout is not None and wait > timeout:
                    self._sleep(timeout)
                    return None
                self._sleep(wait)
        t_end = due if self.realtime else self._clock()
        block = AudioBlock(np.ascontiguousarray(chunk, dtype=np.float32), self._next, t_end)
        self._next = end
        return block

    def stop(self) -> None:
        self._running = False


class MicrophoneSource(AudioSource):
    """A PortAudio capture device (default input when ``device`` is None).

    Raises AudioInputError (with the reason) when PortAudio is missing, no input device
    exists or the device cannot be opened. Blocks are ``block`` samples at 16 kHz (the
    device's own blocks are re-cut when it is resampled).
    """

    def __init__(self, device: int | None = None, *, block: int = BLOCK, max_queue_s: float = 5.0) -> None:
        super().__init__()
        sd = _sounddevice()
        devices = input_devices()
        if not devices:
            raise AudioInputError("no audio input device (no microphone found)")
        if device is not None and device not in {d.index for d in devices}:
            raise AudioInputError(
                f"input device {device} does not exist; inputs: " + "; ".join(d.label() for d in devices))
        try:
            info = sd.query_devices(device, kind="input") if device is None else sd.query_devices(device)
        except Exception as err:  # noqa: BLE001 - PortAudioError/ValueError
            raise AudioInputError(f"no default audio input device ({err})") from None
        self._sd = sd
        self.device = device
        self.device_name = str(info.get("name", "default"))
        self.name = f"microphone {self.device_name}"
        self.block = int(block)
        self._queue: queue.Queue[AudioBlock | None] = queue.Queue(
            maxsize=max(4, int(max_queue_s * SAMPLE_RATE / self.block)))
        self._stream = None
        self._resampler = None
        self._pending = np.zeros(0, np.float32)
        self._n = 0
        self.input_latency_s = 0.0
        self.dropped = 0
        self._device_rate = float(info.get("default_samplerate", SAMPLE_RATE))

    def _open(self, rate: float):
        sd = self._sd
        blocksize = max(1, int(round(self.block * rate / SAMPLE_RATE)))
        return sd.InputStream(device=self.device, channels=1, samplerate=rate, dtype="float32",
                              blocksize=blocksize, callback=self._callback)

    def start(self) -> None:
        if self._running:
            return
        try:
            try:
                stream = self._open(SAMPLE_RATE)
            except Exception:  # noqa: BLE001 - the device cannot do 16 kHz: resample
                stream = self._open(self._device_rate)
                self._resampler = soxr.ResampleStream(self._device_rate, SAMPLE_RATE, 1, dtype="float32")
            stream.start()
        except Exception as err:  # noqa: BLE001
            raise AudioInputError(f"{self.name}: cannot start capturing ({err})") from None
        self._stream = stream
        try:
            self.input_latency_s = float(stream.latency)
        except Exception:  # noqa: BLE001
            self.input_latency_s = 0.0
        self._running = True

    def _callback(self, indata, frames, time_info, status) -> None:  # PortAudio thread
        t = time.monotonic()
        x = np.asarray(indata[:, 0], dtype=np.float32).copy()
        if self._resampler is not None:
            x = self._resampler.resample_chunk(x)
        self._pending = np.concatenate([self._pending, x])
        while self._pending.shape[0] >= self.block:
            chunk, self._pending = self._pending[:self.block], self._pending[self.block:]
            # the last sample of this block was captured len(pending) samples before t
            blk = AudioBlock(chunk, self._n, t - self._pending.shape[0] / SAMPLE_RATE)
            self._n += self.block
            try:
                self._queue.put_nowait(blk)
            except queue.Full:   # the reader stalled: drop the oldest, keep the stream live
                self.dropped += 1
                try:
                    self._queue.get_nowait()
                    self._queue.put_nowait(blk)
                except (queue.Empty, queue.Full):
                    pass
        if status and getattr(status, "input_overflow", False):
            self.dropped += 1

    @property
    def captured(self) -> int:
        return self._n

    def read(self, timeout: float | None = None) -> AudioBlock | None:
        if not self._running and self._queue.empty():
            return None
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            stream = self._stream
            if stream is not None and not stream.active and self._running:
                self.error = f"{self.name} stopped delivering audio"
                self._running = False
            return None

    def stop(self) -> None:
        self._running = False
        stream, self._stream = self._stream, None
        if stream is not None:
            try:
                stream.stop()
                stream.close()
            except Exception:  # device vanished; capture is over anyway
                log.debug("closing the input stream failed", exc_info=True)
