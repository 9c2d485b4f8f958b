"""Helpers for the FaceFormer on-disk layout (VOCASET, BIWI and the synthetic corpus).

The layout (FaceFormer's preprocessing, also written by ``memorytalker data synth
--faceformer``)::

    ROOT/vertices_npy/<subject>_<tag><NN>.npy   (frames, 3V) float, metres
    ROOT/wav/<same stem>.wav                    speech (any rate; consumers resample to 16 kHz)
    ROOT/templates.pkl                          pickle {subject: (V, 3)}, latin-1 encoded

Everything here reads headers or small files only; vertex arrays are read by the dataset when
an item is accessed.
"""

from __future__ import annotations

import logging
import pickle
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from memorytalker.errors import DatasetError
from memorytalker.utils.files import check_input_file

log = logging.getLogger(__name__)

#: ``<subject>_<letters><digits>``: FaceTalk_170728_03272_TA_sentence01, F2_e01, F2_01, S01_sentence05.
_NAME_RE = re.compile(r"^(?P<subject>.+)_(?P<tag>[A-Za-z]*)(?P<num>\d+)$")


def parse_sequence_name(stem: str) -> tuple[str, int]:
    """Split a sequence file stem into ``(subject, sentence)``.

    ``"FaceTalk_170728_03272_TA_sentence01" -> ("FaceTalk_170728_03272_TA", 1)``,
    ``"F2_e01" -> ("F2", 1)``, ``"S03_sentence12" -> ("S03", 12)``.
    The subject is everything before the last underscore; the sentence number is the run of
    digits that ends the name. Raises ``ValueError`` for a name without that shape.
    """
    m = _NAME_RE.match(stem)
    if m is None:
        raise ValueError(f"{stem!r} is not <subject>_<sentenceNN>")
    return m.group("subject"), int(m.group("num"))


#: The only globals a dataset pickle may name: numpy arrays, dtypes and scalars, and plain
#: containers. Anything else (a class, a function to call) is refused before it runs.
_SAFE_PICKLE_GLOBALS = frozenset({
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
    ("numpy", "ndarray"), ("numpy", "dtype"), ("numpy", "array"), ("collections", "OrderedDict"),
    ("builtins", "bytearray"), ("_codecs", "encode"),  # protocol-2 pickles carry array bytes as text
})


class _ArrayUnpickler(pickle.Unpickler):
    """An unpickler that builds numpy arrays and containers and nothing else."""

    def find_class(self, module: str, name: str):
        if (module, name) in _SAFE_PICKLE_GLOBALS:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refused {module}.{name}: only numpy arrays and plain containers are read")


def read_pickle_latin1(path: Path, what: str) -> Any:
    """Unpickle ``path`` with ``encoding="latin-1"`` (Python-2 pickles of numpy arrays).

    A restricted unpickler: only numpy arrays, dtypes, scalars and plain containers are built,
    so a pickle that would run code is refused without running it. Raises
    :class:`DatasetError` naming ``path`` when it is missing, unreadable or refused.
    """
    path = check_input_file(path, DatasetError, what)
    if not path.is_file():
        raise DatasetError(f"{what} not found: {path}")
    try:
        with path.open("rb") as f:
            return _ArrayUnpickler(f, encoding="latin-1").load()
    except Exception as exc:  # any unpickling failure is a bad file
        raise DatasetError(f"cannot read {what} {path}: {type(exc).__name__}: {exc}") from exc


def read_templates(path: Path) -> dict[str, np.ndarray]:
    """Read ``templates.pkl``: ``{subject: (V, 3) float32}``.

    Values given flat as ``(3V,)`` are reshaped. Raises :class:`DatasetError` naming the file
    and the subject for anything that is not a finite (V, 3) array.
    """
    path = Path(path)
    raw = read_pickle_latin1(path, "templates file")
    if not isinstance(raw, Mapping):
        raise DatasetError(f"templates file {path} holds a {type(raw).__name__}, "
                           "expected a dict {subject: (V, 3) array}")
    out: dict[str, np.ndarray] = {}
    for key, value in raw.items():
        subject = key.decode("latin-1") if isinstance(key, bytes) else str(key)
        try:
            arr = np.asarray(value, dtype=np.float32)
        except (TypeError, ValueError) as exc:
            raise DatasetError(f"template of subject {subject!r} in {path} is not numeric: "
                               f"{exc}") from exc
        if arr.ndim == 1 and arr.size % 3 == 0:
            arr = arr.reshape(-1, 3)
        if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] == 0:
            raise DatasetError(f"template of subject {subject!r} in {path} has shape "
                               f"{tuple(np.shape(value))}, expected (V, 3)")
        if not np.all(np.isfinite(arr)):
            raise DatasetError(f"template of subject {subject!r} in {path} has NaN/inf values")
        out[subject] = np.ascontiguousarray(arr)
    if not out:
        raise DatasetError(f"templates file {path} is empty")
    return out


@dataclass(frozen=True)
class NpyHeader:
    """Shape and dtype of a ``.npy`` file, read from its header without loading the data."""

    path: Path
    shape: tuple[int, ...]
    dtype: np.dtype
    fortran_order: bool


def read_npy_header(path: Path) -> NpyHeader:
    """Read the header of ``path`` and check that the file holds all the data it announces.

    Raises :class:`DatasetError` naming the file for a missing, non-npy, object-dtype or
    truncated file.
    """
    path = check_input_file(path, DatasetError, "vertex file")
    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
            elif version in ((2, 0), (3, 0)):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
            else:  # pragma: no cover - numpy only writes 1.0-3.0
                raise ValueError(f"unsupported npy version {version}")
            offset = f.tell()
    except FileNotFoundError as exc:
        raise DatasetError(f"vertex file not found: {path}") from exc
    except Exception as exc:  # header parse errors come in many types
        raise DatasetError(f"cannot read {path}: not a valid .npy file ({exc})") from exc
    if dtype.hasobject:
        raise DatasetError(f"{path} holds Python objects (dtype {dtype}); "
                           "expected a numeric (frames, 3V) array")
    need = offset + int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if size < need:
        raise DatasetError(f"{path} is truncated: {size} bytes, header announces {need}")
    return NpyHeader(path, tuple(int(s) for s in shape), dtype, bool(fortran))


def _indices_from_array(arr: Any, source: str, n_vertices: int | None) -> np.ndarray:
    idx = np.asarray(arr)
    if idx.dtype == bool:
        idx = np.flatnonzero(idx)
    idx = idx.reshape(-1)
    if idx.size == 0:
        raise DatasetError(f"vertex index set from {source} is empty")
    if not np.issubdtype(idx.dtype, np.integer):
        if np.issubdtype(idx.dtype, np.floating) and np.all(np.isfinite(idx)) \
                and np.all(idx == np.round(idx)):
            idx = idx.astype(np.int64)
        else:
            raise DatasetError(f"vertex indices from {source} are not integers "
                               f"(dtype {idx.dtype})")
    idx = idx.astype(np.int64)
    if idx.min() < 0 or (n_vertices is not None and idx.max() >= n_vertices):
        raise DatasetError(f"vertex indices from {source} lie in [{idx.min()}, {idx.max()}], "
                           f"outside the mesh's 0..{n_vertices - 1 if n_vertices else '?'}")
    return np.unique(idx)


#: FLAME_masks.pkl regions used for each index set. Upper face = forehead + eye_region (the
#: choice of CodeTalker-style FDD evaluations on VOCASET); lips = FLAME's 'lips'.
FLAME_LIP_REGIONS: tuple[str, ...] = ("lips",)
FLAME_UPPER_FACE_REGIONS: tuple[str, ...] = ("forehead", "eye_region")


def load_vertex_indices(spec: Any, role: str, n_vertices: int | None = None) -> np.ndarray | None:
    """Turn a user's vertex-index specification into a sorted unique (K,) int64 array.

    ``spec`` is one of: ``None`` (returns ``None``); an array/sequence of indices (or a boolean
    mask of length V); a path to ``.npy`` (array of indices or mask), ``.txt``/``.csv``
    (integers separated by whitespace or commas) or ``FLAME_masks.pkl`` (a latin-1 pickle
    ``{region: indices}``; ``role="lips"`` takes ``'lips'``, ``role="upper_face"`` takes the
    union of ``'forehead'`` and ``'eye_region'``). Raises :class:`DatasetError` naming the file
    for a missing/unreadable file, non-integer or out-of-range indices.
    """
    if spec is None:
        return None
    if isinstance(spec, (str, Path)):
        path = check_input_file(spec, DatasetError, f"{role} index file")
        if not path.is_file():
            raise DatasetError(f"{role} index file not found: {path}")
        suffix = path.suffix.lower()
        if suffix == ".pkl":
            masks = read_pickle_latin1(path, f"{role} mask file")
            if not isinstance(masks, Mapping):
                raise DatasetError(f"{path} holds a {type(masks).__name__}, expected a dict "
                                   "{region: vertex indices} like FLAME_masks.pkl")
            regions = FLAME_LIP_REGIONS if role == "lips" else FLAME_UPPER_FACE_REGIONS
            missing = [r for r in regions if r not in masks]
            if missing:
                raise DatasetError(f"{path} has no region {missing[0]!r} (needed for {role}); "
                                   f"regions present: {sorted(map(str, masks))}")
            parts = [np.asarray(masks[r]).reshape(-1) for r in regions]
            return _indices_from_array(np.concatenate(parts), f"{path} {list(regions)}",
                                       n_vertices)
        if suffix == ".npy":
            try:
                arr = np.load(path, allow_pickle=False)
            except Exception as exc:
                raise DatasetError(f"cannot read {role} index file {path}: {exc}") from exc
            return _indices_from_array(arr, str(path), n_vertices)
        try:
            text = path.read_text(encoding="utf-8")
            tokens = [t for t in re.split(r"[\s,;]+", text.strip()) if t]
            values = [float(t) for t in tokens]
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise DatasetError(f"cannot read {role} index file {path}: expected integers "
                               f"separated by spaces, commas or newlines ({exc})") from exc
        return _indices_from_array(np.asarray(values), str(path), n_vertices)
    return _indices_from_array(spec, f"the given {role} indices", n_vertices)
