"""The rendered exports: an mp4 (H.264 + AAC) through the bundled ffmpeg, and PNG frames.

Frames come from :func:`memorytalker.media.render.render_frames`, (H, W, 3) uint8 RGB, one
pane per clip side by side (``width`` x ``height`` pixels per pane). Video: they are piped as
raw RGB into the ffmpeg binary bundled with imageio-ffmpeg (libx264, yuv420p, exact fps; its
exit status and stderr are checked, which ``imageio_ffmpeg.write_frames`` does not do), then
the audio is muxed in a second, copy-only pass (``-c:v copy -c:a aac``, padded with silence
and cut with ``-t`` at the video's duration: plain ``-shortest`` drops the last copied video
frame). PNG: one ``frame_00000.png`` per frame in a folder (:func:`memorytalker.media.writers.
frame_folder`).

Both write through a temporary beside the destination and ``os.replace``
(:mod:`memorytalker.media.writers` says how): a failed or cancelled export leaves the
destination as it was and raises :class:`~memorytalker.errors.ExportError` (a cancellation:
:class:`~memorytalker.media.writers.ExportCancelled`).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import queue
import subprocess
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, cast

import numpy as np
from PIL import Image

from memorytalker.errors import ExportError
from memorytalker.media import render
from memorytalker.media.audio import SAMPLE_RATE, source_format
from memorytalker.media.ffmpeg import ffmpeg_exe
from memorytalker.media.writers import ExportCancelled, frame_folder, frame_name
from memorytalker.model.vertex_track import vertex_frames
from memorytalker.utils import timeline
from memorytalker.utils.files import (
    atomic_output,
    check_output_path,
    output_error,
    remove_path,
    remove_stale_siblings,
    temp_sibling,
)
from memorytalker.utils.progress import Cancelled, NullProgress, Progress

if TYPE_CHECKING:  # pragma: no cover
    from memorytalker.model.clip import MotionClip

log = logging.getLogger(__name__)

__all__ = ["VIDEO_SUFFIXES", "AAC_MAX_RATE", "MIN_PANE_PIXELS", "MAX_PANE_PIXELS", "aac_arguments",
           "check_pane_side", "export_video", "export_png_sequence"]

#: The containers a video export writes (H.264 + AAC in each).
VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv")


# --------------------------------------------------------------------------------------------
# ffmpeg
# --------------------------------------------------------------------------------------------


def _stderr_tail(fh, n: int = 6) -> str:
    try:
        fh.seek(0)
        lines = fh.read().decode("utf-8", "replace").strip().splitlines()
    except (OSError, ValueError):
        return ""
    return " | ".join(lines[-n:])


class _FfmpegWriter:
    """Raw RGB frames -> H.264 yuv420p file through a pipe into ffmpeg (exit code checked).

    A writer thread feeds the pipe (bounded queue of ``queue_frames`` frames), so rendering
    the next frame overlaps with ffmpeg draining the last one.
    """

    def __init__(self, path: Path, width: int, height: int, fps: float, *, crf: int = 20,
                 preset: str = "veryfast", queue_frames: int = 6, dest: Path | None = None) -> None:
        self.path = dest or path      # the user's destination, for messages (``path``: the temp)
        self.size = (int(width), int(height))
        self._err = tempfile.TemporaryFile()
        cmd = [ffmpeg_exe(), "-y", "-hide_banner", "-loglevel", "error",
               "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}",
               "-framerate", _fps_arg(fps), "-i", "pipe:0", "-an",
               "-c:v", "libx264", "-preset", preset, "-crf", str(int(crf)),
               "-pix_fmt", "yuv420p", "-r", _fps_arg(fps), "-movflags", "+faststart",
               "-f", "mp4", str(path)]
        try:
            self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                          stderr=self._err)
            self._stdin = cast(IO[bytes], self._proc.stdin)   # stdin=PIPE: always there
        except OSError as err:
            self._err.close()
            raise ExportError(f"cannot start ffmpeg ({cmd[0]}): {err}") from err
        self.n_frames = 0
        self._queue: queue.Queue[np.ndarray | None] = queue.Queue(maxsize=max(1, queue_frames))
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._pump, name="ffmpeg-writer", daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        stdin = self._stdin
        while True:
            frame = self._queue.get()
            if frame is None:
                break
            if self._error is not None:
                continue  # drain after a failure
            try:
                stdin.write(frame.data.cast("B"))
            except (OSError, ValueError) as err:
                self._error = err

    def _raise_if_failed(self) -> None:
        if self._error is not None:
            err = self._error
            if isinstance(err, OSError) and err.errno == errno.ENOSPC:
                raise output_error(err, self.path) from err
            self._proc.wait()
            raise self._failure() from err

    def write(self, frame: np.ndarray) -> None:
        """Queue one (H, W, 3) uint8 frame (the array must not be modified afterwards)."""
        if frame.shape != (self.size[1], self.size[0], 3) or frame.dtype != np.uint8:
            raise ExportError(f"frame {frame.shape} {frame.dtype} does not match the video "
                              f"size {self.size[0]}x{self.size[1]} uint8")
        self._raise_if_failed()
        self._queue.put(np.ascontiguousarray(frame))
        self.n_frames += 1

    def _failure(self) -> ExportError:
        tail = _stderr_tail(self._err)
        if "No space left" in tail:
            return ExportError(f"disk full while writing {self.path}: free some space")
        return ExportError(f"ffmpeg failed while encoding {self.path}"
                           + (f": {tail}" if tail else f" (exit {self._proc.returncode})"))

    def _stop_thread(self) -> None:
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()

    def close(self) -> None:
        """Flush, finish the file; raises ExportError if writing or ffmpeg failed."""
        try:
            self._stop_thread()
            self._raise_if_failed()
            try:
                self._stdin.close()
            except BrokenPipeError:
                pass
            rc = self._proc.wait()
            if rc != 0:
                raise self._failure()
        finally:
            self._err.close()

    def abort(self) -> None:
        """Stop the thread and kill ffmpeg (the caller removes the partial file)."""
        with contextlib.suppress(Exception):
            self._proc.kill()
        self._error = self._error or ExportError("aborted")
        with contextlib.suppress(Exception):
            self._stop_thread()
        with contextlib.suppress(Exception):
            self._stdin.close()
        with contextlib.suppress(Exception):
            self._proc.wait(timeout=10)
        with contextlib.suppress(Exception):
            self._err.close()


def _fps_arg(fps: float) -> str:
    """ffmpeg rate string: integral fps exactly ("30"), NTSC-like rates as fractions."""
    f = float(fps)
    if abs(f - round(f)) < 1e-9:
        return str(int(round(f)))
    for base in (24, 30, 60):
        if abs(f - base * 1000 / 1001) < 1e-3:
            return f"{base * 1000}/1001"
    return repr(f)


def _mux_audio(video: Path, out: Path, *, audio_path: Path | None,
               audio: np.ndarray | None, duration_s: float, dest: Path | None = None) -> None:
    """Copy ``video``'s stream and add AAC audio into ``out`` (padded/cut to the video);
    messages name ``dest`` (the user's destination) rather than the temporary ``out``."""
    shown = dest or out
    cmd = [ffmpeg_exe(), "-y", "-hide_banner", "-loglevel", "error", "-i", str(video)]
    stdin_bytes = None
    if audio_path is not None:
        cmd += ["-i", str(audio_path)]
        info = source_format(audio_path)
        if info is None:
            raise ExportError(f"{audio_path}: no audio stream to add to the video {shown}")
        rate, channels = info.sample_rate, info.channels
    else:
        assert audio is not None
        cmd += ["-f", "f32le", "-ar", str(SAMPLE_RATE), "-ac", "1", "-i", "pipe:0"]
        stdin_bytes = np.ascontiguousarray(audio, dtype="<f4").tobytes()
        rate, channels = SAMPLE_RATE, 1
    cmd += ["-map", "0:v:0", "-map", "1:a:0", "-c:v", "copy", *aac_arguments(rate, channels),
            # pad with silence, cut at the video's length: measured with ffmpeg 9, plain
            # `-shortest` with a copied video stream drops the last video frame
            "-af", "apad", "-t", f"{duration_s:.6f}", "-movflags", "+faststart",
            "-f", "mp4", str(out)]
    try:
        proc = subprocess.run(cmd, input=stdin_bytes, capture_output=True, timeout=600)
    except OSError as err:
        raise ExportError(f"cannot start ffmpeg to add the audio: {err}") from err
    except subprocess.TimeoutExpired as err:
        raise ExportError(f"ffmpeg timed out adding the audio to {shown}") from err
    if proc.returncode != 0:
        tail = " | ".join(proc.stderr.decode("utf-8", "replace").strip().splitlines()[-6:])
        if "No space left" in tail:
            raise ExportError(f"disk full while writing {shown}: free some space")
        src = audio_path if audio_path is not None else "the audio"
        raise ExportError(f"ffmpeg could not add {src} to the video: {tail}")


#: AAC's highest sample rate (Hz).
AAC_MAX_RATE = 96000


def aac_arguments(rate: int, channels: int) -> list[str]:
    """ffmpeg's AAC options for a source of ``rate`` Hz and ``channels``: its own rate and
    channels (rates above 96 kHz resampled to 96 kHz, more than 8 channels mixed to stereo:
    AAC's limits) at 2 bits per sample and channel, within 48-96 kb/s per channel (48 kHz
    stereo: 192 kb/s; 44.1 kHz mono: 88 kb/s; the model's 16 kHz mono: 48 kb/s)."""
    out_rate = min(int(rate), AAC_MAX_RATE)
    out_channels = int(channels) if 1 <= int(channels) <= 8 else 2
    kbps = out_channels * min(96, max(48, 2 * out_rate // 1000))
    args = ["-c:a", "aac", "-b:a", f"{kbps}k"]
    if out_rate != int(rate):
        args += ["-ar", str(out_rate)]
    if out_channels != int(channels):
        args += ["-ac", str(out_channels)]
    return args


# --------------------------------------------------------------------------------------------
# Video and PNG
# --------------------------------------------------------------------------------------------


def _as_list(results: MotionClip | Sequence[MotionClip]) -> list[MotionClip]:
    if isinstance(results, (list, tuple)):
        return list(results)
    return [cast("MotionClip", results)]


#: Pixels per pane side (``--width``/``--height``): 4 panes of 4096 make a 16384-pixel frame,
#: libx264's largest.
MIN_PANE_PIXELS, MAX_PANE_PIXELS = 16, 4096


def check_pane_side(x: int, what: str) -> int:
    """``x`` as an int; ExportError unless ``MIN_PANE_PIXELS <= x <= MAX_PANE_PIXELS``."""
    x = int(x)
    if x < MIN_PANE_PIXELS:
        raise ExportError(f"{what} {x} too small ({MIN_PANE_PIXELS} pixels at least)")
    if x > MAX_PANE_PIXELS:
        raise ExportError(f"{what} {x} too large ({MAX_PANE_PIXELS} pixels per pane at most)")
    return x


def _even_down(x: int, what: str) -> int:
    x = check_pane_side(x, what)
    if x % 2:
        log.warning("%s %d is odd; using %d (H.264 yuv420p needs even sizes)", what, x, x - 1)
        x -= 1
    return x


def _frame_count(results: Sequence[MotionClip]) -> int:
    return timeline.common_length(vertex_frames(r).shape[0] for r in results)


def _common_fps(results: Sequence[MotionClip]) -> float:
    fps = float(results[0].fps)
    if not np.isfinite(fps) or fps <= 0:
        raise ExportError(f"invalid frame rate {fps}")
    for i, r in enumerate(results[1:], start=2):
        if abs(float(r.fps) - fps) > 1e-6:
            raise ExportError(f"clip {i} runs at {r.fps} fps but clip 1 at {fps} fps: "
                              "side-by-side clips must share one frame rate")
    return fps


def _check_audio(audio_path: str | os.PathLike | None, audio: np.ndarray | None,
                 ) -> tuple[Path | None, np.ndarray | None]:
    if audio_path is not None and audio is not None:
        raise ExportError("give either audio_path or audio, not both")
    if audio_path is not None:
        p = Path(audio_path)
        if not p.is_file():
            raise ExportError(f"audio file {p} does not exist")
        return p, None
    if audio is not None:
        a = np.asarray(audio, dtype=np.float32)
        if a.ndim != 1 or a.size == 0:
            raise ExportError(f"audio must be a non-empty (N,) 16 kHz waveform, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ExportError("audio contains NaN or infinite samples")
        return None, a
    return None, None


def export_video(results: MotionClip | Sequence[MotionClip], out_path: str | os.PathLike,
                 triangles: np.ndarray | Sequence[np.ndarray], *,
                 audio_path: str | os.PathLike | None = None, audio: np.ndarray | None = None,
                 width: int = 720, height: int = 640, camera: str = "front",
                 labels: Sequence[str] | None = None, internals_strip: bool = False,
                 progress: Progress | None = None, crf: int = 20, preset: str = "veryfast",
                 timings: dict[str, float] | None = None, **render_options: Any) -> Path:
    """Render ``results`` (one InferenceResult or a list of 2-4 for side by side) to an mp4.

    ``width`` x ``height``: pixels per pane (odd values are reduced to even). ``audio_path``
    (any format ffmpeg reads; AAC at the file's own rate and channels, :func:`aac_arguments`)
    or ``audio`` ((N,) float32 at 16 kHz) becomes the AAC track, starting with the first
    frame, padded with silence or cut at the video's length. The video keeps the longest clip's
    frames (:mod:`memorytalker.utils.timeline`) at exactly ``results[0].fps``. ``render_options`` go to
    :func:`memorytalker.media.render.render_frames` (shading, wireframe, scalars, clim, ...).
    ``timings`` (optional dict) receives seconds for "setup" (plotter, scenes), "render",
    "strip", "encode" (time blocked writing to or closing ffmpeg), "mux" and "total".

    Raises ExportError (bad input, unwritable destination, full disk, ffmpeg failure) or
    ExportCancelled; the destination is then left exactly as it was.
    """
    t_start = time.perf_counter()
    progress = progress or NullProgress()
    results = _as_list(results)
    dest = check_output_path(out_path)
    if dest.suffix.lower() not in VIDEO_SUFFIXES:
        raise ExportError(f"video output {dest} must end in one of {', '.join(VIDEO_SUFFIXES)}")
    tri = render.check_topology(results, triangles)
    fps = _common_fps(results)
    a_path, a_wave = _check_audio(audio_path, audio)
    width, height = _even_down(width, "width"), _even_down(height, "height")
    render.ensure_offscreen_rendering()

    n_frames = _frame_count(results)
    tim = timings if timings is not None else {}
    for key in ("setup", "render", "strip", "encode", "mux"):
        tim[key] = 0.0
    remove_stale_siblings(dest, "video")   # left by a killed export of this destination
    tmp_video = temp_sibling(dest, "video", ".mp4")
    writer: _FfmpegWriter | None = None
    frames = None
    ok = False
    try:
        with atomic_output(dest) as tmp_out:  # one export per destination at a time
            progress.start(n_frames, "Rendering video")
            frames = render.render_frames(results, tri, width, height, camera, labels,
                                          internals_strip=internals_strip, progress=progress,
                                          timings=tim, **render_options)
            for frame in frames:
                if writer is None:
                    writer = _FfmpegWriter(tmp_video, frame.shape[1], frame.shape[0], fps,
                                           crf=crf, preset=preset, dest=dest)
                t0 = time.perf_counter()
                writer.write(frame)
                tim["encode"] += time.perf_counter() - t0
            frames.close()
            progress.check()
            t0 = time.perf_counter()
            assert writer is not None
            writer.close()
            tim["encode"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            if a_path is not None or a_wave is not None:
                _mux_audio(tmp_video, tmp_out, audio_path=a_path, audio=a_wave,
                           duration_s=n_frames / fps, dest=dest)
            else:
                os.replace(tmp_video, tmp_out)
            tim["mux"] = time.perf_counter() - t0
            ok = True
    except Cancelled as err:
        raise ExportCancelled(f"export of {dest} cancelled; nothing was written") from err
    finally:
        if frames is not None:
            frames.close()
        if not ok and writer is not None:
            writer.abort()
        remove_path(tmp_video)
        progress.close()
    tim["total"] = time.perf_counter() - t_start
    log.info("wrote %s (%d frames at %s fps, %.1f s)", dest, n_frames, fps, tim["total"])
    return dest


def export_png_sequence(results: MotionClip | Sequence[MotionClip], out_dir: str | os.PathLike,
                        triangles: np.ndarray | Sequence[np.ndarray], *,
                        width: int = 720, height: int = 640, camera: str = "front",
                        labels: Sequence[str] | None = None, internals_strip: bool = False,
                        progress: Progress | None = None, prefix: str = "frame_",
                        compress_level: int = 3, **render_options: Any) -> Path:
    """Render to ``out_dir/frame_00000.png`` ... (RGB, one file per frame); returns the folder.

    The folder may exist (its old ``frame_*.png`` are replaced) and its parent must exist.
    """
    progress = progress or NullProgress()
    results = _as_list(results)
    dest = check_output_path(out_dir, is_dir=True)
    tri = render.check_topology(results, triangles)
    render.ensure_offscreen_rendering()
    n = _frame_count(results)
    try:
        with frame_folder(dest, prefix, ".png") as tmp:
            progress.start(n, "Rendering frames")
            frames = render.render_frames(results, tri, width, height, camera, labels,
                                          internals_strip=internals_strip, progress=progress,
                                          **render_options)
            try:
                for t, frame in enumerate(frames):
                    Image.fromarray(frame).save(tmp / frame_name(prefix, t, n, ".png"),
                                                compress_level=compress_level)
            finally:
                frames.close()
    finally:
        progress.close()
    return dest
