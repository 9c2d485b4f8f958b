"""Speech synthesis with phone timings: espeak-ng (ctypes, exact) and flite (subprocess).

- **espeak**: ``libespeak-ng.so.1`` through ctypes in synchronous mode with phoneme events.
  Each ``espeakEVENT_PHONEME`` carries the sample index (22,050 Hz) where the phone starts,
  exact to the sample; audio is resampled to 16 kHz with ``resample_poly(320, 441)``, so
  the times in seconds stay exact. Debian package ``espeak-ng``. The library runs in a
  small helper process that forks a pristine copy per utterance, so the output depends on
  the request only (the library itself carries random state from call to call).
- **flite**: ``flite -voice V -t TEXT -o WAV -psdur`` writes 16 kHz audio and prints
  ARPAbet phones with end times (1-4 ms drift). Debian package ``flite``. Speed is
  flite's ``duration_stretch``; pitch is ``int_f0_target_mean`` for ``slt``/``awb``; the
  ``rms`` voice ignores f0 features, so its pitch is shifted by honest resampling (the
  voice is synthesised ``r`` times slower, then played ``r`` times faster: f0 and formants
  times ``r``, duration as asked) and its phone times are scaled by the same factor.

Loudness (``VoiceSpec.amplitude``) is the same for both engines: every utterance is scaled
so that its active-speech RMS level is ``REF_DBFS + 20*log10(amplitude/100)`` dBFS (active =
20 ms frames within 35 dB of the loudest one). This makes the knob a calibrated, audible
loudness independent of the voice.
"""

from __future__ import annotations

import ctypes
import json
import logging
import os
import re
import shutil
import subprocess
import tempfile
import threading
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from memorytalker.errors import MemoryTalkerError
from memorytalker.media.audio import SAMPLE_RATE
from .phones import map_phones

log = logging.getLogger(__name__)

ESPEAK_RATE = 22050
REF_DBFS = -27.0
"""Active-speech RMS level in dBFS at ``amplitude == 100``."""
FLITE_VOICES: dict[str, float | None] = {"slt": 170.0, "awb": 127.0, "rms": None}
"""flite voices with their median f0 in Hz (None: the voice ignores f0 targets)."""
DEFAULT_SPEED = 175.0


@dataclass(frozen=True)
class VoiceSpec:
    """One synthetic voice.

    engine: ``"espeak"`` or ``"flite"``.
    voice: espeak voice name with optional variant (``"en-us+m3"``, ``"en+f2"``) or flite
        voice (``"slt"``, ``"rms"``, ``"awb"``).
    pitch: 0..100, 50 = the voice's own pitch. espeak: its base-pitch parameter; flite:
        f0 factor ``2 ** ((pitch - 50) / 100)`` (x0.71 .. x1.41).
    speed: words per minute, 175 = normal (espeak rate; flite ``duration_stretch = 175/speed``).
    amplitude: loudness, 100 = ``REF_DBFS`` active RMS; +6 dB per doubling.
    """

    engine: str = "espeak"
    voice: str = "en-us"
    pitch: float = 50.0
    speed: float = DEFAULT_SPEED
    amplitude: float = 100.0

    def __post_init__(self) -> None:
        if self.engine not in ("espeak", "flite"):
            raise MemoryTalkerError(f"VoiceSpec.engine must be 'espeak' or 'flite', not {self.engine!r}")
        if not 0.0 <= self.pitch <= 100.0:
            raise MemoryTalkerError(f"VoiceSpec.pitch must be in 0..100, not {self.pitch}")
        if not 80.0 <= self.speed <= 450.0:
            raise MemoryTalkerError(f"VoiceSpec.speed must be in 80..450 words/min, not {self.speed}")
        if not 1.0 <= self.amplitude <= 400.0:
            raise MemoryTalkerError(f"VoiceSpec.amplitude must be in 1..400, not {self.amplitude}")


@dataclass(frozen=True)
class Utterance:
    """Synthesised speech.

    wav: (N,) float32 at 16 kHz in [-1, 1].
    raw_phones: ``[(engine_symbol, start_s, end_s)]`` as the engine reported them.
    phones: ``[(inventory_phone, start_s, end_s)]`` (see :mod:`memorytalker.data.phones`).
    """

    wav: np.ndarray
    raw_phones: list[tuple[str, float, float]]
    phones: list[tuple[str, float, float]]
    text: str = ""
    voice: VoiceSpec = field(default_factory=VoiceSpec)
    sample_rate: int = SAMPLE_RATE

    @property
    def duration_s(self) -> float:
        return len(self.wav) / self.sample_rate


# ----------------------------------------------------------------------------- espeak
# espeak-ng keeps state between calls (libc rand() for noise and jitter, flutter phase,
# filter memories), so the same text twice in one process gives slightly different audio and
# timings. To make every utterance depend on its request only, a small single-threaded helper
# process initialises the library once and forks a fresh child per request: the child starts
# from the pristine post-initialisation state, seeds rand() and synthesises. Forking that
# helper (ctypes only, no numpy, no threads) is cheap (about a millisecond) and safe.
_ZYGOTE = r"""
import ctypes, json, os, sys
lib = ctypes.CDLL("libespeak-ng.so.1")
libc = ctypes.CDLL("libc.so.6")
class EvId(ctypes.Union):
    _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p), ("string", ctypes.c_char * 8)]
class Ev(ctypes.Structure):
    _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint),
                ("text_position", ctypes.c_int), ("length", ctypes.c_int),
                ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                ("user_data", ctypes.c_void_p), ("id", EvId)]
CB = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.POINTER(Ev))
lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
sr = lib.espeak_Initialize(2, 0, None, 0x0001 | 0x8000)   # synchronous, phoneme events
out, inp = sys.stdout.buffer, sys.stdin.buffer
out.write(("READY %d\n" % sr).encode()); out.flush()
while True:
    line = inp.readline()
    if not line:
        break
    req = json.loads(line)
    pid = os.fork()
    if pid == 0:
        try:
            chunks, events = [], []
            def cb(wav, n, ev):
                if n > 0 and wav:
                    chunks.append(ctypes.string_at(wav, 2 * n))
                i = 0
                while ev[i].type != 0:
                    e = ev[i]
                    if e.type == 7:
                        events.append([e.id.string.decode("utf-8", "replace"), e.sample])
                    i += 1
                return 0
            c = CB(cb)
            lib.espeak_SetSynthCallback(c)
            libc.srand(int(req["seed"]))
            err = ""
            if lib.espeak_SetVoiceByName(req["voice"].encode()) != 0:
                err = "voice"
            else:
                lib.espeak_SetParameter(1, int(req["rate"]), 0)
                lib.espeak_SetParameter(3, int(req["pitch"]), 0)
                lib.espeak_SetParameter(2, 100, 0)
                data = req["text"].encode("utf-8") + b"\0"
                rc = lib.espeak_Synth(data, len(data), 0, 1, 0, 1 | 0x1000, None, None)
                lib.espeak_Synchronize()
                if rc != 0:
                    err = "synth %d" % rc
            audio = b"".join(chunks)
            hdr = json.dumps({"error": err, "nbytes": len(audio), "events": events})
            out.write(hdr.encode() + b"\n")
            out.write(audio)
            out.flush()
        finally:
            os._exit(0)
    os.waitpid(pid, 0)
"""
_SEED = 12345


class _Espeak:
    """Per-process handle on the espeak-ng helper process (requests are serialised)."""

    _instance: "_Espeak | None" = None
    _instance_pid = -1
    _lock = threading.Lock()

    def __init__(self) -> None:
        import atexit
        import subprocess
        import sys

        try:
            ctypes.CDLL("libespeak-ng.so.1")
        except OSError as err:
            raise MemoryTalkerError(
                "espeak-ng is not installed (libespeak-ng.so.1 not found): install the Debian "
                "package espeak-ng (apt-get install espeak-ng)") from err
        self._err = tempfile.TemporaryFile()
        self.proc = subprocess.Popen([sys.executable, "-S", "-c", _ZYGOTE], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self._err)
        ready = self.proc.stdout.readline().decode().split()
        if ready != ["READY", str(ESPEAK_RATE)]:
            raise MemoryTalkerError(f"espeak-ng initialisation failed ({ready!r}: "
                                    f"{self._stderr()})")
        atexit.register(self.close)

    def _stderr(self) -> str:
        self._err.seek(0)
        return self._err.read().decode("utf-8", "replace").strip()[-300:]

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
                self.proc.wait(timeout=5)
            except Exception:  # noqa: BLE001 - best effort at exit
                self.proc.kill()

    @classmethod
    def get(cls) -> "_Espeak":
        with cls._lock:
            if (cls._instance is None or cls._instance_pid != os.getpid()
                    or cls._instance.proc.poll() is not None):
                cls._instance = cls()
                cls._instance_pid = os.getpid()
            return cls._instance

    def synth(self, text: str, voice: str, pitch: float, speed: float
              ) -> tuple[np.ndarray, list[tuple[str, float, float]]]:
        """(int16 samples at 22,050 Hz, raw phones with times in seconds); deterministic."""
        req = json.dumps({"text": text, "voice": voice, "rate": int(round(speed)),
                          "pitch": int(round(pitch)), "seed": _SEED})
        with self._lock:
            try:
                self.proc.stdin.write(req.encode() + b"\n")
                self.proc.stdin.flush()
                hdr = json.loads(self.proc.stdout.readline())
                audio = self.proc.stdout.read(hdr["nbytes"]) if hdr["nbytes"] else b""
            except (OSError, ValueError) as err:
                raise MemoryTalkerError(f"the espeak-ng helper process failed: {err} "
                                        f"{self._stderr()}") from err
        if hdr["error"] == "voice":
            raise MemoryTalkerError(f"espeak-ng has no voice {voice!r} (see espeak-ng --voices)")
        if hdr["error"]:
            raise MemoryTalkerError(f"espeak-ng failed to synthesise {text!r} ({hdr['error']})")
        wav = np.frombuffer(audio, dtype=np.int16).copy()
        n = len(wav)
        starts = [(name, int(s)) for name, s in hdr["events"]]
        raw: list[tuple[str, float, float]] = []
        for k, (name, s) in enumerate(starts):
            e = starts[k + 1][1] if k + 1 < len(starts) else n
            s, e = min(s, n), min(max(e, s), n)
            if e > s:
                raw.append((name, s / ESPEAK_RATE, e / ESPEAK_RATE))
        return wav, raw


def _synth_espeak(text: str, spec: VoiceSpec) -> tuple[np.ndarray, list[tuple[str, float, float]]]:
    from scipy.signal import resample_poly

    wav22, raw = _Espeak.get().synth(text, spec.voice, spec.pitch, spec.speed)
    wav = resample_poly(wav22.astype(np.float64) / 32768.0, 320, 441)
    return wav, raw


# ----------------------------------------------------------------------------- flite
_PSDUR = re.compile(r"([A-Za-z_#0-9]+):([0-9]*\.?[0-9]+)")


def _flite_binary() -> str:
    exe = shutil.which("flite")
    if exe is None:
        raise MemoryTalkerError("flite is not installed: install the Debian package flite "
                                "(apt-get install flite)")
    return exe


def _synth_flite(text: str, spec: VoiceSpec) -> tuple[np.ndarray, list[tuple[str, float, float]]]:
    import soundfile as sf
    from scipy.signal import resample_poly

    if spec.voice not in FLITE_VOICES:
        raise MemoryTalkerError(f"flite voice {spec.voice!r} is not supported; use one of "
                                f"{sorted(FLITE_VOICES)}")
    factor = 2.0 ** ((spec.pitch - 50.0) / 100.0)
    stretch = DEFAULT_SPEED / spec.speed
    f0 = FLITE_VOICES[spec.voice]
    resample = f0 is None and abs(factor - 1.0) > 1e-6
    if resample:
        frac = Fraction(factor).limit_denominator(100)   # play frac times faster
        stretch *= float(frac)
    cmd = [_flite_binary(), "-voice", spec.voice, "--setf", f"duration_stretch={stretch:.6f}"]
    if f0 is not None:
        cmd += ["--setf", f"int_f0_target_mean={f0 * factor:.3f}"]
    with tempfile.TemporaryDirectory(prefix="mt_flite_") as tmp:
        out = os.path.join(tmp, "a.wav")
        proc = subprocess.run(cmd + ["-psdur", "-t", text, "-o", out],
                              capture_output=True, text=True, timeout=120)
        if proc.returncode != 0 or not os.path.exists(out):
            raise MemoryTalkerError(f"flite failed on {text!r}: {proc.stderr.strip()[:300]}")
        wav, sr = sf.read(out, dtype="float64")
    if sr != SAMPLE_RATE:
        raise MemoryTalkerError(f"flite voice {spec.voice!r} wrote {sr} Hz audio, expected 16 kHz")
    raw: list[tuple[str, float, float]] = []
    prev = 0.0
    for sym, end in _PSDUR.findall(proc.stdout):
        end = float(end)
        raw.append((sym, prev, end))
        prev = end
    time_scale = 1.0
    if resample:
        wav = resample_poly(wav, frac.denominator, frac.numerator)
        time_scale = frac.denominator / frac.numerator
    dur = len(wav) / SAMPLE_RATE
    raw = [(s, min(a * time_scale, dur), min(b * time_scale, dur)) for s, a, b in raw]
    if raw:  # flite's last end time drifts a few ms from the wav length: let it end there
        raw[-1] = (raw[-1][0], raw[-1][1], dur)
    raw = [r for r in raw if r[2] > r[1]]
    return wav, raw


# ----------------------------------------------------------------------------- common
def active_rms(wav: np.ndarray, sr: int = SAMPLE_RATE, floor_db: float = 35.0) -> float:
    """RMS over the 20 ms frames within ``floor_db`` of the loudest frame (linear units)."""
    hop = int(0.02 * sr)
    n = len(wav) // hop
    if n == 0:
        return float(np.sqrt(np.mean(np.square(wav)))) if len(wav) else 0.0
    frames = np.asarray(wav[: n * hop], np.float64).reshape(n, hop)
    power = np.mean(frames ** 2, axis=1)
    if power.max() <= 0:
        return 0.0
    active = power >= power.max() * 10.0 ** (-floor_db / 10.0)
    return float(np.sqrt(power[active].mean()))


def level_dbfs(amplitude: float) -> float:
    """Target active-speech RMS (dBFS) for an amplitude knob value."""
    return REF_DBFS + 20.0 * np.log10(amplitude / 100.0)


def synthesize(text: str, voice: VoiceSpec = VoiceSpec()) -> Utterance:
    """Speak ``text`` with ``voice``; 16 kHz float32 audio with raw and inventory phone times.

    Raises ``MemoryTalkerError`` if the engine is missing (naming its Debian package), the
    voice is unknown, the text is empty or the engine produced no audio.
    """
    if not text or not text.strip():
        raise MemoryTalkerError("synthesize: empty text")
    if voice.engine == "espeak":
        wav, raw = _synth_espeak(text, voice)
    else:
        wav, raw = _synth_flite(text, voice)
    if len(wav) == 0 or not raw:
        raise MemoryTalkerError(f"{voice.engine} produced no audio for {text!r}")
    rms = active_rms(wav)
    if rms > 0:
        wav = wav * (10.0 ** (level_dbfs(voice.amplitude) / 20.0) / rms)
    peak = float(np.max(np.abs(wav)))
    if peak > 1.0:
        log.warning("amplitude %.0f clips %s (peak %.2f); clipping", voice.amplitude, voice, peak)
        wav = np.clip(wav, -1.0, 1.0)
    phones = map_phones(raw, voice.engine)
    return Utterance(wav=wav.astype(np.float32), raw_phones=raw, phones=phones, text=text,
                     voice=voice)
