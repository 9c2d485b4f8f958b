"""The vertices of one clip, computed by chunks of frames when they are first read.

A decode keeps only what is small (per-frame decoder inputs, (T, c) floats); the (T, V, 3)
float32 vertices of a 10-minute clip would be 1 GB. :class:`VertexTrack` stands for that array:
``track[t]`` is the (V, 3) float32 frame ``t`` in metres, ``track[a:b]`` a (b - a, V, 3) block,
``np.asarray(track)`` the whole array (only for what really needs it all at once). Frames are
computed in fixed chunks of :data:`CHUNK_SECONDS` (the same chunk whoever asks first, so a
frame is bit for bit the same however it was reached) and kept in one process-wide LRU cache of
at most :data:`CACHE_BYTES`, shared by every track. ``prefetch`` computes chunks ahead (a
worker thread does that, so the GUI thread rarely computes).

Chunks are stored as offsets from the template, float32 (exact) or float16 (``storage=
"float16"``: half the memory; the error is at most half a float16 step of the largest
offset, ~0.008 mm for offsets below 32 mm: see :func:`float16_error_mm`).
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from numpy.typing import DTypeLike

__all__ = ["VertexTrack", "CHUNK_SECONDS", "CACHE_BYTES", "float16_error_mm", "chunk_cache",
           "vertex_frames", "iter_vertex_chunks", "frame_blocks"]

#: Frames per chunk, in seconds of clip (60 frames at 30 fps: 3.4 MB of float32 offsets for
#: the 4,706-vertex face; a seek to a frame not cached costs one chunk).
CHUNK_SECONDS = 2.0
#: Budget of the cache shared by every track in the process (bytes of stored offsets:
#: ~75 s of the bundled face in float32).
CACHE_BYTES = 128 * 1024 * 1024

_READONLY = np.zeros(0, np.float32)
_READONLY.setflags(write=False)

#: What indexes a track's frames: a frame, a slice, frame indices or a mask (an array or a
#: list), or a tuple whose first item is one of those (or ``...``) and the rest index (V, 3).
FrameKey = int | np.integer | slice | np.ndarray | list[int] | list[bool] | tuple[Any, ...]


class _ChunkCache:
    """Process-wide LRU of computed chunks: ``{(track id, chunk): (n, V, 3) offsets}``."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = int(max_bytes)
        self.nbytes = 0
        self._items: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple[int, int]) -> np.ndarray | None:
        with self._lock:
            arr = self._items.get(key)
            if arr is not None:
                self._items.move_to_end(key)
            return arr

    def put(self, key: tuple[int, int], arr: np.ndarray) -> None:
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self.nbytes -= old.nbytes
            self._items[key] = arr
            self.nbytes += arr.nbytes
            while self.nbytes > self.max_bytes and len(self._items) > 1:
                _, dropped = self._items.popitem(last=False)
                self.nbytes -= dropped.nbytes

    def forget(self, track_id: int) -> None:
        with self._lock:
            for key in [k for k in self._items if k[0] == track_id]:
                self.nbytes -= self._items.pop(key).nbytes

    def holds(self, key: tuple[int, int]) -> bool:
        with self._lock:
            return key in self._items


chunk_cache = _ChunkCache(CACHE_BYTES)
_ids = iter(range(1, 1 << 62))
_ids_lock = threading.Lock()


def float16_error_mm(max_offset_m: float) -> float:
    """Largest rounding error (mm) of float16 offsets up to ``max_offset_m`` metres: half the
    float16 spacing at that magnitude (10 mantissa bits)."""
    x = abs(float(max_offset_m))
    if x == 0.0:
        return 0.0
    return float(np.spacing(np.float16(x))) / 2.0 * 1000.0


class VertexTrack:
    """(T, V, 3) float32 vertices in metres = ``template`` + offsets computed by chunks.

    Args:
        template: (V, 3) float32 neutral face, metres.
        n_frames: T.
        compute: ``compute(a, b) -> (b - a, V, 3)`` float32 offsets of frames ``a..b-1``
            (called with the bounds of one chunk at a time, from any thread).
        fps: clip frame rate (sets the chunk length, :data:`CHUNK_SECONDS`).
        storage: "float32" (exact) or "float16" (half the cache memory, see the module doc).
        chunk_frames: frames per chunk (default ``round(CHUNK_SECONDS * fps)``).
    Array-like: ``shape``, ``dtype`` (float32), ``ndim``, ``len``, ``nbytes`` (of the full
    array), indexing by an int, a slice or ``(frames, ...)``; ``np.asarray`` materialises it.
    Read-only (``flags.writeable`` is False; arrays handed out are read-only).
    """

    def __init__(self, template: np.ndarray, n_frames: int, compute: Callable[[int, int], Any], *,
                 fps: float = 30.0, storage: str = "float32", chunk_frames: int | None = None) -> None:
        if storage not in ("float32", "float16"):
            raise ValueError(f"storage must be 'float32' or 'float16', got {storage!r}")
        self.template = np.asarray(template, dtype=np.float32)
        self.template.setflags(write=False)
        self.n_frames = int(n_frames)
        self.storage = storage
        self.chunk_frames = max(1, int(chunk_frames or round(CHUNK_SECONDS * float(fps))))
        self._compute = compute
        self._locks = [threading.Lock() for _ in range(self.n_chunks)]
        with _ids_lock:
            self._id = next(_ids)
        weakref.finalize(self, chunk_cache.forget, self._id)

    # -- array protocol ----------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.n_frames, int(self.template.shape[0]), 3)

    dtype = np.dtype(np.float32)
    ndim = 3

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def nbytes(self) -> int:
        return self.size * 4

    @property
    def flags(self) -> Any:            # numpy's flagsobj (not a public name)
        return _READONLY.flags

    def __len__(self) -> int:
        return self.n_frames

    def __array__(self, dtype: DTypeLike | None = None, copy: bool | None = None) -> np.ndarray:
        out = self.frames(0, self.n_frames)
        return out if dtype is None else out.astype(dtype, copy=False)

    def __getitem__(self, key: FrameKey) -> np.ndarray:
        if isinstance(key, tuple):
            if not key:
                return np.asarray(self)
            first, rest = key[0], key[1:]
            if first is Ellipsis:
                return np.asarray(self)[key]
            block = self[first]
            if not rest:
                return block
            return block[rest] if isinstance(first, (int, np.integer)) else block[(slice(None),) + rest]
        if isinstance(key, (int, np.integer)):
            t = int(key)
            if t < 0:
                t += self.n_frames
            if not 0 <= t < self.n_frames:
                raise IndexError(f"frame {key} out of range for {self.n_frames} frames")
            return self.frame(t)
        if isinstance(key, slice):
            start, stop, step = key.indices(self.n_frames)
            if step == 1:
                return self.frames(start, max(start, stop))
            return self._gather(np.arange(start, stop, step))
        idx = np.asarray(key)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        return self._gather(idx.astype(np.int64))

    def copy(self) -> np.ndarray:
        """The whole (T, V, 3) float32 array (a writable copy)."""
        out = self.frames(0, self.n_frames)
        out.setflags(write=True)
        return out

    def reshape(self, *shape: int) -> np.ndarray:
        return np.asarray(self).reshape(*shape)

    def __repr__(self) -> str:
        return (f"VertexTrack(shape={self.shape}, chunks={self.n_chunks} x {self.chunk_frames} "
                f"frames, storage={self.storage})")

    # -- frames ------------------------------------------------------------------------------
    @property
    def n_chunks(self) -> int:
        return max(1, -(-self.n_frames // self.chunk_frames))

    def chunk_of(self, frame: int) -> int:
        return min(max(0, int(frame)), self.n_frames - 1) // self.chunk_frames

    def chunk_bounds(self, chunk: int) -> tuple[int, int]:
        a = chunk * self.chunk_frames
        return a, min(a + self.chunk_frames, self.n_frames)

    def is_cached(self, frame: int) -> bool:
        """True when ``frame`` can be read without computing."""
        return chunk_cache.holds((self._id, self.chunk_of(frame)))

    def _offsets(self, chunk: int, keep: bool = True) -> np.ndarray:
        """(n, V, 3) stored offsets of one chunk (computed once while cached; ``keep`` False:
        a chunk not cached is computed and not stored)."""
        key = (self._id, chunk)
        arr = chunk_cache.get(key)
        if arr is not None:
            return arr
        with self._locks[chunk]:
            arr = chunk_cache.get(key)
            if arr is None:
                a, b = self.chunk_bounds(chunk)
                arr = np.asarray(self._compute(a, b), dtype=np.float32)
                if arr.shape != (b - a,) + self.template.shape:
                    raise RuntimeError(f"offsets of frames {a}..{b} have shape {arr.shape}")
                if self.storage == "float16":
                    arr = arr.astype(np.float16)
                arr.setflags(write=False)
                if keep:
                    chunk_cache.put(key, arr)
            return arr

    def frame(self, t: int) -> np.ndarray:
        """(V, 3) float32 vertices of frame ``t`` (read-only)."""
        c = self.chunk_of(t)
        off = self._offsets(c)[int(t) - c * self.chunk_frames]
        out = self.template + off
        out.setflags(write=False)
        return out

    def frames(self, a: int, b: int) -> np.ndarray:
        """(b - a, V, 3) float32 vertices of frames ``a..b-1`` (read-only)."""
        a, b = max(0, int(a)), min(self.n_frames, int(b))
        out = np.empty((max(0, b - a),) + self.template.shape, dtype=np.float32)
        for c0, c1, off in self.iter_chunks(a, b):
            np.add(self.template[None], off, out=out[c0 - a:c1 - a])
        out.setflags(write=False)
        return out

    def _gather(self, idx: np.ndarray) -> np.ndarray:
        idx = np.where(idx < 0, idx + self.n_frames, idx)
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_frames):
            raise IndexError(f"frame index out of range for {self.n_frames} frames")
        out = np.stack([self.frame(int(t)) for t in idx]) if idx.size else \
            np.empty((0,) + self.template.shape, np.float32)
        out.setflags(write=False)
        return out

    def iter_chunks(self, a: int = 0, b: int | None = None, *, keep: bool = True
                    ) -> Iterator[tuple[int, int, np.ndarray]]:
        """``(start, end, offsets)`` of frames ``a..b-1`` chunk by chunk, offsets (end - start,
        V, 3) in the storage dtype: the way to stream a long clip (writers, metrics).
        ``keep`` False: chunks not cached yet are computed without entering the cache (a scan
        of a long clip does not push out the frames near the playhead)."""
        b = self.n_frames if b is None else min(int(b), self.n_frames)
        t = max(0, int(a))
        while t < b:
            c = t // self.chunk_frames
            c0, c1 = self.chunk_bounds(c)
            off = self._offsets(c, keep=keep)
            e = min(c1, b)
            yield t, e, off[t - c0:e - c0]
            t = e

    def prefetch(self, frame: int, *, ahead: int = 1, behind: int = 0,
                 cancelled: Callable[[], bool] | None = None) -> int:
        """Compute the chunk of ``frame`` and ``ahead`` chunks after it (``behind`` before);
        returns how many were computed. Stops early when ``cancelled()`` turns true."""
        c = self.chunk_of(frame)
        done = 0
        order = [c] + [c + i for i in range(1, ahead + 1)] + [c - i for i in range(1, behind + 1)]
        for k in order:
            if cancelled is not None and cancelled():
                break
            if 0 <= k < self.n_chunks and not chunk_cache.holds((self._id, k)):
                self._offsets(k)
                done += 1
        return done


def vertex_frames(source: Any) -> Any:
    """The (T, V, 3) vertices of ``source`` (an InferenceResult-like object with ``vertices``,
    or the vertices themselves) as something with ``shape`` and frame indexing: a
    :class:`VertexTrack` stays lazy, anything else becomes a numpy array."""
    v = getattr(source, "vertices", source)
    if isinstance(v, (VertexTrack, np.ndarray)):
        return v
    return np.asarray(v)


def iter_vertex_chunks(source: Any, *, offsets: bool = False, keep: bool = True) -> Iterator[np.ndarray]:
    """(n, V, 3) float32 blocks of ``source``'s vertices in frame order (each block one chunk
    of a :class:`VertexTrack`, or the whole array): for writers of long clips. ``offsets``:
    the offsets from ``source.template`` instead (a track's stored offsets, as they are);
    ``keep``: as for :meth:`VertexTrack.iter_chunks`."""
    v = vertex_frames(source)
    if isinstance(v, VertexTrack):
        for _, _, off in v.iter_chunks(keep=keep):
            yield off if offsets else v.template[None] + off
    else:
        arr = np.asarray(v, dtype=np.float32)
        yield arr - np.asarray(source.template, np.float32)[None] if offsets else arr


def frame_blocks(source: Any, step: int = 256) -> Iterator[tuple[int, int, np.ndarray]]:
    """``(a, b, vertices)`` of frames ``a..b-1`` of ``source`` (anything :func:`vertex_frames`
    takes) in frame order, (b - a, V, 3) float32 blocks: a VertexTrack's own chunks, an
    array's ``step`` frames. For readers that pass over a long clip more than once (each
    pass computes the chunks the cache no longer holds)."""
    v = vertex_frames(source)
    n = int(v.shape[0])
    size = int(getattr(v, "chunk_frames", step))
    for a in range(0, n, size):
        b = min(a + size, n)
        yield a, b, np.asarray(v[a:b], dtype=np.float32)
