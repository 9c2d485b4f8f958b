"""Speech synthesis with phone timings: espeak-ng (ctypes, exact), flite and Festival.

- **espeak**: ``libespeak-ng.so.1`` through ctypes in synchronous mode with phoneme events.
  Each ``espeakEVENT_PHONEME`` carries the sample index (22,050 Hz) where the phone starts,
  exact to the sample. Voices are an accent with an optional variant (``"en-gb-x-rp+Annie"``,
  see :mod:`memorytalker.data.voices`). Debian package ``espeak-ng``. The library runs in a
  small helper process that forks a pristine copy per utterance, so the output depends on
  the request only (the library itself carries random state from call to call).
- **flite**: ``flite -voice V -t TEXT -o WAV -psdur`` writes audio (``kal``: 8 kHz, the
  others 16 kHz) and prints ARPAbet phones with end times (1-4 ms drift; the diphone voices
  ``kal``/``kal16`` cut the final pause short, so the last phone ends with the audio).
  Debian package ``flite``. Speed is flite's ``duration_stretch``; pitch is
  ``int_f0_target_mean`` where the voice has f0 targets.
- **festival**: ``festival --batch`` with a Scheme script that synthesises every text of a
  request and saves each wave and its ``Segment`` relation (phone end times from the
  synthesiser itself: diphone voices ``kal_diphone``/``ked_diphone`` from Debian
  ``festvox-kallpc16k``/``festvox-kdlpc16k``, the statistical ``cmu_us_slt_arctic_hts`` from
  ``festvox-us-slt-hts``). One process serves many texts (:func:`synthesize_many`). Speed is
  ``Duration_Stretch`` (HTS: the engine's ``-r`` rate); pitch is ``int_lr_params``'s target
  mean for the diphone voices.

Knobs shared by every engine (:class:`VoiceSpec`):

- ``pitch`` where the engine has no f0 control (flite ``rms``, Festival HTS) and ``formant``
  always are realised by honest resampling: the voice is synthesised ``r`` times slower and
  played ``r`` times faster, so f0 and formants move by ``r`` and the duration is as asked;
  phone times scale by the same factor. ``formant`` is thus a vocal-tract size factor.
- ``effort_tilt``: spectral tilt in dB, ``gain(f) = tilt * clip(log2(f / 1 kHz), -2, 2) / 2``
  (louder, pressed voices are brighter), applied in the frequency domain.
- ``amplitude`` (loudness): every utterance is scaled so that its active-speech RMS level is
  ``REF_DBFS + 20*log10(amplitude/100)`` dBFS (active = 20 ms frames within 35 dB of the
  loudest one). This makes the knob a calibrated, audible loudness independent of the voice.
"""

from __future__ import annotations

import atexit
import ctypes
import json
import logging
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import IO, cast

import numpy as np
import soundfile as sf

from memorytalker.errors import MemoryTalkerError
from memorytalker.media.audio import SAMPLE_RATE
from memorytalker.phonetics.phones import fill_silence, map_phones

log = logging.getLogger(__name__)

ESPEAK_RATE = 22050
REF_DBFS = -27.0
"""Active-speech RMS level in dBFS at ``amplitude == 100``."""
FLITE_VOICES: dict[str, float | None] = {"slt": 170.0, "awb": 127.0, "rms": None,
                                         "kal": 105.0, "kal16": 105.0}
"""flite voices with their f0 target mean in Hz (None: the voice ignores f0 targets)."""
FESTIVAL_VOICES: dict[str, tuple[float, float] | None] = {
    "kal_diphone": (105.0, 14.0), "ked_diphone": (105.0, 15.0), "cmu_us_slt_arctic_hts": None}
"""Festival voices with their ``int_lr_params`` target f0 (mean, std) in Hz (None: HTS, no
f0 targets). Debian packages festvox-kallpc16k, festvox-kdlpc16k, festvox-us-slt-hts."""
ENGINES = ("espeak", "flite", "festival")
DEFAULT_SPEED = 175.0
FORMANT_RANGE = (0.8, 1.25)


@dataclass(frozen=True)
class VoiceSpec:
    """One synthetic voice.

    engine: ``"espeak"``, ``"flite"`` or ``"festival"``.
    voice: espeak accent with optional variant (``"en-us+m3"``, ``"en-gb-x-rp+Annie"``), flite
        voice (:data:`FLITE_VOICES`) or Festival voice (:data:`FESTIVAL_VOICES`).
    pitch: 0..100, 50 = the voice's own pitch. espeak: its base-pitch parameter; flite and
        Festival: f0 factor ``2 ** ((pitch - 50) / 100)`` (x0.71 .. x1.41).
    speed: words per minute, 175 = normal (espeak rate; flite ``duration_stretch`` and
        Festival ``Duration_Stretch`` = 175/speed).
    amplitude: loudness, 100 = ``REF_DBFS`` active RMS; +6 dB per doubling.
    formant: vocal-tract size factor (formants and f0 times ``formant``), 1 = the voice's own.
    effort_tilt: spectral tilt in dB (see the module docstring), 0 = none.
    """

    engine: str = "espeak"
    voice: str = "en-us"
    pitch: float = 50.0
    speed: float = DEFAULT_SPEED
    amplitude: float = 100.0
    formant: float = 1.0
    effort_tilt: float = 0.0

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise MemoryTalkerError(f"VoiceSpec.engine must be one of {ENGINES}, not {self.engine!r}")
        if not 0.0 <= self.pitch <= 100.0:
            raise MemoryTalkerError(f"VoiceSpec.pitch must be in 0..100, not {self.pitch}")
        if not 80.0 <= self.speed <= 450.0:
            raise MemoryTalkerError(f"VoiceSpec.speed must be in 80..450 words/min, not {self.speed}")
        if not 1.0 <= self.amplitude <= 400.0:
            raise MemoryTalkerError(f"VoiceSpec.amplitude must be in 1..400, not {self.amplitude}")
        if not FORMANT_RANGE[0] <= self.formant <= FORMANT_RANGE[1]:
            raise MemoryTalkerError(f"VoiceSpec.formant must be in {FORMANT_RANGE[0]}..{FORMANT_RANGE[1]}, "
                                    f"not {self.formant}")
        if not -12.0 <= self.effort_tilt <= 12.0:
            raise MemoryTalkerError(f"VoiceSpec.effort_tilt must be in -12..12 dB, not {self.effort_tilt}")

    @property
    def pitch_factor(self) -> float:
        """f0 factor of the pitch knob for engines that take f0 in Hz: ``2 ** ((pitch-50)/100)``."""
        return 2.0 ** ((self.pitch - 50.0) / 100.0)


@dataclass(frozen=True)
class Utterance:
    """Synthesised speech.

    wav: (N,) float32 at 16 kHz in [-1, 1].
    raw_phones: ``[(engine_symbol, start_s, end_s)]`` as the engine reported them.
    phones: ``[(inventory_phone, start_s, end_s)]`` (see :mod:`memorytalker.phonetics.phones`),
        covering ``0 .. duration`` without holes (``sil`` where the engine reported nothing).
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

    _instance: _Espeak | None = None
    _instance_pid = -1
    _lock = threading.Lock()

    def __init__(self) -> None:
        try:
            ctypes.CDLL("libespeak-ng.so.1")
        except OSError as err:
            raise MemoryTalkerError(
                "espeak-ng is not installed (libespeak-ng.so.1 not found): install the Debian "
                "package espeak-ng (apt-get install espeak-ng)") from err
        self._err = tempfile.TemporaryFile()
        self.proc = subprocess.Popen([sys.executable, "-S", "-c", _ZYGOTE], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self._err)
        # the two pipes (Popen types them Optional; with PIPE they are always there)
        self._stdin: IO[bytes] = cast(IO[bytes], self.proc.stdin)
        self._stdout: IO[bytes] = cast(IO[bytes], self.proc.stdout)
        ready = self._stdout.readline().decode().split()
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
                self._stdin.close()
                self.proc.wait(timeout=5)
            except Exception:  # noqa: BLE001 - best effort at exit
                self.proc.kill()

    @classmethod
    def get(cls) -> _Espeak:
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
                self._stdin.write(req.encode() + b"\n")
                self._stdin.flush()
                hdr = json.loads(self._stdout.readline())
                audio = self._stdout.read(hdr["nbytes"]) if hdr["nbytes"] else b""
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


def _synth_espeak(text: str, spec: VoiceSpec, stretch: float
                  ) -> tuple[np.ndarray, int, list[tuple[str, float, float]]]:
    wav22, raw = _Espeak.get().synth(text, spec.voice, spec.pitch,
                                     float(np.clip(spec.speed / stretch, 80.0, 450.0)))
    return wav22.astype(np.float64) / 32768.0, ESPEAK_RATE, raw


# ----------------------------------------------------------------------------- flite
_PSDUR = re.compile(r"([A-Za-z_#0-9]+):([0-9]*\.?[0-9]+)")


def _binary(name: str, package: str) -> str:
    exe = shutil.which(name)
    if exe is None:
        raise MemoryTalkerError(f"{name} is not installed: install the Debian package {package} "
                                f"(apt-get install {package})")
    return exe


def _check_voice(table: dict, engine: str, voice: str) -> None:
    if voice not in table:
        raise MemoryTalkerError(f"{engine} voice {voice!r} is not supported; use one of {sorted(table)}")


def _synth_flite(text: str, spec: VoiceSpec, stretch: float
                 ) -> tuple[np.ndarray, int, list[tuple[str, float, float]]]:
    _check_voice(FLITE_VOICES, "flite", spec.voice)
    f0 = FLITE_VOICES[spec.voice]
    cmd = [_binary("flite", "flite"), "-voice", spec.voice,
           "--setf", f"duration_stretch={DEFAULT_SPEED / spec.speed * stretch:.6f}"]
    if f0 is not None:
        cmd += ["--setf", f"int_f0_target_mean={f0 * spec.pitch_factor:.3f}"]
    with tempfile.TemporaryDirectory(prefix="mt_flite_") as tmp:
        out = os.path.join(tmp, "a.wav")
        proc = subprocess.run(cmd + ["-psdur", "-t", text, "-o", out],
                              capture_output=True, text=True, timeout=120)
        if proc.returncode != 0 or not os.path.exists(out):
            raise MemoryTalkerError(f"flite failed on {text!r}: {proc.stderr.strip()[:300]}")
        wav, sr = sf.read(out, dtype="float64")
    raw: list[tuple[str, float, float]] = []
    prev = 0.0
    for sym, end in _PSDUR.findall(proc.stdout):
        end = float(end)
        raw.append((sym, prev, end))
        prev = end
    return wav, int(sr), raw


# ----------------------------------------------------------------------------- festival
def _scheme_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _synth_festival_many(texts: Sequence[str], spec: VoiceSpec, stretch: float
                         ) -> list[tuple[np.ndarray, int, list[tuple[str, float, float]]]]:
    """One ``festival --batch`` process for all ``texts``; (wav, sr, raw phones) each."""
    _check_voice(FESTIVAL_VOICES, "festival", spec.voice)
    exe = _binary("festival", "festival")
    f0 = FESTIVAL_VOICES[spec.voice]
    lines = [f"(voice_{spec.voice})"]
    rate = DEFAULT_SPEED / spec.speed * stretch
    if f0 is None:  # HTS: the engine's own speed rate; segments are re-timed from its output
        lines.append(f"(set! hts_engine_params (append hts_engine_params (list '(\"-r\" {1.0 / rate:.6f}))))")
    else:
        mean, std = f0[0] * spec.pitch_factor, f0[1] * spec.pitch_factor
        lines.append(f"(Parameter.set 'Duration_Stretch {rate:.6f})")
        lines.append(f"(set! int_lr_params '((target_f0_mean {mean:.3f}) (target_f0_std {std:.3f}) "
                     "(model_f0_mean 170) (model_f0_std 34)))")
    with tempfile.TemporaryDirectory(prefix="mt_festival_") as tmp:
        for i, text in enumerate(texts):  # (Utterance Text X) takes X unevaluated: a literal
            lines.append(f"(set! mt_utt (utt.synth (Utterance Text {_scheme_string(text)})))")
            lines.append(f"(utt.save.wave mt_utt {_scheme_string(os.path.join(tmp, f'{i}.wav'))} 'riff)")
            lines.append(f"(utt.save.segs mt_utt {_scheme_string(os.path.join(tmp, f'{i}.segs'))})")
        script = os.path.join(tmp, "say.scm")
        with open(script, "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines) + "\n")
        proc = subprocess.run([exe, "--batch", script], capture_output=True, text=True,
                              timeout=60 + 30 * len(texts))
        out = []
        for i, text in enumerate(texts):
            wav_path, seg_path = os.path.join(tmp, f"{i}.wav"), os.path.join(tmp, f"{i}.segs")
            if proc.returncode != 0 or not (os.path.exists(wav_path) and os.path.exists(seg_path)):
                raise MemoryTalkerError(f"festival voice {spec.voice!r} failed on {text!r}: "
                                        f"{(proc.stderr or proc.stdout).strip()[-300:]}")
            wav, sr = sf.read(wav_path, dtype="float64")
            out.append((wav, int(sr), _read_segs(seg_path)))
    return out


def _read_segs(path: str) -> list[tuple[str, float, float]]:
    """Phones ``[(symbol, start_s, end_s)]`` from a Festival xlabel file (``end 100 name``)."""
    raw: list[tuple[str, float, float]] = []
    prev = 0.0
    with open(path, encoding="utf-8") as fh:
        body = fh.read().split("#", 1)[-1]
    for line in body.splitlines():
        parts = line.split()
        if len(parts) >= 3:
            end = float(parts[0])
            raw.append((parts[2], prev, end))
            prev = end
    return raw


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


def apply_tilt(wav: np.ndarray, tilt_db: float, sr: int = SAMPLE_RATE) -> np.ndarray:
    """Spectral tilt: ``gain_dB(f) = tilt_db * clip(log2(f / 1000), -2, 2) / 2``, (N,) float64."""
    if not tilt_db:
        return np.asarray(wav, np.float64)
    spec = np.fft.rfft(np.asarray(wav, np.float64))
    f = np.fft.rfftfreq(len(wav), 1.0 / sr)
    octaves = np.clip(np.log2(np.maximum(f, 1.0) / 1000.0), -2.0, 2.0)
    return np.fft.irfft(spec * 10.0 ** (tilt_db * octaves / 2.0 / 20.0), n=len(wav))


def _finish(text: str, voice: VoiceSpec, wav: np.ndarray, sr: int,
            raw: list[tuple[str, float, float]], speedup: Fraction) -> Utterance:
    """Engine output -> 16 kHz, played ``speedup`` times faster, tilted, loudness-normalised."""
    ratio = Fraction(SAMPLE_RATE, int(sr)) / speedup       # output samples per input sample
    if ratio != 1:
        # here, not at the top: scipy.signal takes ~1 s to import, and the studio imports this
        # module (the lip-sync check) at start-up
        from scipy.signal import resample_poly

        wav = resample_poly(np.asarray(wav, np.float64), ratio.numerator, ratio.denominator)
    time_scale = 1.0 / float(speedup)
    dur = len(wav) / SAMPLE_RATE
    raw = [(sym, min(a * time_scale, dur), min(b * time_scale, dur)) for sym, a, b in raw]
    if raw and voice.engine != "espeak":  # last end time drifts a few ms (or more) from the wav
        raw[-1] = (raw[-1][0], raw[-1][1], dur)
    raw = [r for r in raw if r[2] > r[1]]
    if len(wav) == 0 or not raw:
        raise MemoryTalkerError(f"{voice.engine} produced no audio for {text!r}")
    wav = apply_tilt(wav, voice.effort_tilt)
    rms = active_rms(wav)
    if rms > 0:
        wav = wav * (10.0 ** (level_dbfs(voice.amplitude) / 20.0) / rms)
    peak = float(np.max(np.abs(wav)))
    if peak > 1.0:
        log.warning("amplitude %.0f clips %s (peak %.2f); clipping", voice.amplitude, voice, peak)
        wav = np.clip(wav, -1.0, 1.0)
    phones = fill_silence(map_phones(raw, voice.engine), len(wav) / SAMPLE_RATE)
    return Utterance(wav=wav.astype(np.float32), raw_phones=raw, phones=phones, text=text,
                     voice=voice)


def _speedup(voice: VoiceSpec) -> Fraction:
    """How many times faster than synthesised the audio is played (pitch/formant by resampling)."""
    factor = voice.formant
    no_f0 = (voice.engine == "flite" and FLITE_VOICES.get(voice.voice, 0.0) is None) or \
        (voice.engine == "festival" and FESTIVAL_VOICES.get(voice.voice, 0.0) is None)
    if no_f0:
        factor *= voice.pitch_factor
    return Fraction(factor).limit_denominator(100)


def synthesize_many(texts: Sequence[str], voice: VoiceSpec = VoiceSpec()) -> list[Utterance]:
    """Speak each of ``texts`` with ``voice`` (one Festival process for all of them).

    Returns 16 kHz float32 audio with raw and inventory phone times per text. Raises
    ``MemoryTalkerError`` if the engine is missing (naming its Debian package), the voice is
    unknown, a text is empty or the engine produced no audio.
    """
    texts = list(texts)
    for text in texts:
        if not text or not text.strip():
            raise MemoryTalkerError("synthesize: empty text")
    speedup = _speedup(voice)
    stretch = float(speedup)
    if voice.engine == "festival":
        made = _synth_festival_many(texts, voice, stretch) if texts else []
    else:
        fn = _synth_espeak if voice.engine == "espeak" else _synth_flite
        made = [fn(text, voice, stretch) for text in texts]
    return [_finish(text, voice, wav, sr, raw, speedup) for text, (wav, sr, raw) in zip(texts, made, strict=True)]


def synthesize(text: str, voice: VoiceSpec = VoiceSpec()) -> Utterance:
    """Speak ``text`` with ``voice``: :func:`synthesize_many` for one text."""
    return synthesize_many([text], voice)[0]
