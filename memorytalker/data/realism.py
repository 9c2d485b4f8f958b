"""Recording realism for synthetic speech: silences, breaths, rooms, noise, microphones, codecs.

The synthetic corpus applies these to its **training** utterances (never to val/test), so that
the phone head and the style encoder meet speech as people record it, while the ground truth
stays exact. Everything is driven by a ``numpy.random.Generator``: the same generator state
gives the same bytes.

- :func:`pad_silence`: leading and trailing silence of varying length (phone times shift with
  the lead; the added time is ``sil``, so the face keeps its mouth closed), optionally with an
  inhalation **breath** (band-passed noise with a smooth envelope, 12-22 dB below the speech,
  ending shortly before the first phone; also ``sil``: no lip motion).
- :func:`record`: a random chain, each step with its own probability and recorded in the
  returned dict: **room** (synthetic impulse response: a direct path, a few early reflections
  and exponentially decaying noise with RT60 0.15-0.8 s), **noise** (white, pink, brown,
  hum, babble-like speech-shaped noise) at 5-30 dB SNR to the active speech level,
  **microphone band limits** (high-pass 80-300 Hz, low-pass 3.4-7.5 kHz), **level changes**
  (a gain of -6..+6 dB and a slow drift of up to +-3 dB) and **codec artefacts** (mp3, aac,
  AMR-NB or G.726 round trips through ffmpeg, realigned to the input).

All audio is (N,) float at 16 kHz; outputs keep the input length (reverb tails are cut).
"""

from __future__ import annotations

import subprocess
from typing import Any

import numpy as np
from scipy.signal import butter, fftconvolve, sosfilt

from memorytalker.errors import MemoryTalkerError
from memorytalker.media.audio import SAMPLE_RATE
from memorytalker.media.ffmpeg import ffmpeg_exe
from memorytalker.phonetics.phones import fill_silence

from .speech import active_rms

NOISE_KINDS = ("white", "pink", "brown", "hum", "babble")
CODECS: dict[str, tuple[list[str], str, int]] = {
    # name: (encoder args, container, sample rate of the codec)
    "mp3-16k": (["-c:a", "libmp3lame", "-b:a", "16k"], "mp3", 16000),
    "mp3-32k": (["-c:a", "libmp3lame", "-b:a", "32k"], "mp3", 16000),
    "aac-24k": (["-c:a", "aac", "-b:a", "24k"], "adts", 16000),
    "amr-nb": (["-c:a", "libopencore_amrnb", "-b:a", "7.95k"], "amr", 8000),
    "g726-24k": (["-c:a", "g726", "-b:a", "24k"], "wav", 8000),
}
"""Codec round trips: (ffmpeg encoder options, container, codec sample rate)."""

P_ROOM, P_NOISE, P_BAND, P_LEVEL, P_CODEC = 0.5, 0.6, 0.4, 0.7, 0.25


# ------------------------------------------------------------------------------ silences
def breath(n: int, rng: np.random.Generator, sr: int = SAMPLE_RATE) -> np.ndarray:
    """An inhalation, (n,) float64 with unit RMS: band-passed noise (300-3500 Hz, a soft
    resonance at 1-2 kHz) under a raised-cosine envelope with a faster attack than decay."""
    x = rng.standard_normal(n + 512)
    x = sosfilt(butter(2, [300, 3500], btype="bandpass", fs=sr, output="sos"), x)
    f = rng.uniform(1000, 2000)
    x = x + 0.6 * sosfilt(butter(1, [0.85 * f, 1.15 * f], btype="bandpass", fs=sr, output="sos"), x)
    x = x[512:]
    t = np.linspace(0.0, 1.0, n)
    peak = rng.uniform(0.3, 0.5)
    env = np.where(t < peak, np.sin(0.5 * np.pi * t / peak), np.cos(0.5 * np.pi * (t - peak) / (1 - peak)))
    y = x * env ** 2
    return y / (np.sqrt(np.mean(y ** 2)) + 1e-12)


def pad_silence(wav: np.ndarray, phones: list[tuple[str, float, float]], rng: np.random.Generator,
                *, lead: tuple[float, float] = (0.05, 1.2), trail: tuple[float, float] = (0.05, 0.8),
                p_breath: float = 0.5, sr: int = SAMPLE_RATE
                ) -> tuple[np.ndarray, list[tuple[str, float, float]], dict[str, Any]]:
    """Add ``U(lead)`` s of silence before and ``U(trail)`` s after (a breath in the lead with
    probability ``p_breath`` when it is long enough). Returns (wav, phones, record)."""
    lead_s = float(rng.uniform(*lead))
    trail_s = float(rng.uniform(*trail))
    n_lead, n_trail = int(round(lead_s * sr)), int(round(trail_s * sr))
    out = np.concatenate([np.zeros(n_lead), np.asarray(wav, np.float64), np.zeros(n_trail)])
    rec: dict[str, Any] = {"lead_silence_s": round(n_lead / sr, 6),
                           "trail_silence_s": round(n_trail / sr, 6)}
    first_phone = next((s for p, s, _ in phones if p != "sil"), 0.0)
    room = lead_s + first_phone  # silence before the first phone
    if rng.uniform() < p_breath and room > 0.45:
        dur = float(rng.uniform(0.25, min(0.55, room - 0.15)))
        end = room - float(rng.uniform(0.05, min(0.2, room - dur - 0.05)))
        level_db = float(rng.uniform(-22.0, -12.0))
        b = breath(int(round(dur * sr)), rng, sr) * active_rms(wav, sr) * 10 ** (level_db / 20)
        i0 = int(round((end - dur) * sr))
        out[i0:i0 + len(b)] += b
        rec["breath"] = {"start_s": round(i0 / sr, 6), "duration_s": round(len(b) / sr, 6),
                         "level_db": round(level_db, 3)}
    shift = n_lead / sr
    moved = fill_silence([(p, s + shift, e + shift) for p, s, e in phones], len(out) / sr)
    return out, moved, rec


# ------------------------------------------------------------------------------ the chain
def room_ir(rng: np.random.Generator, rt60: float, sr: int = SAMPLE_RATE) -> np.ndarray:
    """Synthetic room impulse response, unit direct path: early reflections + a decaying tail."""
    n = int(rt60 * sr)
    t = np.arange(n) / sr
    ir = np.zeros(n)
    ir[0] = 1.0
    for _ in range(6):  # early reflections 3-40 ms
        k = int(rng.uniform(0.003, 0.04) * sr)
        if k < n:
            ir[k] += rng.uniform(-0.6, 0.6)
    tail = rng.standard_normal(n) * np.exp(-6.9 * t / rt60) * (t > 0.005)
    drr_db = rng.uniform(0.0, 12.0)  # direct-to-reverberant ratio
    tail *= np.sqrt(1.0 / (np.sum(tail ** 2) + 1e-12)) * 10 ** (-drr_db / 20)
    return ir + tail


def noise(kind: str, n: int, rng: np.random.Generator, sr: int = SAMPLE_RATE) -> np.ndarray:
    """(n,) float64 unit-RMS noise of one of :data:`NOISE_KINDS`."""
    if kind == "hum":
        t = np.arange(n) / sr
        f0 = rng.choice([50.0, 60.0])
        x = sum(rng.uniform(0.2, 1.0) / h * np.sin(2 * np.pi * f0 * h * t + rng.uniform(0, 6.3))
                for h in range(1, 8))
        x = x + 0.1 * rng.standard_normal(n)
    else:
        white = rng.standard_normal(n)
        if kind == "white":
            x = white
        else:
            spec = np.fft.rfft(white)
            f = np.maximum(np.fft.rfftfreq(n, 1.0 / sr), 20.0)
            if kind == "pink":
                spec /= np.sqrt(f)
            elif kind == "brown":
                spec /= f
            else:  # babble-like: speech-shaped spectrum, syllable-rate modulation
                spec *= np.exp(-0.5 * (np.log(f / 500.0) / 0.8) ** 2)
            x = np.fft.irfft(spec, n=n)
            if kind == "babble":
                t = np.arange(n) / sr
                mod = sum(np.sin(2 * np.pi * rng.uniform(2.5, 6.0) * t + rng.uniform(0, 6.3))
                          for _ in range(4))
                x *= 1.0 + 0.5 * mod / 4
    return x / (np.sqrt(np.mean(x ** 2)) + 1e-12)


def codec_roundtrip(wav: np.ndarray, codec: str, sr: int = SAMPLE_RATE) -> np.ndarray:
    """Encode ``wav`` with ``codec`` (:data:`CODECS`) through ffmpeg and decode it back to
    ``sr``; the result is realigned to the input (codec delay removed) and has its length."""
    args, fmt, rate = CODECS[codec]
    pcm = (np.clip(wav, -1.0, 1.0) * 32767.0).astype("<i2").tobytes()
    exe = ffmpeg_exe()
    common = ["-hide_banner", "-loglevel", "error", "-nostdin"]
    enc = subprocess.run([exe, *common, "-f", "s16le", "-ar", str(sr), "-ac", "1", "-i", "pipe:0",
                          "-ar", str(rate), *args, "-fflags", "+bitexact", "-flags:a", "+bitexact",
                          "-f", fmt, "pipe:1"], input=pcm, capture_output=True, timeout=120)
    if enc.returncode != 0:
        raise MemoryTalkerError(f"ffmpeg could not encode {codec}: {enc.stderr.decode()[-300:]}")
    dec = subprocess.run([exe, *common, "-i", "pipe:0", "-f", "s16le", "-ar", str(sr),
                          "-ac", "1", "pipe:1"], input=enc.stdout, capture_output=True, timeout=120)
    if dec.returncode != 0:
        raise MemoryTalkerError(f"ffmpeg could not decode {codec}: {dec.stderr.decode()[-300:]}")
    y = np.frombuffer(dec.stdout, dtype="<i2").astype(np.float64) / 32767.0
    return _realign(y, np.asarray(wav, np.float64))


def _realign(y: np.ndarray, ref: np.ndarray, max_lag: int = 4000) -> np.ndarray:
    """``y`` shifted by the lag (|lag| <= max_lag samples) that best matches ``ref``, cut or
    zero-padded to ``len(ref)``."""
    n = len(ref)
    m = min(len(y), n + max_lag)
    size = 1 << int(np.ceil(np.log2(n + m)))
    corr = np.fft.irfft(np.fft.rfft(y[:m], size) * np.conj(np.fft.rfft(ref, size)), size)
    lags = np.concatenate([corr[:max_lag + 1], corr[-max_lag:]])
    k = int(np.argmax(lags))
    lag = k if k <= max_lag else k - len(lags)
    out = np.zeros(n)
    if lag >= 0:
        seg = y[lag:lag + n]
        out[:len(seg)] = seg
    else:
        seg = y[:n + lag]
        out[-lag:-lag + len(seg)] = seg
    return out


def _butter(x: np.ndarray, kind: str, freq: float, sr: int) -> np.ndarray:
    return sosfilt(butter(4, freq, btype=kind, fs=sr, output="sos"), x)


def record(wav: np.ndarray, rng: np.random.Generator, sr: int = SAMPLE_RATE,
           codecs: bool = True) -> tuple[np.ndarray, dict[str, Any]]:
    """Pass clean speech through a random room / noise / microphone / level / codec chain.

    Returns (N,) float32 in [-1, 1] of the input length and a dict of what was applied
    (``room_rt60_s``, ``drr``, ``noise``, ``snr_db``, ``band_hz``, ``gain_db``, ``drift_db``,
    ``codec``; absent keys: step not taken). ``codecs=False`` skips the ffmpeg step.
    """
    x = np.asarray(wav, np.float64)
    n = len(x)
    rec: dict[str, Any] = {}
    speech_rms = active_rms(x, sr)
    # every draw is taken whatever the branch, so one step's choice never shifts the others
    u = rng.uniform(size=5)
    rt60 = float(rng.uniform(0.15, 0.8))
    room_seed = int(rng.integers(2 ** 31))
    kind = str(NOISE_KINDS[int(rng.integers(len(NOISE_KINDS)))])
    snr = float(rng.uniform(5.0, 30.0))
    noise_seed = int(rng.integers(2 ** 31))
    hp, lp = float(rng.uniform(80, 300)), float(rng.choice([3400.0, 4000.0, 5500.0, 7500.0]))
    gain, drift, drift_hz = float(rng.uniform(-6, 6)), float(rng.uniform(-3, 3)), float(rng.uniform(0.05, 0.4))
    codec = str(list(CODECS)[int(rng.integers(len(CODECS)))])
    if u[0] < P_ROOM:
        x = fftconvolve(x, room_ir(np.random.default_rng(room_seed), rt60, sr))[:n]
        x *= speech_rms / (active_rms(x, sr) + 1e-12)
        rec["room_rt60_s"] = round(rt60, 4)
    if u[1] < P_NOISE:
        x = x + noise(kind, n, np.random.default_rng(noise_seed), sr) * speech_rms * 10 ** (-snr / 20)
        rec["noise"], rec["snr_db"] = kind, round(snr, 3)
    if u[2] < P_BAND:
        x = _butter(_butter(x, "highpass", hp, sr), "lowpass", lp, sr)
        rec["band_hz"] = [round(hp, 1), lp]
    if u[3] < P_LEVEL:
        t = np.arange(n) / sr
        x = x * 10 ** ((gain + drift * np.sin(2 * np.pi * drift_hz * t)) / 20)
        rec["gain_db"], rec["drift_db"] = round(gain, 3), round(drift, 3)
    if codecs and u[4] < P_CODEC:
        x = codec_roundtrip(x, codec, sr)
        rec["codec"] = codec
    return np.clip(x, -1.0, 1.0).astype(np.float32), rec
