"""Audio input: robust loading to 16 kHz mono float32, and the style encoder's log-mel.

Everything here is numpy/scipy/soundfile; containers libsndfile cannot read (m4a, aac, ...)
are decoded by the bundled ffmpeg (:mod:`memorytalker.media.ffmpeg`). No JIT compiler is
involved (librosa's numba kernels compile for ~30 s on first use and keep an on-disk cache
that concurrent processes can corrupt).
"""

from __future__ import annotations

import logging
import math
import os
import struct
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import soundfile as sf

from memorytalker.errors import AudioError
from memorytalker.media.ffmpeg import decode_audio, probe_audio_stream
from memorytalker.utils.files import check_input_file

log = logging.getLogger(__name__)

SAMPLE_RATE = 16000
#: Shortest clip accepted: 100 ms (3 mesh frames at 30 fps; shorter clips carry no speech).
MIN_SECONDS = 0.1
MAX_SECONDS = 600.0
#: Sample rates accepted (Hz): telephone speech (8 kHz) up to studio rates (384 kHz). A file
#: claiming, say, 1 Hz is broken, not slow speech.
MIN_SAMPLE_RATE = 8000
MAX_SAMPLE_RATE = 384000
N_FFT = 400
HOP = 160
N_MELS = 80
AUDIO_SUFFIXES = (".wav", ".flac", ".mp3", ".ogg", ".oga", ".aiff", ".aif")
#: Containers libsndfile may not read, decoded through ffmpeg.
FALLBACK_AUDIO_SUFFIXES = (".mp3", ".m4a", ".aac", ".mp4", ".wma", ".opus", ".webm")


def n_frames_for(num_samples: int, fps: float = 30.0, sr: int = SAMPLE_RATE) -> int:
    """Number of mesh frames for ``num_samples`` audio samples: ``max(1, round(N / sr * fps))``."""
    return max(1, int(round(num_samples / sr * fps)))


def _resample(wav: np.ndarray, sr: int, target: int) -> np.ndarray:
    if sr == target:
        return wav
    # scipy.signal takes 1-2 s to import; the CLI's parser and the studio's window import this
    # module (through model.inference), and resampling is the rare path
    from scipy.signal import resample_poly

    g = math.gcd(int(sr), int(target))
    return resample_poly(wav, target // g, int(sr) // g).astype(np.float32)


def validate_waveform(wav: np.ndarray, sr: int, *, max_seconds: float = MAX_SECONDS,
                      name: str = "audio", channels: int | None = None,
                      min_seconds: float = MIN_SECONDS) -> np.ndarray:
    """Check and convert in-memory audio to (N,) float32 mono at 16 kHz.

    Args:
        wav: (N,) mono or (N, C) channels-last samples, any float or int dtype. The channel
            axis is always the last one (never guessed from the shape); ``channels``, when
            known (a file's header), must match it.
        sr: its sample rate in Hz, ``MIN_SAMPLE_RATE`` .. ``MAX_SAMPLE_RATE``.
        min_seconds: the shortest accepted (a clip to animate: ``MIN_SECONDS``; audio that is
            streamed block by block, e.g. live mode, may pass 0).
    Raises:
        AudioError: empty, NaN/inf samples, a sample rate out of range, shorter than
            ``MIN_SECONDS`` or longer than ``max_seconds``.
    """
    arr = np.asarray(wav)
    if arr.dtype.kind in "iu":  # integer PCM -> [-1, 1]
        arr = arr.astype(np.float32) / float(np.iinfo(arr.dtype).max)
    elif arr.dtype.kind != "f":
        raise AudioError(f"{name}: samples must be numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float32, copy=False)
    if arr.ndim == 2:
        if channels is not None and arr.shape[1] != channels:
            raise AudioError(f"{name}: {arr.shape[1]} channels read, the header says {channels}")
        arr = arr.mean(axis=1)               # (N, C) channels-last: mix the channels down
    elif arr.ndim != 1:
        raise AudioError(f"{name}: expected mono (N,) or multi-channel (N, C) audio, got shape {arr.shape}")
    try:
        rate = float(sr)
    except (TypeError, ValueError):
        rate = float("nan")
    if not (np.isfinite(rate) and rate == int(rate) and MIN_SAMPLE_RATE <= rate <= MAX_SAMPLE_RATE):
        raise AudioError(f"{name}: sample rate {sr} Hz is not usable: speech audio needs "
                         f"{MIN_SAMPLE_RATE}..{MAX_SAMPLE_RATE} Hz")
    _check_duration(arr.size, rate, name, max_seconds, min_seconds)
    bad = int(np.count_nonzero(~np.isfinite(arr)))
    if bad:
        raise AudioError(f"{name}: {bad} of {arr.size} samples are NaN or infinite")
    out = _resample(arr, int(rate), SAMPLE_RATE)
    peak = float(np.abs(out).max()) if out.size else 0.0
    if peak > 1.0:  # float files may exceed full scale; keep the shape, avoid clipping
        out = out / peak
    return np.ascontiguousarray(out, dtype=np.float32)


def _check_duration(n_samples: int, sr: float, name: str, max_seconds: float,
                    min_seconds: float = MIN_SECONDS) -> None:
    if n_samples <= 0:
        raise AudioError(f"{name}: the file holds no audio samples (empty)")
    seconds = n_samples / sr
    if seconds < min_seconds:
        raise AudioError(f"{name}: {seconds * 1000:.1f} ms of audio ({n_samples} samples) is shorter "
                         f"than the minimum of {min_seconds * 1000:.0f} ms")
    if seconds > max_seconds:
        raise AudioError(
            f"{name}: {seconds:.1f} s of audio is longer than the limit of {max_seconds:.0f} s; "
            "split it into shorter clips")


def _wav_declared_frames(path: Path) -> int | None:
    """Sample frames a RIFF/WAVE header declares for its ``data`` chunk (None: not a plain
    WAV, or a streamed one whose header holds no size)."""
    layout = _wav_layout(path)
    return None if layout is None else layout[0]


def _wav_layout(path: Path) -> tuple[int, int] | None:
    """``(declared, room)``: the sample frames a RIFF/WAVE header declares for its ``data``
    chunk, and the frames the bytes from there to the end of the file would hold when they are
    not further chunks (a header that claims less than the file holds); ``room == declared``
    for a consistent file. None: not a plain WAV, or a streamed one whose header holds no size."""
    def chunks_to_end(fh, pos: int, end: int) -> bool:
        """True when the bytes from ``pos`` to ``end`` are well-formed RIFF chunks."""
        while pos + 8 <= end:
            fh.seek(pos)
            head = fh.read(8)
            cid, size = head[:4], struct.unpack("<I", head[4:])[0]
            if not all(32 <= c < 127 for c in cid) or pos + 8 + size > end + 1:
                return False
            pos += 8 + size + size % 2
        return end - pos <= 1

    try:
        with path.open("rb") as fh:
            end = os.fstat(fh.fileno()).st_size
            head = fh.read(12)
            if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"WAVE":
                return None
            block_align = None
            while True:
                chunk = fh.read(8)
                if len(chunk) < 8:
                    return None
                cid, size = chunk[:4], struct.unpack("<I", chunk[4:])[0]
                if cid == b"fmt ":
                    fmt = fh.read(size)
                    if len(fmt) >= 14:
                        block_align = struct.unpack("<H", fmt[12:14])[0]
                    fh.seek(size % 2, 1)
                elif cid == b"data":
                    if not block_align or size in (0, 0xFFFFFFFF):
                        return None
                    start = fh.tell()
                    declared = size // block_align
                    after = start + size + size % 2
                    if end > after + 1 and not chunks_to_end(fh, after, end):
                        return declared, (end - start) // block_align
                    return declared, declared
                else:
                    fh.seek(size + size % 2, 1)
    except (OSError, struct.error):
        return None


def probe_audio(path: str | Path, *, max_seconds: float = MAX_SECONDS):
    """The cheap checks of an audio file, from its header only (milliseconds): it exists, is a
    non-empty regular file that libsndfile can open, with a usable sample rate and duration.

    Returns the file's :class:`AudioFileInfo` (its own rate, channels, length), or None for a
    container only ffmpeg reads (m4a, ...: checked when it is read).
    Raises AudioError. :func:`load_audio` runs it first; the studio runs it before it starts
    a job, so a broken file is refused at once.
    """
    p = check_input_file(path, AudioError, "audio")      # a name too long for any file, a pipe
    if not p.exists():
        raise AudioError(f"{p}: no such file")
    if p.is_dir():
        raise AudioError(f"{p}: is a folder, not an audio file")
    if not p.is_file():
        raise AudioError(f"{p}: not a regular file (a device or a pipe?)")
    if p.stat().st_size == 0:
        raise AudioError(f"{p}: the file is empty (0 bytes)")
    try:
        info = _file_info(sf.info(str(p)))
    except Exception as err:
        # libsndfile reads wav/flac/ogg/mp3 itself; only containers it does not know go to
        # ffmpeg, so a broken .wav fails at once.
        if p.suffix.lower() not in FALLBACK_AUDIO_SUFFIXES:
            raise AudioError(f"{p}: not a readable audio file ({_sndfile_reason(err)})") from err
        return None
    if not MIN_SAMPLE_RATE <= info.sample_rate <= MAX_SAMPLE_RATE:
        raise AudioError(f"{p}: sample rate {info.sample_rate} Hz is not usable: speech audio "
                         f"needs {MIN_SAMPLE_RATE}..{MAX_SAMPLE_RATE} Hz")
    _check_duration(info.frames, info.sample_rate, str(p), max_seconds)
    return info


@dataclass(frozen=True)
class AudioFileInfo:
    """What an audio file holds before :func:`load_audio` converts it: ``sample_rate`` (Hz),
    ``channels``, ``seconds``, ``format`` (libsndfile's name, e.g. "WAV") and ``subtype``
    (e.g. "PCM_16"); 0 / "" where the file does not say."""

    sample_rate: int
    channels: int
    seconds: float
    format: str = ""
    subtype: str = ""
    frames: int = 0                  # samples per channel

    def describe(self) -> str:
        """``"48 kHz stereo -> 16 kHz mono"``: the file's own format and what the model hears."""
        return f"{_rate_text(self.sample_rate)} {_channels_text(self.channels)} -> " \
               f"{_rate_text(SAMPLE_RATE)} mono"


def _rate_text(rate: int) -> str:
    if rate <= 0:
        return "? kHz"
    return f"{rate / 1000.0:.3f}".rstrip("0").rstrip(".") + " kHz"


def _channels_text(n: int) -> str:
    return {1: "mono", 2: "stereo"}.get(int(n), f"{int(n)} channels" if n > 0 else "? channels")


def audio_file_info(path: str | os.PathLike[str]) -> AudioFileInfo | None:
    """The file's own sample rate, channels and length (libsndfile header), or None when
    libsndfile cannot read the header (formats :func:`load_audio` hands to ffmpeg)."""
    try:
        return _file_info(sf.info(str(path)))
    except Exception as err:  # noqa: BLE001 - not a libsndfile format / not audio
        log.debug("no header info for %s: %s", path, err)
        return None


def source_format(path: str | os.PathLike[str]) -> AudioFileInfo | None:
    """The file's own sample rate, channels and length, from libsndfile's header or, for the
    containers only ffmpeg reads (m4a, ...), from ffmpeg (``format`` "ffmpeg", the length to
    10 ms); None when neither reads it."""
    info = audio_file_info(path)
    if info is not None:
        return info
    probed = probe_audio_stream(path)
    if probed is None:
        return None
    rate, channels, seconds = probed
    return AudioFileInfo(rate, channels, seconds, "ffmpeg", "",
                         int(round(seconds * rate)) if np.isfinite(seconds) else 0)


#: How far (seconds) a file's length may be from the 16 kHz clip's for the file to count as
#: that clip's source (a container's length is given to 10 ms; resampling adds < 1 sample).
SOURCE_TOLERANCE_S = 0.05


def source_audio(path: str | os.PathLike[str] | None, wave: np.ndarray | None = None) -> Path | None:
    """The file whose own sound an export carries (its rate and channels, not the model's
    16 kHz mono input): ``path`` when it is an audio file that holds the clip ``wave`` ((N,)
    float32 at 16 kHz; its length within ``SOURCE_TOLERANCE_S``), else None: no path, a name
    that is no file (a recording, a clip made in memory), a file nothing reads, or one of
    another length (logged), for which exports use ``wave``."""
    if path is None or not Path(path).is_file():
        return None
    info = source_format(path)
    if info is None or info.sample_rate <= 0 or info.channels <= 0:
        log.warning("%s: no audio stream read; the export's sound is the 16 kHz clip", path)
        return None
    if wave is not None and not abs(info.seconds - len(wave) / SAMPLE_RATE) <= SOURCE_TOLERANCE_S:
        log.warning("%s holds %.3f s of audio, the clip %.3f s: the export's sound is the 16 kHz "
                    "clip", path, info.seconds, len(wave) / SAMPLE_RATE)
        return None
    return Path(path)


def _file_info(info) -> AudioFileInfo:
    """:class:`AudioFileInfo` of a ``soundfile.info`` result."""
    rate = int(info.samplerate)
    return AudioFileInfo(rate, int(info.channels), float(info.frames) / max(rate, 1),
                         str(info.format or ""), str(info.subtype or ""), int(info.frames))


def load_audio(path: str | Path, *, max_seconds: float = MAX_SECONDS) -> np.ndarray:
    """Read an audio file as (N,) float32 mono at 16 kHz.

    Any sample rate from ``MIN_SAMPLE_RATE`` to ``MAX_SAMPLE_RATE`` is resampled; the channels
    (as many as the file's header says, laid out by libsndfile as (N, C)) are mixed down.
    A WAV file holding fewer samples than its header declares (cut off) is read as far as it
    goes, with a warning.

    Raises:
        AudioError: missing/unreadable file, not audio, empty, NaN/inf, a sample rate out of
            range, shorter than ``MIN_SECONDS``, longer than ``max_seconds``.
    """
    p = Path(path)
    info = probe_audio(p, max_seconds=max_seconds)
    if info is None:
        data, sr = decode_audio(p, max_seconds)
        channels = data.shape[1]
    else:
        try:
            data, sr = sf.read(str(p), dtype="float32", always_2d=True)   # (N, C), C from the header
        except Exception as err:
            raise AudioError(f"{p}: not a readable audio file ({_sndfile_reason(err)})") from err
        channels = info.channels
    layout = _wav_layout(p) if p.suffix.lower() == ".wav" else None
    if layout is not None and layout[0] > data.shape[0]:
        log.warning("%s: the header declares %.2f s of audio but the file holds %.2f s "
                    "(cut off?); using what is there", p, layout[0] / sr, data.shape[0] / sr)
    elif layout is not None and layout[1] > layout[0]:
        log.warning("%s: the header declares %.2f s of audio but the file is long enough for "
                    "%.2f s (a wrong header?); using the %.2f s it declares", p, layout[0] / sr,
                    layout[1] / sr, layout[0] / sr)
    return validate_waveform(data, sr, max_seconds=max_seconds, name=str(p), channels=channels)


def _sndfile_reason(err: Exception) -> str:
    """libsndfile's message without its misleading guesses ("possibly a pipe?")."""
    text = str(err)
    if "File does not exist or is not a regular file" in text or "Format not recognised" in text:
        return "unknown or corrupt format"
    return text.split(": ", 1)[-1] if text.startswith("Error opening") else text


@lru_cache(maxsize=4)
def mel_filterbank(sr: int = SAMPLE_RATE, n_fft: int = N_FFT, n_mels: int = N_MELS,
                   fmin: float = 0.0, fmax: float | None = None) -> np.ndarray:
    """Slaney-style mel filterbank (n_mels, n_fft // 2 + 1) float32, area-normalised.

    Same construction as ``librosa.filters.mel(htk=False, norm="slaney")``.
    """
    fmax = sr / 2.0 if fmax is None else fmax

    def hz_to_mel(f):
        f = np.asarray(f, dtype=np.float64)
        f_sp = 200.0 / 3
        mels = f / f_sp
        min_log_hz = 1000.0
        min_log_mel = min_log_hz / f_sp
        logstep = np.log(6.4) / 27.0
        return np.where(f >= min_log_hz, min_log_mel + np.log(np.maximum(f, 1e-10) / min_log_hz) / logstep, mels)

    def mel_to_hz(m):
        m = np.asarray(m, dtype=np.float64)
        f_sp = 200.0 / 3
        freqs = f_sp * m
        min_log_hz = 1000.0
        min_log_mel = min_log_hz / f_sp
        logstep = np.log(6.4) / 27.0
        return np.where(m >= min_log_mel, min_log_hz * np.exp(logstep * (m - min_log_mel)), freqs)

    fft_freqs = np.linspace(0, sr / 2.0, n_fft // 2 + 1)
    mel_f = mel_to_hz(np.linspace(hz_to_mel(fmin), hz_to_mel(fmax), n_mels + 2))
    fdiff = np.diff(mel_f)
    ramps = mel_f[:, None] - fft_freqs[None, :]
    lower = -ramps[:-2] / fdiff[:-1, None]
    upper = ramps[2:] / fdiff[1:, None]
    weights = np.maximum(0, np.minimum(lower, upper))
    enorm = 2.0 / (mel_f[2:n_mels + 2] - mel_f[:n_mels])
    weights *= enorm[:, None]
    out = weights.astype(np.float32)
    out.setflags(write=False)
    return out


LOG_MEL_BLOCK = 8192     # frames per block of log_mel (82 s)


def log_mel(wav: np.ndarray) -> np.ndarray:
    """Log-mel spectrogram for the style encoder: (F, 80) float32 in dB at 100 Hz.

    16 kHz input, n_fft 400 (Hann), hop 160, centred frames, power spectrum,
    80 slaney mels, ``10 * log10(max(p, 1e-10))``.
    """
    x = np.asarray(wav, dtype=np.float32)
    pad = N_FFT // 2
    x = np.pad(x, (pad, pad), mode="reflect" if x.size > pad else "constant")
    n = 1 + (x.size - N_FFT) // HOP
    window = np.hanning(N_FFT + 1)[:-1].astype(np.float32)  # periodic Hann
    fbank = mel_filterbank().T
    out = np.empty((n, fbank.shape[1]), dtype=np.float32)
    # blocks of LOG_MEL_BLOCK frames: a 10-minute clip's frames would be ~0.7 GB of temporaries
    # at once; longer clips differ from a one-block pass by float32 round-off (< 1e-5 dB)
    for a in range(0, n, LOG_MEL_BLOCK):
        b = min(n, a + LOG_MEL_BLOCK)
        idx = np.arange(N_FFT)[None, :] + HOP * np.arange(a, b)[:, None]
        spec = np.fft.rfft(x[idx] * window, axis=1)
        power = (spec.real ** 2 + spec.imag ** 2).astype(np.float32)
        out[a:b] = 10.0 * np.log10(np.maximum(power @ fbank, 1e-10))
    return out


def normalise_waveform(wav: np.ndarray) -> np.ndarray:
    """Zero mean, unit variance over the whole clip, (N,) float32 -> (N,) float32.

    ``(x - mean(x)) / sqrt(var(x) + 1e-7)`` with the population variance, in float32 numpy
    arithmetic: exactly what transformers' ``Wav2Vec2FeatureExtractor(do_normalize=True)``
    computes and what the release feeds both its HuBERT and its style encoder.
    """
    x = np.asarray(wav, dtype=np.float32)
    return ((x - x.mean()) / np.sqrt(x.var() + 1e-7)).astype(np.float32, copy=False)


@lru_cache(maxsize=2)
def htk_mel_filterbank(n_mels: int = N_MELS, sr: int = SAMPLE_RATE, n_fft: int = N_FFT):
    """HTK-scale triangular mel filterbank without normalisation, torch (n_fft//2+1, n_mels) float32.

    torchaudio's ``melscale_fbanks(mel_scale="htk", norm=None)`` for 0 Hz .. sr/2, computed
    with the same float32 torch operations (so the release's mel is matched bit for bit).
    """
    import torch  # loaded with a model: the CLI's parser and the studio's window import this module

    all_freqs = torch.linspace(0, sr // 2, n_fft // 2 + 1)
    m_max = 2595.0 * math.log10(1.0 + (sr // 2) / 700.0)
    f_pts = 700.0 * (10.0 ** (torch.linspace(0.0, m_max, n_mels + 2) / 2595.0) - 1.0)
    f_diff = f_pts[1:] - f_pts[:-1]
    slopes = f_pts.unsqueeze(0) - all_freqs.unsqueeze(1)
    down = (-1.0 * slopes[:, :-2]) / f_diff[:-1]
    up = slopes[:, 2:] / f_diff[1:]
    return torch.max(torch.zeros(1), torch.min(down, up))


def release_log_mel(wav):
    """The release's style-encoder input: (B, N) or (N,) waveform -> (B, F, 80) or (F, 80) dB.

    torchaudio ``MelSpectrogram(16000, n_fft=400, win_length=400, hop_length=160, n_mels=80,
    power=2, mel_scale="htk", norm=None, center=True, pad_mode="reflect")`` (periodic Hann)
    then ``AmplitudeToDB("power", top_db=None)`` = ``10 * log10(max(P, 1e-10))``; no further
    normalisation. F = 1 + N // 160 frames at 100 Hz. Feed it the *normalised* waveform
    (:func:`normalise_waveform`), as the release does. Torch in, torch out (float32).
    """
    import torch  # loaded with a model: the CLI's parser and the studio's window import this module

    x = torch.as_tensor(wav, dtype=torch.float32)
    single = x.dim() == 1
    if single:
        x = x[None]
    spec = torch.stft(x, N_FFT, HOP, N_FFT, window=torch.hann_window(N_FFT, device=x.device), center=True,
                      pad_mode="reflect", normalized=False, onesided=True, return_complex=True).abs().pow(2.0)
    mel = torch.matmul(spec.transpose(-1, -2), htk_mel_filterbank().to(x.device))  # (B, F, 80)
    db = 10.0 * torch.log10(torch.clamp(mel, min=1e-10))
    return db[0] if single else db
