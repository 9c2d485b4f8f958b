"""Export an animation: mp4 (H.264 + AAC), PNG frames, FaceFormer ``.npy``, per-frame
OBJ/PLY, internals ``.npz`` and a ``run.json`` sidecar; plus the ``memorytalker export`` CLI.

Every writer goes through a temporary file (or folder) in the destination's own directory
and ``os.replace`` (:mod:`memorytalker.utils.files`): a failed, cancelled or interrupted
(Ctrl-C, SIGTERM) export removes its partial output and leaves whatever was at the
destination before untouched; every destination is checked before the work starts, and one
export at a time may write a destination. Bad input, an unwritable destination, a full disk
and a cancelled export raise :class:`~memorytalker.errors.ExportError` (a cancellation raises
its subclass :class:`ExportCancelled`).

Video: frames from :func:`memorytalker.media.render.render_frames` are piped as raw RGB into the
ffmpeg binary bundled with imageio-ffmpeg (libx264, yuv420p, exact fps; its exit status and
stderr are checked, which ``imageio_ffmpeg.write_frames`` does not do), then the audio is
muxed in a second, copy-only pass (``-c:v copy -c:a aac``, padded with silence and cut with
``-t`` at the video's duration: plain ``-shortest`` drops the last copied video frame).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime as _dt
import errno
import json
import logging
import os
import shlex
import subprocess
import tempfile
import time
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, cast

import numpy as np

from memorytalker.errors import ExportError
from memorytalker.media.audio import SAMPLE_RATE
from memorytalker.media.ffmpeg import ffmpeg_exe
from memorytalker.model.vertex_track import iter_vertex_chunks, vertex_frames
from memorytalker.utils import timeline
from memorytalker.utils.files import (
    atomic_output,
    check_not_an_input,
    check_output_path,
    claim_output,
    commit_output,
    output_error,
    output_path_arg,
    output_set,
    remove_path,
    remove_stale_siblings,
    sha256_file,
    temp_sibling,
)
from memorytalker.utils.progress import Cancelled, NullProgress, Progress
from memorytalker.utils.signals import signals_deferred

if TYPE_CHECKING:  # pragma: no cover
    from memorytalker.model.clip import MotionClip
    from memorytalker.model.inference import Engine, InferenceResult, Overrides

    #: What run.json records as the overrides: an Overrides (what its decode applied), a
    #: mapping of them, or None (none known: a ground truth).
    OverridesLike = Overrides | Mapping[str, Any] | None

log = logging.getLogger(__name__)

__all__ = [
    "ExportCancelled", "VIDEO_SUFFIXES", "export_video", "export_png_sequence",
    "export_vertices_npy", "export_meshes", "write_obj", "write_ply", "export_internals_npz",
    "write_run_json", "run_record", "git_revision", "add_export_arguments", "run_export",
    "ExportPlan", "export_command", "write_exports", "clip_label", "Pane", "parse_pane",
    "pane_record", "shell_join",
]

VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv")


class ExportCancelled(ExportError):
    """The user cancelled the export; the partial output was removed."""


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
        import queue
        import threading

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
        from memorytalker.media.audio import source_format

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


def _check_pane_side(x: int, what: str) -> int:
    """``x`` as an int; ExportError unless ``MIN_PANE_PIXELS <= x <= MAX_PANE_PIXELS``."""
    x = int(x)
    if x < MIN_PANE_PIXELS:
        raise ExportError(f"{what} {x} too small ({MIN_PANE_PIXELS} pixels at least)")
    if x > MAX_PANE_PIXELS:
        raise ExportError(f"{what} {x} too large ({MAX_PANE_PIXELS} pixels per pane at most)")
    return x


def _even_down(x: int, what: str) -> int:
    x = _check_pane_side(x, what)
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
    from memorytalker.media import render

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


_FRAME_DIGITS = 5


def _frame_name(prefix: str, t: int, n: int, suffix: str) -> str:
    return f"{prefix}{t:0{max(_FRAME_DIGITS, len(str(n - 1)))}d}{suffix}"


@contextlib.contextmanager
def _atomic_dir(dest: Path, prefix: str, suffix: str) -> Iterator[Path]:
    """Yield a temp folder beside ``dest``; on success its files replace those in ``dest``.

    A new ``dest`` is created by renaming the folder; an existing one gets each file by
    ``os.replace`` and loses older ``prefix*suffix`` frames this export did not write.
    """
    dest = check_output_path(dest, is_dir=True)
    with claim_output(dest):
        remove_stale_siblings(dest, "frames")    # left by a killed export of this folder
        yield from _replace_dir(dest, temp_sibling(dest, "frames", ""), prefix, suffix)


def _replace_dir(dest: Path, tmp: Path, prefix: str, suffix: str) -> Iterator[Path]:
    try:
        tmp.mkdir()
        yield tmp
    except OSError as err:
        remove_path(tmp)
        raise output_error(err, dest) from err
    except Cancelled as err:
        remove_path(tmp)
        raise ExportCancelled(f"export to {dest} cancelled; nothing was written") from err
    except BaseException:
        remove_path(tmp)
        raise
    commit_output(dest, lambda: _move_frames(tmp, dest, prefix, suffix), lambda: remove_path(tmp))


def _move_frames(tmp: Path, dest: Path, prefix: str, suffix: str) -> None:
    """Put the frames of ``tmp`` in ``dest``: rename the folder when ``dest`` is new, else
    replace file by file and remove the older ``prefix<digits>suffix`` frames not written."""
    if not dest.exists():
        os.replace(tmp, dest)
        return
    written = set()
    for f in sorted(tmp.iterdir()):
        os.replace(f, dest / f.name)
        written.add(f.name)
    for old in dest.glob(f"{prefix}*{suffix}"):
        stem = old.name[len(prefix):len(old.name) - len(suffix)]
        if stem.isdigit() and old.name not in written:
            old.unlink()
    tmp.rmdir()


def export_png_sequence(results: MotionClip | Sequence[MotionClip], out_dir: str | os.PathLike,
                        triangles: np.ndarray | Sequence[np.ndarray], *,
                        width: int = 720, height: int = 640, camera: str = "front",
                        labels: Sequence[str] | None = None, internals_strip: bool = False,
                        progress: Progress | None = None, prefix: str = "frame_",
                        compress_level: int = 3, **render_options: Any) -> Path:
    """Render to ``out_dir/frame_00000.png`` ... (RGB, one file per frame); returns the folder.

    The folder may exist (its old ``frame_*.png`` are replaced) and its parent must exist.
    """
    from PIL import Image

    from memorytalker.media import render

    progress = progress or NullProgress()
    results = _as_list(results)
    dest = check_output_path(out_dir, is_dir=True)
    tri = render.check_topology(results, triangles)
    render.ensure_offscreen_rendering()
    n = _frame_count(results)
    try:
        with _atomic_dir(dest, prefix, ".png") as tmp:
            progress.start(n, "Rendering frames")
            frames = render.render_frames(results, tri, width, height, camera, labels,
                                          internals_strip=internals_strip, progress=progress,
                                          **render_options)
            try:
                for t, frame in enumerate(frames):
                    Image.fromarray(frame).save(tmp / _frame_name(prefix, t, n, ".png"),
                                                compress_level=compress_level)
            finally:
                frames.close()
    finally:
        progress.close()
    return dest


# --------------------------------------------------------------------------------------------
# Geometry and internals
# --------------------------------------------------------------------------------------------


def _write_npy_blocks(fh, shape: tuple[int, ...], dtype: Any, blocks: Iterator[np.ndarray]) -> None:
    """Write one ``.npy`` of ``shape``/``dtype`` to the open binary ``fh`` from C-ordered
    ``blocks`` along the first axis (a long clip never exists as one array)."""
    dtype = np.dtype(dtype)
    header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False,
              "shape": tuple(int(x) for x in shape)}
    np.lib.format.write_array_header_1_0(fh, header)
    rows = 0
    for block in blocks:
        block = np.ascontiguousarray(block, dtype=dtype)
        rows += block.shape[0]
        fh.write(block.tobytes())
    if rows != shape[0]:
        raise ExportError(f"wrote {rows} of {shape[0]} frames")


def export_vertices_npy(result: MotionClip, path: str | os.PathLike) -> Path:
    """Write the vertices as FaceFormer's ``(T, 3V)`` float32 ``.npy`` (x, y, z per vertex),
    chunk by chunk."""
    verts = vertex_frames(result)
    if len(verts.shape) != 3 or verts.shape[2] != 3:
        raise ExportError(f"vertices must be (T, V, 3), got {verts.shape}")
    t, v = int(verts.shape[0]), int(verts.shape[1])
    dest = Path(path)
    with atomic_output(dest) as tmp:
        with open(tmp, "wb") as fh:
            _write_npy_blocks(fh, (t, 3 * v), np.float32,
                              (b.reshape(b.shape[0], -1) for b in iter_vertex_chunks(result)))
    return dest


def _obj_faces(triangles: np.ndarray) -> str:
    tri = np.asarray(triangles, dtype=np.int64) + 1
    return ("f %d %d %d\n" * tri.shape[0]) % tuple(tri.ravel().tolist())


def write_obj(path: str | os.PathLike, vertices: np.ndarray, triangles: np.ndarray, *,
              _faces_text: str | None = None, comment: str | None = None) -> None:
    """Write one Wavefront OBJ (text; 6 decimals; 1-based faces) directly to ``path``."""
    v = np.asarray(vertices, dtype=np.float64)
    head = f"# {comment}\n" if comment else ""
    body = ("v %.6f %.6f %.6f\n" * v.shape[0]) % tuple(v.ravel().tolist())
    faces = _faces_text if _faces_text is not None else _obj_faces(triangles)
    with open(path, "w", encoding="ascii", newline="\n") as fh:
        fh.write(head)
        fh.write(body)
        fh.write(faces)


_PLY_FACE = np.dtype([("n", "u1"), ("v", "<i4", (3,))])


def _ply_faces(triangles: np.ndarray) -> bytes:
    tri = np.asarray(triangles)
    rec = np.empty(tri.shape[0], dtype=_PLY_FACE)
    rec["n"] = 3
    rec["v"] = tri
    return rec.tobytes()


def write_ply(path: str | os.PathLike, vertices: np.ndarray, triangles: np.ndarray, *,
              _faces_bytes: bytes | None = None, comment: str | None = None) -> None:
    """Write one binary little-endian PLY (float32 x y z; uchar-count int32 faces)."""
    v = np.ascontiguousarray(vertices, dtype="<f4")
    n_f = np.asarray(triangles).shape[0]
    header = ("ply\nformat binary_little_endian 1.0\n"
              + (f"comment {comment}\n" if comment else "")
              + f"element vertex {v.shape[0]}\nproperty float x\nproperty float y\n"
              f"property float z\nelement face {n_f}\n"
              "property list uchar int vertex_indices\nend_header\n")
    faces = _faces_bytes if _faces_bytes is not None else _ply_faces(triangles)
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(v.tobytes())
        fh.write(faces)


def export_meshes(result: MotionClip, out_dir: str | os.PathLike, fmt: str = "obj",
                  triangles: np.ndarray | None = None, *, progress: Progress | None = None,
                  prefix: str = "frame_") -> Path:
    """One mesh file per frame, ``out_dir/frame_00000.obj`` (or ``.ply``); returns the folder."""
    from memorytalker.media import render

    fmt = fmt.lower().lstrip(".")
    if fmt not in ("obj", "ply"):
        raise ExportError(f"mesh format must be 'obj' or 'ply', got {fmt!r}")
    if triangles is None:
        raise ExportError("mesh export needs the triangles of the face mesh")
    tri = cast(np.ndarray, render.check_topology([result], triangles))   # one clip: one (F, 3) array
    verts = vertex_frames(result)
    n = int(verts.shape[0])
    progress = progress or NullProgress()
    dest = check_output_path(out_dir, is_dir=True)
    suffix = "." + fmt
    try:
        with _atomic_dir(dest, prefix, suffix) as tmp:
            progress.start(n, f"Writing {fmt.upper()} frames")
            # the face block is the same for every frame: format it once
            write: Callable[..., None]
            faces: dict[str, Any]
            if fmt == "obj":
                write, faces = write_obj, {"_faces_text": _obj_faces(tri)}
            else:
                write, faces = write_ply, {"_faces_bytes": _ply_faces(tri)}
            for t in range(n):
                progress.check()
                write(tmp / _frame_name(prefix, t, n, suffix), verts[t], tri, **faces,
                      comment=f"MemoryTalker frame {t}")
                progress.advance()
    finally:
        progress.close()
    return dest


_INTERNAL_ARRAYS = ("key_address", "content_logits", "style_features", "style_weights",
                    "predicted_style_weights", "stylised_memory", "generic_memory",
                    "retrieved", "generic_retrieved")


def _overrides_dict(overrides: object) -> dict[str, Any] | None:
    """``overrides`` (an Overrides, another dataclass, a mapping or None) as JSON-ready data."""
    if overrides is None:
        return None
    if hasattr(overrides, "applied"):      # recorded: what the decode applied
        overrides = overrides.applied()
    if hasattr(overrides, "to_dict"):
        return overrides.to_dict()
    if dataclasses.is_dataclass(overrides) and not isinstance(overrides, type):
        return dataclasses.asdict(overrides)
    if isinstance(overrides, Mapping):
        return dict(overrides)
    raise ExportError(f"overrides must be an Overrides or a mapping, got {type(overrides)}")


@contextlib.contextmanager
def _npz_member(zf: zipfile.ZipFile, name: str) -> Iterator[Any]:
    """A writable member ``name`` of ``zf`` (zip64, so any size fits). Its close (which
    zipfile needs finished before the archive can close) runs with the termination signals
    held back (:func:`~memorytalker.utils.signals.signals_deferred`): a signal landing there
    comes out right after it, as the interruption, instead of zipfile's "open writing
    handle" ValueError (a traceback, exit status 1) when the archive closes. The open is
    held back too, so that an opened member is always closed."""
    fh = None
    try:
        with signals_deferred():         # opened means closed, wherever a signal lands
            fh = zf.open(name, "w", force_zip64=True)
        yield fh
    finally:
        if fh is not None:
            with signals_deferred():
                fh.close()


def export_internals_npz(result: InferenceResult, path: str | os.PathLike, *, vertices: bool = False,
                         slot_labels: Sequence[str] | None = None, float16: bool = False) -> Path:
    """Write the model internals of one clip to an ``.npz`` (no pickles): the one npz layout
    of ``memorytalker infer`` and ``memorytalker export --npz``.

    Arrays: key_address (T,n), content_logits (T,n), style_features (n,), style_weights (n,),
    predicted_style_weights (n,), stylised_memory (n,c), generic_memory (n,c), retrieved
    (T,c), generic_retrieved (T,c), value_address (T,n) if present; scalars style_scale,
    predicted_style_scale, fps, n_frames; ``overrides`` as a JSON string. With ``vertices``
    also vertices (T,V,3) float32 and template (V,3) in metres, written chunk by chunk; with
    ``float16`` instead of vertices ``offsets`` (T,V,3) float16 = vertices - template (half
    the size; error <= half a float16 step, ~0.008 mm for offsets under 32 mm); with
    ``slot_labels`` slot_labels (n,) str.
    """
    data: dict[str, np.ndarray | np.generic] = {}
    frames = vertex_frames(result) if vertices else None
    if vertices:
        data["template"] = np.asarray(result.template, dtype=np.float32)
    if slot_labels is not None:
        data["slot_labels"] = np.array([str(s) for s in slot_labels])
    for key in _INTERNAL_ARRAYS:
        val = getattr(result, key, None)
        if val is None:
            raise ExportError(f"the result has no {key!r}: cannot export internals")
        data[key] = np.asarray(val)
    va = result.value_address
    if va is not None:
        data["value_address"] = np.asarray(va)
    data["style_scale"] = np.float32(result.style_scale)
    data["predicted_style_scale"] = np.float32(result.predicted_style_scale)
    data["fps"] = np.float32(result.fps)
    data["n_frames"] = np.int64(vertex_frames(result).shape[0])
    data["overrides"] = np.array(json.dumps(_overrides_dict(result.overrides)))
    dest = Path(path)
    with atomic_output(dest) as tmp:
        # np.savez_compressed's layout (one deflated .npy per key), with the (T, V, 3) array
        # streamed chunk by chunk into its member
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
            for key, val in data.items():
                with _npz_member(zf, f"{key}.npy") as fh:
                    np.lib.format.write_array(fh, np.asanyarray(val), allow_pickle=False)
            if frames is not None:
                name, dtype = ("offsets", np.float16) if float16 else ("vertices", np.float32)
                blocks = iter_vertex_chunks(result, offsets=float16)
                with _npz_member(zf, f"{name}.npy") as fh:
                    _write_npy_blocks(fh, tuple(frames.shape), dtype, blocks)
    return dest


def git_revision(directory: str | os.PathLike | None = None) -> str | None:
    """``git rev-parse HEAD`` of the source tree (None when not a git checkout / no git)."""
    cwd = Path(directory) if directory else Path(__file__).resolve().parent
    try:
        proc = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True,
                              text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    rev = proc.stdout.strip()
    if proc.returncode != 0 or len(rev) < 7:
        return None
    return rev


def run_record(*, engine: Engine | None, audio_paths: Sequence[str | os.PathLike | None],
               overrides: OverridesLike, fps: float, command: str, outputs: Sequence[str | os.PathLike],
               template_path: str | os.PathLike | None = None, **extra: Any) -> dict[str, Any]:
    """The keyword arguments of :func:`write_run_json` for one run: the one provenance builder
    of the CLI and the studio.

    ``audio_sha256`` is the SHA-256 of each audio *file's bytes* (what ``sha256sum`` prints),
    None for audio that has no file (in-memory samples); one clip gives a string, several a
    list (as ``extra["audio"]``). ``extra`` also gets the command, the checkpoint and template
    paths, the outputs and every keyword of ``extra``.
    """
    hashes = [_audio_sha256(p) for p in audio_paths]
    names = [None if p is None else str(p) for p in audio_paths]
    ckpt = getattr(engine, "checkpoint_path", None)
    return {"checkpoint_sha256": getattr(engine, "checkpoint_sha256", None),
            "audio_sha256": hashes[0] if len(hashes) == 1 else hashes,
            "overrides": overrides, "fps": float(fps),
            "extra": {"command": command, "audio": names[0] if len(names) == 1 else names,
                      "checkpoint": None if ckpt is None else str(ckpt),
                      "template": None if template_path is None else str(template_path),
                      "outputs": [str(o) for o in outputs], **extra}}


def _audio_sha256(path: str | os.PathLike | None) -> str | None:
    """SHA-256 of an audio file's bytes; None for audio that has no file."""
    return sha256_file(path) if path is not None and Path(path).is_file() else None


def pane_record(*, name: str, kind: str, engine: Engine | None, audio_path: str | os.PathLike | None,
                overrides: OverridesLike, template_path: str | os.PathLike | None = None) -> dict[str, Any]:
    """What ``run.json`` says of one pane of a side-by-side export (``extra["panes"]``; the
    CLI and the studio's comparison export both build it here, beside :func:`run_record`):
    name, kind, audio path and ``audio_sha256`` (of the file's bytes, None without a file),
    the checkpoint path and ``checkpoint_sha256`` of the ``engine`` that made it (None for
    ground truth), the template path and the overrides."""
    ckpt = getattr(engine, "checkpoint_path", None)
    return {"name": str(name), "kind": str(kind),
            "audio": None if audio_path is None else str(audio_path),
            "audio_sha256": _audio_sha256(audio_path),
            "checkpoint": None if ckpt is None else str(ckpt),
            "checkpoint_sha256": getattr(engine, "checkpoint_sha256", None),
            "template": None if template_path is None else str(template_path),
            "overrides": _overrides_dict(overrides)}


def write_run_json(path: str | os.PathLike, *, checkpoint_sha256: str | None,
                   audio_sha256: str | Sequence[str] | None, overrides: OverridesLike, fps: float,
                   extra: Mapping[str, Any] | None = None) -> Path:
    """Write the ``run.json`` sidecar that lets a figure be re-made.

    Fields: format, memorytalker_version, git_revision (or null), created (UTC ISO 8601),
    checkpoint_sha256, audio_sha256, overrides, fps, extra (free-form mapping).
    """
    from memorytalker import __version__

    doc = {
        "format": "memorytalker-run",
        "format_version": 1,
        "memorytalker_version": __version__,
        "git_revision": git_revision(),
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "checkpoint_sha256": checkpoint_sha256,
        "audio_sha256": (list(audio_sha256) if isinstance(audio_sha256, (list, tuple))
                         else audio_sha256),
        "overrides": _overrides_dict(overrides),
        "fps": float(fps),
        "extra": dict(extra or {}),
    }
    try:
        text = json.dumps(doc, indent=2, sort_keys=False, default=_json_default)
    except TypeError as err:
        raise ExportError(f"run.json: a value cannot be written as JSON ({err})") from err
    dest = Path(path)
    with atomic_output(dest) as tmp:
        tmp.write_text(text + "\n", encoding="utf-8")
    return dest


def _json_default(obj: Any) -> Any:
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if dataclasses.is_dataclass(obj):
        return _overrides_dict(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


# --------------------------------------------------------------------------------------------
# CLI: memorytalker export AUDIO -o OUT.mp4 ...
# --------------------------------------------------------------------------------------------


def add_export_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``export`` subcommand's arguments to ``parser``; returns it."""
    from memorytalker.media.render import CAMERA_PRESETS
    from memorytalker.model.decode_options import add_decode_arguments

    parser.add_argument("audio", type=Path, help="speech audio file (any rate; mixed to mono)")
    parser.add_argument("-o", "--output", type=output_path_arg, default=None,
                        help="output; the suffix picks the format: .mp4/.mov/.mkv video, "
                             ".npy FaceFormer vertices (T, 3V), .npz internals, .glb glTF 2.0 "
                             "(morph targets + animation, audio as .wav beside it), or a "
                             "folder (no suffix) for PNG frames")
    add_decode_arguments(parser)
    parser.add_argument("--compare", type=Path, nargs="+", default=[], metavar="AUDIO2",
                        help="more audio files rendered side by side (2-4 panes in all), "
                             "decoded with the same options as the first")
    parser.add_argument("--pane", action="append", default=[], metavar="'AUDIO [OPTIONS]'",
                        help="one more pane side by side with its own decode options, quoted "
                             "as one argument: 'AUDIO [--checkpoint C] [--template T] "
                             "[--style-scale S] [--slot K=W ...] [--generic] [--name LABEL]' "
                             "(repeatable; after the --compare panes)")
    parser.add_argument("--name", default=None, metavar="LABEL",
                        help="the first pane's label (with --labels; default: the audio's "
                             "name and style)")
    parser.add_argument("--sound", type=int, default=1, metavar="K",
                        help="the pane whose audio is the video's sound track (1: the first; "
                             "0: no sound)")
    parser.add_argument("--width", type=int, default=720, help="pane width in pixels")
    parser.add_argument("--height", type=int, default=640, help="pane height in pixels")
    parser.add_argument("--camera", default="front", choices=sorted(CAMERA_PRESETS),
                        help="camera preset")
    parser.add_argument("--labels", action="store_true", help="label each pane")
    parser.add_argument("--internals", action="store_true",
                        help="draw the key-address / style-weight strip under each pane")
    parser.add_argument("--displacement", action="store_true",
                        help="colour by per-vertex displacement (mm, fixed 0-5 mm scale)")
    parser.add_argument("--flat", action="store_true", help="flat shading")
    parser.add_argument("--png-dir", type=output_path_arg, default=None, help="also write PNG frames here")
    parser.add_argument("--npy", type=output_path_arg, default=None,
                        help="also write vertices (T, 3V) float32 .npy (first clip), "
                             "FaceFormer's layout: pass its render.py --vertice_dim 3V "
                             "(14118 for the bundled 4,706-vertex head) and the mesh's PLY as "
                             "the template (README: 'FaceFormer .npy')")
    parser.add_argument("--obj-dir", type=output_path_arg, default=None,
                        help="also write per-frame OBJ meshes here (first clip)")
    parser.add_argument("--ply-dir", type=output_path_arg, default=None,
                        help="also write per-frame binary PLY meshes here (first clip)")
    parser.add_argument("--npz", type=output_path_arg, default=None,
                        help="also write the internals .npz (first clip)")
    parser.add_argument("--arkit", type=output_path_arg, default=None, metavar="OUT.csv",
                        help="also write the 52 ARKit blendshape curves (first clip; meshes "
                             "with the bundled head's ARKit basis): .csv in Live Link Face's "
                             "layout, .a2f.json in NVIDIA Audio2Face's blendshape JSON, or "
                             ".json with the fit error")
    parser.add_argument("--arkit-timecode-start", default=None, metavar="HH:MM:SS:FF",
                        help="the first frame's timecode in the Live Link Face .csv (a time of "
                             "day; FF: frames at 30 fps, 60 for clips above 30 fps; default "
                             "00:00:00:00)")
    parser.add_argument("--arkit-smoothness", type=float, default=0.0, metavar="S",
                        help="temporal smoothness of the ARKit solve (0: each frame exact)")
    parser.add_argument("--glb", type=output_path_arg, default=None,
                        help="also write a glTF 2.0 .glb (first clip)")
    parser.add_argument("--glb-basis", default="auto", choices=("auto", "arkit", "pca"),
                        help="morph targets of the .glb: the 52 ARKit shapes (auto: when the "
                             "mesh has them) or a per-clip PCA basis")
    parser.add_argument("--run-json", type=output_path_arg, default=None,
                        help="run.json sidecar path (default: beside the first output)")
    return parser


@dataclasses.dataclass(frozen=True)
class ExportPlan:
    """What one export writes and how it renders: the ``memorytalker export`` options
    (besides the audio and the decode options) as one value, shared by the CLI and the
    studio's export dialog, which shows :func:`export_command` of it.

    ``video`` (.mp4/.mov/.mkv), ``npy`` (FaceFormer (T, 3V) vertices), ``npz`` (internals),
    ``arkit`` (52 ARKit curves: .csv in Live Link Face's layout or .json with the fit error),
    ``glb`` (glTF 2.0, audio as a .wav beside it) and ``run_json`` are files;
    ``png_dir``/``obj_dir``/``ply_dir`` folders of one file per frame. ``run_json`` None:
    beside the first output. ``width`` x ``height``: pixels per pane. ``arkit_smoothness``:
    the ARKit solve's temporal smoothness (ARKit and glTF); ``glb_basis``: the glTF morph
    targets ("auto", "arkit" or "pca").
    """

    video: Path | None = None
    png_dir: Path | None = None
    npy: Path | None = None
    obj_dir: Path | None = None
    ply_dir: Path | None = None
    npz: Path | None = None
    arkit: Path | None = None
    glb: Path | None = None
    run_json: Path | None = None
    width: int = 720
    height: int = 640
    camera: str = "front"
    labels: bool = False
    internals: bool = False
    displacement: bool = False
    flat: bool = False
    arkit_smoothness: float = 0.0
    glb_basis: str = "auto"
    arkit_timecode_start: str | None = None

    FILES = ("video", "npy", "npz", "arkit", "glb", "run_json")
    FOLDERS = ("png_dir", "obj_dir", "ply_dir")
    #: the order :func:`write_exports` writes them (the run.json goes beside the first)
    WRITE_ORDER = ("video", "png_dir", "npy", "npz", "obj_dir", "ply_dir", "arkit", "glb")

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ExportPlan:
        """The plan of parsed ``export`` arguments (``-o`` picks its format by suffix)."""
        out: Path | None = args.output
        kw: dict[str, Any] = {k: getattr(args, k) for k in ("png_dir", "npy", "obj_dir", "ply_dir",
                                                             "npz", "arkit", "glb", "run_json")}
        if out is not None:
            sfx = out.suffix.lower()
            if sfx in VIDEO_SUFFIXES:
                kw["video"] = out
            elif sfx in (".npy", ".npz", ".glb"):
                key = sfx[1:]
                if kw[key] is not None and Path(kw[key]) != out:
                    raise ExportError(f"two {sfx} outputs: -o {out} and --{key} {kw[key]}; "
                                      f"give the {sfx} file once")
                kw[key] = out
            elif sfx == "":
                if kw["png_dir"] is not None and Path(kw["png_dir"]) != Path(out):
                    raise ExportError("give the PNG folder once (-o DIR or --png-dir DIR)")
                kw["png_dir"] = out
            else:
                raise ExportError(f"cannot tell the format of {out} from its suffix {sfx!r}: use "
                                  f"{', '.join(VIDEO_SUFFIXES)}, .npy, .npz, .glb or a folder")
        return cls(**kw, width=int(args.width), height=int(args.height), camera=args.camera,
                   labels=bool(args.labels), internals=bool(args.internals),
                   displacement=bool(args.displacement), flat=bool(args.flat),
                   arkit_smoothness=float(args.arkit_smoothness), glb_basis=str(args.glb_basis),
                   arkit_timecode_start=getattr(args, "arkit_timecode_start", None))

    @property
    def renders(self) -> bool:
        """True when the plan draws frames (video or PNG)."""
        return self.video is not None or self.png_dir is not None

    def check(self) -> None:
        """Raise ExportError before any work: nothing to write, an output whose folder is
        missing or takes no file (or that is a file where a folder is wanted, and vice
        versa), one file given for two outputs, a pane size out of range."""
        if not any(getattr(self, k) is not None for k in self.FILES[:-1] + self.FOLDERS):
            raise ExportError("nothing to export: give -o OUT.mp4 (or .npy/.npz/.glb/folder) or one "
                              "of --png-dir/--npy/--obj-dir/--ply-dir/--npz/--glb/--arkit")
        if self.video is not None and self.video.suffix.lower() not in VIDEO_SUFFIXES:
            raise ExportError(f"video output {self.video} must end in one of "
                              f"{', '.join(VIDEO_SUFFIXES)}")
        if self.glb is not None and Path(self.glb).suffix.lower() != ".glb":
            raise ExportError(f"{self.glb}: a glTF binary must end in .glb")
        if self.arkit is not None:
            from memorytalker.media.arkit import arkit_format

            arkit_format(self.arkit)
        if self.arkit_timecode_start is not None:
            from memorytalker.media.arkit import arkit_format, parse_timecode

            if self.arkit is None or arkit_format(self.arkit) != "csv":
                raise ExportError("--arkit-timecode-start sets the timecode of a Live Link Face "
                                  ".csv: give --arkit OUT.csv")
            parse_timecode(self.arkit_timecode_start, 60)    # the clip's rate: write_exports
        if not (np.isfinite(self.arkit_smoothness) and self.arkit_smoothness >= 0):
            raise ExportError(f"--arkit-smoothness must be a number >= 0, got {self.arkit_smoothness}")
        if self.renders:
            _check_pane_side(self.width, "width")
            _check_pane_side(self.height, "height")
        if self.glb_basis not in ("auto", "arkit", "pca"):
            raise ExportError(f"--glb-basis must be auto, arkit or pca, got {self.glb_basis!r}")
        files: set[Path] = set()
        for k in self.FILES + self.FOLDERS:   # frame folders may be shared (.png, .obj, .ply)
            p = getattr(self, k)
            if p is None:
                continue
            is_dir = k in self.FOLDERS
            check_output_path(p, is_dir=is_dir)
            key = Path(p).expanduser().resolve()
            if not is_dir and key in files:
                raise ExportError(f"{p} is given for two outputs; each file needs its own path")
            files.add(key)
        if self.run_json is None:          # the sidecar beside the first output
            first = next(getattr(self, k) for k in self.WRITE_ORDER if getattr(self, k) is not None)
            try:
                check_output_path(self.run_json_path([first]))
            except ExportError as err:
                raise ExportError(f"{err} (the run.json beside {first}; give --run-json)") from None

    def check_mesh(self, n_vertices: int, triangles: np.ndarray | None) -> None:
        """Raise ExportError before anything is written when a mesh of ``n_vertices`` (with
        ``triangles`` (F, 3), or None) cannot give one of the outputs: frames, meshes and
        glTF need the triangles, ARKit curves (and a glTF of the ARKit basis) the bundled
        head's ARKit basis."""
        from memorytalker.media.arkit import arkit_face_for

        needs = [flag for key, flag in (("video", "video"), ("png_dir", "PNG frames"),
                                        ("obj_dir", "OBJ meshes"), ("ply_dir", "PLY meshes"),
                                        ("glb", "glTF")) if getattr(self, key) is not None]
        if needs and triangles is None:
            raise ExportError(f"{', '.join(needs)} need(s) the mesh triangles, but the checkpoint "
                              "has none and the bundled face asset does not match its "
                              f"{n_vertices} vertices; nothing was written")
        arkit = arkit_face_for(n_vertices) is not None
        if self.arkit is not None and not arkit:
            raise ExportError(f"{self.arkit}: the mesh has {n_vertices} vertices and no ARKit basis "
                              "(only meshes with the bundled head's topology do): export a .glb "
                              "instead; nothing was written")
        if self.glb is not None and self.glb_basis == "arkit" and not arkit:
            raise ExportError(f"{self.glb}: the mesh ({n_vertices} vertices) has no ARKit basis; "
                              "use --glb-basis pca (or auto); nothing was written")

    def render_options(self) -> dict[str, Any]:
        """Keyword options of :func:`export_video` / :func:`export_png_sequence`."""
        return dict(width=self.width, height=self.height, camera=self.camera,
                    internals_strip=self.internals, scalars=self.displacement,
                    shading="flat" if self.flat else "smooth")

    def run_json_path(self, written: Sequence[str | os.PathLike]) -> Path:
        if self.run_json is not None:
            return Path(self.run_json)
        base = Path(written[0])
        return base.with_name(base.name + ".run.json") if base.suffix == "" else \
            base.with_suffix(".run.json")


_PLAN_FLAGS = (("png_dir", "--png-dir"), ("npy", "--npy"), ("obj_dir", "--obj-dir"),
               ("ply_dir", "--ply-dir"), ("npz", "--npz"), ("arkit", "--arkit"), ("glb", "--glb"),
               ("run_json", "--run-json"))


@dataclasses.dataclass(frozen=True)
class Pane:
    """One pane of a side-by-side export as the command line gives it: ``audio`` (a file)
    decoded with ``options`` (:class:`~memorytalker.model.decode_options.DecodeOptions`:
    checkpoint, template, overrides), labelled ``name`` (None: :func:`clip_label`)."""

    audio: Path
    options: Any
    name: str | None = None

    def argv(self) -> list[str]:
        """``AUDIO [decode options] [--name LABEL]``: what ``--pane`` takes (quoted as one)."""
        from memorytalker.model.decode_options import decode_argv

        return [str(self.audio), *decode_argv(self.options)] + (["--name", self.name] if self.name else [])

    @property
    def label(self) -> str:
        return self.name if self.name else clip_label(self.audio, self.options.overrides)


class _PaneArgumentParser(argparse.ArgumentParser):
    """The parser of one ``--pane`` value: an error is an ExportError, not an exit."""

    def error(self, message: str):  # argparse's documented hook
        raise ExportError(message)


def parse_pane(spec: str) -> Pane:
    """The :class:`Pane` of one ``--pane 'AUDIO [OPTIONS]'`` value (shell quoting inside;
    the options of :func:`~memorytalker.model.decode_options.add_decode_arguments` without
    ``--device``, and ``--name``). Raises a MemoryTalkerError naming the value and the problem
    (no audio, an unknown option, a bad or repeated slot override)."""
    from memorytalker.errors import MemoryTalkerError
    from memorytalker.model.decode_options import add_decode_arguments, decode_options

    parser = _PaneArgumentParser(prog="--pane", add_help=False)
    parser.add_argument("audio", type=Path)
    add_decode_arguments(parser, device=False)
    parser.add_argument("--name", default=None)
    try:
        args = parser.parse_args(shlex.split(spec))
        return Pane(args.audio, decode_options(args), args.name)
    except ValueError as err:                  # shlex: an unclosed quote
        raise ExportError(f"--pane {spec!r}: {err}") from None
    except MemoryTalkerError as err:
        raise ExportError(f"--pane {spec!r}: {err}") from None


def export_command(plan: ExportPlan, audio: str | os.PathLike, options: Any,
                   compare: Sequence[str | os.PathLike] = (), *, panes: Sequence[Pane] = (),
                   sound: int = 1, name: str | None = None) -> list[str]:
    """The ``memorytalker export`` command line (argv, first item ``memorytalker``) that
    writes what ``plan`` writes for ``audio`` (+ ``compare`` clips side by side, decoded the
    same way, then ``panes`` with their own options) with the
    :class:`~memorytalker.model.decode_options.DecodeOptions` ``options`` (checkpoint,
    template, overrides); ``sound``: the pane (1-based, 0: none) whose audio is the sound
    track; ``name``: the first pane's label. :func:`shell_join` it to show it; parsing it
    back gives the same plan, options and panes."""
    from memorytalker.model.decode_options import decode_argv

    cmd = ["memorytalker", "export", str(audio)]
    if plan.video is not None:
        cmd += ["-o", str(plan.video)]
    for key, flag in _PLAN_FLAGS:
        if getattr(plan, key) is not None:
            cmd += [flag, str(getattr(plan, key))]
    if compare:
        cmd += ["--compare", *[str(c) for c in compare]]
    cmd += decode_argv(options)
    if name:
        cmd += ["--name", str(name)]
    for pane in panes:
        cmd += ["--pane", shlex.join(pane.argv())]
    if sound != 1:
        cmd += ["--sound", str(int(sound))]
    if (plan.arkit is not None or plan.glb is not None) and plan.arkit_smoothness:
        cmd += ["--arkit-smoothness", repr(float(plan.arkit_smoothness))]
    if plan.arkit_timecode_start is not None:
        cmd += ["--arkit-timecode-start", plan.arkit_timecode_start]
    if plan.glb is not None and plan.glb_basis != "auto":
        cmd += ["--glb-basis", plan.glb_basis]
    if plan.renders:
        cmd += ["--width", str(plan.width), "--height", str(plan.height), "--camera", plan.camera]
        cmd += [flag for flag, on in (("--labels", plan.labels), ("--internals", plan.internals),
                                      ("--displacement", plan.displacement), ("--flat", plan.flat))
                if on]
    return cmd


def shell_join(argv: Sequence[str]) -> str:
    """``argv`` as one shell command line (what ``shlex.split`` reads back): like
    ``shlex.join``, but an argument holding single quotes and nothing else the shell expands
    in double quotes (a ``--pane`` with a quoted ``--name``) is written in double quotes,
    which reads better than ``'"'"'``."""
    out = []
    for a in map(str, argv):
        quoted = shlex.quote(a)
        if quoted != a and "'" in a and not any(c in a for c in '"\\$`!'):
            quoted = f'"{a}"'
        out.append(quoted)
    return " ".join(out)


def clip_label(audio: str | os.PathLike, overrides: Overrides | None) -> str:
    """The label of a clip's pane: the audio's stem, plus "generic" or "style xS"."""
    parts = [Path(audio).stem]
    if overrides is not None and overrides.generic:
        parts.append("generic")
    elif overrides is not None and overrides.style_scale is not None:
        parts.append(f"style x{overrides.style_scale:g}")
    return "  ".join(parts)


def _engine_triangles(engine: Engine | None, n_vertices: int) -> np.ndarray | None:
    from memorytalker.media.face import bundled_face_for

    tri = getattr(engine, "triangles", None)
    if tri is not None:
        return np.asarray(tri)
    asset = bundled_face_for(n_vertices)  # the checkpoint has no triangles: the asset's
    return None if asset is None else np.asarray(asset.triangles)


@output_set()        # each call: its outputs as one set
def write_exports(plan: ExportPlan, results: Sequence[MotionClip], *, engine: Engine | None,
                  audio_paths: Sequence[str | os.PathLike | None], audio: np.ndarray | None,
                  overrides: OverridesLike, template_path: str | os.PathLike | None = None,
                  labels: Sequence[str] | None = None, command: str = "export",
                  progress_factory: Callable[[], Progress] | None = None,
                  triangles: np.ndarray | list[np.ndarray | None] | None = None,
                  panes: Sequence[Mapping[str, Any]] | None = None,
                  sound_path: str | os.PathLike | None = None, **extra: Any) -> list[Path]:
    """Write everything ``plan`` asks for from already decoded ``results`` (1-4 clips; files
    other than video/PNG take the first): the one writer of ``memorytalker export`` and the
    studio's export dialogs. ``audio`` ((N,) float32 16 kHz) is the sound track the model
    heard; ``sound_path`` the file it came from, whose own sound (rate, channels) the video
    and the .wav beside a .glb carry when it holds that clip
    (:func:`~memorytalker.media.audio.source_audio`; else ``audio`` is used); ``labels``
    the pane labels (when ``plan.labels``); ``triangles`` (F, 3) default to the engine's (or
    the bundled face's), or a list with one per clip (side by side, each clip on its own
    mesh); ``panes``: a :func:`pane_record` per clip of a side-by-side export.
    Returns the written paths, the run.json last (its ``extra`` gets ``command``, the plan's
    render options, ``panes`` and ``extra``). The outputs are written as one set
    (:func:`~memorytalker.utils.files.output_set`): all of them, or (an error) none; what the
    mesh must allow for each (:meth:`ExportPlan.check_mesh`) is checked before any is made."""
    from memorytalker.media.audio import source_audio

    make_progress = progress_factory or NullProgress
    plan.check()
    first = results[0]
    if plan.arkit_timecode_start is not None:         # its frames at the clip's rate
        from memorytalker.media.arkit import parse_timecode, timecode_rate

        parse_timecode(plan.arkit_timecode_start, timecode_rate(float(first.fps)))
    source = source_audio(sound_path, audio) if (plan.video is not None or plan.glb is not None) \
        else None
    track_audio = {"audio_path": source} if source is not None else {"audio": audio}
    n_v = int(vertex_frames(first).shape[1])
    if triangles is None:
        triangles = _engine_triangles(engine, n_v)
    # the files that take the first clip
    first_tri = triangles[0] if isinstance(triangles, (list, tuple)) else triangles
    plan.check_mesh(n_v, first_tri)          # every output feasible before any is written
    opts = plan.render_options()
    if plan.internals:
        opts["slot_labels"] = getattr(engine, "slot_labels", None)
    shown = list(labels) if plan.labels and labels else None
    written: list[Path] = []

    def need_triangles(what: str, tri: Any = first_tri) -> Any:
        if tri is None or (isinstance(tri, (list, tuple)) and any(t is None for t in tri)):
            raise ExportError(f"{what} needs the mesh triangles, but the checkpoint has none "
                              "and the bundled face asset does not match its vertex count")
        return tri

    if plan.video is not None:
        written.append(export_video(list(results), plan.video, need_triangles("video export", triangles),
                                    **track_audio, labels=shown, progress=make_progress(), **opts))
    if plan.png_dir is not None:
        written.append(export_png_sequence(list(results), plan.png_dir, need_triangles("PNG export", triangles),
                                           labels=shown, progress=make_progress(), **opts))
    if plan.npy is not None:
        written.append(export_vertices_npy(first, plan.npy))
    if plan.npz is not None:
        # a clip without internals (a ground truth) is refused there
        written.append(export_internals_npz(cast("InferenceResult", first), plan.npz,
                                            slot_labels=getattr(engine, "slot_labels", None)))
    for folder, fmt in ((plan.obj_dir, "obj"), (plan.ply_dir, "ply")):
        if folder is not None:
            written.append(export_meshes(first, folder, fmt, need_triangles(f"{fmt.upper()} export"),
                                         progress=make_progress()))
    fits: dict[str, Any] = {}
    fit = None
    if plan.arkit is not None:
        from memorytalker.media.arkit import export_arkit

        track = audio_paths[0] if audio_paths and audio_paths[0] is not None else None
        fit = export_arkit(first, plan.arkit, smoothness=plan.arkit_smoothness,
                           timecode_start=plan.arkit_timecode_start,
                           track_path=None if track is None or not Path(track).is_file()
                           else Path(track).resolve())
        fits["arkit"] = {"path": str(plan.arkit), **fit.report()}
        written.append(Path(plan.arkit))
    if plan.glb is not None:
        from memorytalker.media.gltf import export_glb

        first_audio = audio_paths[0] if audio_paths else None
        report = export_glb(first, plan.glb, need_triangles("glTF export"), **track_audio,
                            basis=plan.glb_basis, smoothness=plan.arkit_smoothness, fit=fit,
                            extras={"audio": None if first_audio is None else str(first_audio),
                                    "checkpoint_sha256": getattr(engine, "checkpoint_sha256", None)})
        fits["glb"] = {"path": str(report.path), "audio": str(report.audio_path), "basis": report.kind,
                       "targets": report.n_targets, "keyframes": report.n_keyframes,
                       "error_mm": dict(report.error_mm)}
        written.append(Path(report.path))
        if report.audio_path is not None:          # its sound, beside it
            written.append(Path(report.audio_path))
    run_json = plan.run_json_path(written)
    written.append(write_run_json(run_json, **run_record(
        engine=engine, audio_paths=list(audio_paths), overrides=overrides, fps=float(first.fps),
        command=command, outputs=written, template_path=template_path, camera=plan.camera,
        width=plan.width, height=plan.height, labels=plan.labels, internals=plan.internals,
        displacement=plan.displacement, n_frames=[int(r.n_frames) for r in results], **fits,
        **({"panes": [dict(p) for p in panes]} if panes else {}), **extra)))
    log.info("exported %s", ", ".join(str(w) for w in written))
    return written


def run_export(args: argparse.Namespace,
               engine_factory: Callable[[Path | None], Any] | None = None, *,
               progress_factory: Callable[[], Progress] | None = None) -> int:
    """Run ``memorytalker export`` with parsed ``args``; returns the exit status (0).

    ``engine_factory(checkpoint_path_or_None)`` returns an :class:`memorytalker.model.inference.
    Engine` (default ``Engine.from_checkpoint``, checked against the overrides; one per
    checkpoint); the command's ``--template`` and overrides apply to its audio and the
    ``--compare`` clips, each ``--pane`` has its own; every output path is checked before the
    model runs. Raises MemoryTalkerError subclasses for bad input (the CLI prints them, exit 2).
    """
    from memorytalker.media.audio import load_audio
    from memorytalker.model.decode_options import decode_options
    from memorytalker.model.inference import implausible_motion
    from memorytalker.utils.progress import TqdmProgress

    plan = ExportPlan.from_args(args)
    options = decode_options(args)
    panes = ([Pane(Path(args.audio), options, args.name)] + [Pane(Path(a), options) for a in args.compare]
             + [parse_pane(spec) for spec in args.pane])
    if len(panes) > 4:
        raise ExportError(f"at most 4 clips side by side, got {len(panes)}")
    if not 0 <= args.sound <= len(panes):
        raise ExportError(f"--sound {args.sound}: give a pane from 1 to {len(panes)} (0: no sound)")
    plan.check()                      # every destination before the (slow) inference
    check_not_an_input([getattr(plan, k) for k in plan.FILES],
                       {"an audio clip": [p.audio for p in panes],
                        "the checkpoint": [p.options.checkpoint for p in panes],
                        "the template": [p.options.template for p in panes]})
    if plan.renders:
        # probe off-screen GL (a subprocess, ~1 s) and import pyvista while the model runs
        import threading

        from memorytalker.media import render

        def warm_up() -> None:
            if render.offscreen_available():
                import pyvista.plotting  # noqa: F401  (~1 s of imports, off the critical path)

        warm = threading.Thread(target=warm_up, name="gl-probe", daemon=True)
        warm.start()
    else:
        warm = None
    engines: dict[str | None, Any] = {}

    def engine_for(pane: Pane) -> Any:
        ckpt = pane.options.checkpoint
        key = None if ckpt is None else str(ckpt)
        if key not in engines:
            engines[key] = pane.options.load_engine() if engine_factory is None else engine_factory(ckpt)
        engine = engines[key]
        engine.check_overrides(pane.options.overrides)
        return engine

    used = [engine_for(p) for p in panes]     # each pane on its own model's mesh
    n_v = int(used[0].config.n_vertices)
    plan.check_mesh(n_v, _engine_triangles(used[0], n_v))   # before the (slow) inference
    templates = [p.options.load_template(e) for p, e in zip(panes, used, strict=True)]
    waves: dict[Path, np.ndarray] = {}
    results = []
    for pane, engine, template in zip(panes, used, templates, strict=False):
        if pane.audio not in waves:
            waves[pane.audio] = load_audio(pane.audio)
        log.info("inferring %s", pane.audio)
        results.append(engine.infer(waves[pane.audio], pane.options.overrides, template=template))
        warning = implausible_motion(results[-1])
        if warning:
            log.warning("%s: %s", pane.audio, warning)
    if warm is not None:  # a fast model finishes first: rendering must not see a half-imported pyvista
        warm.join()
    sound = panes[args.sound - 1] if args.sound else None
    records = [pane_record(name=p.label, kind="decoded", engine=e, audio_path=p.audio,
                           overrides=p.options.overrides, template_path=p.options.template)
               for p, e in zip(panes, used, strict=True)] if len(panes) > 1 else None
    meshes = [_engine_triangles(e, int(e.config.n_vertices)) for e in used]
    write_exports(plan, results, engine=used[0], audio_paths=[p.audio for p in panes],
                  triangles=meshes if len(panes) > 1 else meshes[0],
                  audio=None if sound is None else waves[sound.audio], overrides=options.overrides,
                  template_path=options.template, labels=[p.label for p in panes], command="export",
                  progress_factory=progress_factory or (lambda: TqdmProgress()), panes=records,
                  sound_path=None if sound is None else sound.audio,
                  sound=None if sound is None else str(sound.audio))
    return 0
