"""The ffmpeg program (bundled with the imageio-ffmpeg wheel: no system ffmpeg needed), and
decoding of the audio containers libsndfile cannot read (m4a, aac, opus, ...) through it.

It sits below everything that runs ffmpeg: audio loading, the recording-realism codecs of the
corpus, video export.
"""

from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

import numpy as np

from memorytalker.errors import AudioError, MemoryTalkerError

__all__ = ["ffmpeg_exe", "decode_audio"]

#: Seconds a decode may take before it is given up (a 10-minute m4a takes about one).
DECODE_TIMEOUT_S = 300.0


def ffmpeg_exe() -> str:
    """Path of the ffmpeg binary bundled with imageio-ffmpeg."""
    try:
        import imageio_ffmpeg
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
    import soundfile as sf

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
