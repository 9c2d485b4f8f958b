"""Helpers for the FaceFormer on-disk layout (VOCASET, BIWI and the synthetic corpus).

The layout (FaceFormer's preprocessing, also written by ``memorytalker data synth
--faceformer``)::

    ROOT/vertices_npy/<subject>_<tag><NN>.npy   (frames, 3V) float, metres
    ROOT/wav/<same stem>.wav                    speech (any rate; consumers resample to 16 kHz)
    ROOT/templates.pkl                          pickle {subject: (V, 3)}, latin-1 encoded

Everything here reads headers or small files only; vertex arrays are read by the dataset when
an item is accessed. ``templates.pkl`` is read by
:func:`memorytalker.media.face.read_templates` (templates are faces: the template loaders
read it too).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from memorytalker.errors import DatasetError
from memorytalker.utils.files import check_input_file, read_pickle_latin1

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
            masks = read_pickle_latin1(path, f"{role} mask file", DatasetError)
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
