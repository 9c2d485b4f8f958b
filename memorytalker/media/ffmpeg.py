"""The ffmpeg program (bundled with the imageio-ffmpeg wheel: no system ffmpeg needed), and
decoding of the audio containers libsndfile cannot read (m4a, aac, opus, ...) through it.

It sits below everything that runs ffmpeg: audio loading, the recording-realism codecs of the
corpus, video export.
"""

from __future__ import annotations

import os
import re
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import soundfile as sf

from memorytalker.errors import AudioError, ExportError, MemoryTalkerError

__all__ = ["ffmpeg_exe", "decode_audio", "probe_audio_stream", "write_wav"]

#: Seconds a decode may take before it is given up (a 10-minute m4a takes about one).
DECODE_TIMEOUT_S = 300.0


def ffmpeg_exe() -> str:
    """Path of the ffmpeg binary bundled with imageio-ffmpeg."""
    try:
        import imageio_ffmpeg  # here: a missing package is this message, not an ImportError
    except ImportError as err:  # pragma: no cover - a declared dependency
        raise MemoryTalkerError("ffmpeg is needed: install the imageio-ffmpeg package "
                                "(pip install imageio-ffmpeg)") from err
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError as err:  # pragma: no cover
        raise MemoryTalkerError(f"no ffmpeg binary found: {err}") from err


def decode_audio(path: str | Path, max_seconds: float) -> tuple[np.ndarray, int]:
    """The first audio stream of ``path`` as ((N, C) float32, sample rate): the file's own
    rate and channels, at most ``max_seconds`` (plus a second, so that a longer file is seen
    to be longer). Decoded by ffmpeg into a temporary float WAV that soundfile reads.

    Raises AudioError when ffmpeg cannot decode it."""
    p = Path(path)
    with tempfile.TemporaryDirectory(prefix="memorytalker-decode-") as tmp:
        wav = Path(tmp) / "decoded.wav"
        cmd = [ffmpeg_exe(), "-nostdin", "-hide_banner", "-loglevel", "error", "-i", str(p),
               "-map", "0:a:0", "-t", f"{max_seconds + 1.0:.3f}", "-c:a", "pcm_f32le", "-f", "wav", str(wav)]
        try:
            done = subprocess.run(cmd, capture_output=True, timeout=DECODE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            raise AudioError(f"{p}: decoding took more than {DECODE_TIMEOUT_S:.0f} s; "
                             "convert it to WAV first") from None
        if done.returncode != 0 or not wav.is_file():
            raise AudioError(f"{p}: not a readable audio file (unknown or corrupt format)")
        try:
            data, sr = sf.read(str(wav), dtype="float32", always_2d=True)
        except Exception as err:  # noqa: BLE001 - what ffmpeg wrote is unreadable
            raise AudioError(f"{p}: not a readable audio file ({err})") from None
    return data, int(sr)


def probe_audio_stream(path: str | os.PathLike[str]) -> tuple[int, int, float] | None:
    """(sample rate Hz, channels, seconds) of the first audio stream of ``path`` as ffmpeg
    reads it (any container: m4a, mp3, ...), or None when it has none or ffmpeg cannot read
    it; seconds is the container's duration (10 ms steps; NaN when it does not say). Decodes
    a fifth of a second into a temporary WAV whose header gives rate and channels."""
    with tempfile.TemporaryDirectory(prefix="memorytalker-probe-") as tmp:
        wav = Path(tmp) / "head.wav"
        cmd = [ffmpeg_exe(), "-nostdin", "-hide_banner", "-i", str(path), "-map", "0:a:0",
               "-t", "0.2", "-c:a", "pcm_s16le", "-f", "wav", str(wav)]
        try:
            done = subprocess.run(cmd, capture_output=True, timeout=60)
        except subprocess.TimeoutExpired:
            return None
        if done.returncode != 0 or not wav.is_file():
            return None
        try:
            info = sf.info(str(wav))
        except Exception:  # noqa: BLE001 - what ffmpeg wrote is unreadable
            return None
    m = re.search(r"Duration: (\d+):(\d+):(\d+(?:\.\d+)?)", done.stderr.decode("utf-8", "replace"))
    seconds = (int(m.group(1)) * 3600 + int(m.group(2)) * 60 + float(m.group(3))) if m else float("nan")
    return int(info.samplerate), int(info.channels), seconds


def write_wav(src: str | Path, dest: str | Path, *, codec: str = "pcm_s16le") -> None:
    """The first audio stream of ``src`` as a WAV file ``dest`` at its own rate and channels
    (``codec``: pcm_s16le, pcm_s24le or pcm_f32le), streamed by ffmpeg (a long clip is never
    in memory here). Raises ExportError when ffmpeg fails (its last lines)."""
    cmd = [ffmpeg_exe(), "-nostdin", "-y", "-hide_banner", "-loglevel", "error", "-i", str(src),
           "-map", "0:a:0", "-vn", "-c:a", codec, "-f", "wav", str(dest)]
    try:
        done = subprocess.run(cmd, capture_output=True, timeout=DECODE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise ExportError(f"ffmpeg took more than {DECODE_TIMEOUT_S:.0f} s to write {dest}") from None
    if done.returncode != 0:
        tail = " | ".join(done.stderr.decode("utf-8", "replace").strip().splitlines()[-4:])
        if "No space left" in tail:
            raise ExportError(f"disk full while writing {dest}: free some space")
        raise ExportError(f"ffmpeg could not write {dest} from {src}: {tail}")
