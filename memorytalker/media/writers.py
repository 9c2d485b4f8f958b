"""The file writers of an export that draw nothing: FaceFormer ``.npy`` vertices, per-frame
OBJ/PLY meshes, the internals ``.npz``; and the frame folder they share with the PNG frames.

Shapes: ``T`` frames, ``V`` vertices, ``F`` triangles, ``n`` memory slots, ``c`` memory
channels; vertices in metres. Vertices are read chunk by chunk
(:func:`~memorytalker.model.vertex_track.iter_vertex_chunks`): a long clip never exists as
one (T, V, 3) array.

Every writer goes through a temporary file (or folder) in the destination's own directory
and ``os.replace`` (:mod:`memorytalker.utils.files`): a failed, cancelled or interrupted
(Ctrl-C, SIGTERM) export removes its partial output and leaves whatever was at the
destination before untouched; every destination is checked before the work starts, and one
export at a time may write a destination. Bad input, an unwritable destination, a full disk
and a cancelled export raise :class:`~memorytalker.errors.ExportError` (a cancellation raises
its subclass :class:`ExportCancelled`).
"""

from __future__ import annotations

import contextlib
import json
import os
import zipfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from memorytalker.errors import ExportError
from memorytalker.media import render
from memorytalker.media.provenance import overrides_dict
from memorytalker.model.vertex_track import iter_vertex_chunks, vertex_frames
from memorytalker.utils.files import (
    atomic_output,
    check_output_path,
    claim_output,
    commit_output,
    output_error,
    remove_path,
    remove_stale_siblings,
    temp_sibling,
)
from memorytalker.utils.progress import Cancelled, NullProgress, Progress
from memorytalker.utils.signals import signals_deferred

if TYPE_CHECKING:  # pragma: no cover
    from memorytalker.model.clip import MotionClip
    from memorytalker.model.inference import InferenceResult

__all__ = ["ExportCancelled", "frame_name", "frame_folder", "export_vertices_npy", "write_obj",
           "write_ply", "export_meshes", "export_internals_npz"]


class ExportCancelled(ExportError):
    """The user cancelled the export; the partial output was removed."""


# --------------------------------------------------------------------------------------------
# Frame folders (PNG frames, OBJ/PLY meshes)
# --------------------------------------------------------------------------------------------

_FRAME_DIGITS = 5


def frame_name(prefix: str, t: int, n: int, suffix: str) -> str:
    """The file name of frame ``t`` of ``n``: ``prefix``, ``t`` zero-padded to 5 digits (more
    when ``n`` needs them), ``suffix`` (``frame_00007.png``)."""
    return f"{prefix}{t:0{max(_FRAME_DIGITS, len(str(n - 1)))}d}{suffix}"


@contextlib.contextmanager
def frame_folder(dest: Path, prefix: str, suffix: str) -> Iterator[Path]:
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
        with frame_folder(dest, prefix, suffix) as tmp:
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
                write(tmp / frame_name(prefix, t, n, suffix), verts[t], tri, **faces,
                      comment=f"MemoryTalker frame {t}")
                progress.advance()
    finally:
        progress.close()
    return dest


_INTERNAL_ARRAYS = ("key_address", "content_logits", "style_features", "style_weights",
                    "predicted_style_weights", "stylised_memory", "generic_memory",
                    "retrieved", "generic_retrieved")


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
    data["overrides"] = np.array(json.dumps(overrides_dict(result.overrides)))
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
