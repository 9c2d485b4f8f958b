"""The open head asset: neutral mesh, 52 ARKit blendshapes, identity axes and vertex sets.

The asset (``assets/face/head.npz``, built by ``scripts/build_face_asset.py`` from the CC0
MakeHuman base mesh and "Face Units" in the anny wheel) is read with :func:`load_face_asset`.
All coordinates are metres, Y up, +Z forward (the face looks along +Z), +X = the face's left.

Typical use::

    face = load_face_asset()
    tpl = face.template({"gender": 0.6, "lip_fullness": -0.3})     # (V, 3)
    verts = face.blend(weights, template=tpl)                        # (T, V, 3)
    gap_m = face.lip_gap(verts)                                      # (T,) metres
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from memorytalker.errors import DatasetError, TemplateError
from memorytalker.paths import default_face_asset
from memorytalker.utils.files import check_input_file, read_pickle_latin1

log = logging.getLogger(__name__)

_REQUIRED_KEYS = (
    "neutral",
    "triangles",
    "blendshapes",
    "blendshape_names",
    "part_labels",
    "part_names",
    "lip_indices",
    "upper_face_indices",
    "identity_deltas",
    "identity_names",
    "lip_gap_pairs",
)


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class FaceAsset:
    """A head mesh with ARKit blendshapes; every array is read-only.

    Attributes (V vertices, F triangles, K identity axes):
        neutral: (V,3) float32, metres.
        triangles: (F,3) int32 vertex indices.
        blendshapes: (52,V,3) float32 deltas in metres (stored f16), ARKit order of
            ``blendshape_names``.
        blendshape_names: the 52 ARKit names (``jawOpen``, ``mouthClose``, ...).
        part_labels: (V,) uint8 index into ``part_names``
            (``skin, mouth_cavity, teeth, tongue, eyes``).
        lip_indices: (L,) int64 lip vertices (LVE metric, lip loss).
        upper_face_indices: (U,) int64 upper-face vertices (FDD metric); disjoint from lips.
        identity_deltas: (K,V,3) float32 identity shape deltas in metres (coefficient 1).
        identity_names: the K identity axis names (``gender``, ``age``, ...).
        lip_gap_pairs: (P,2) int64 [upper-lip, lower-lip] vertex pairs on the midline.
        path: the file it was read from; sha256: hex digest of that file's bytes.
        info: build metadata (source, licence, axes...).
    """

    neutral: np.ndarray
    triangles: np.ndarray
    blendshapes: np.ndarray
    blendshape_names: tuple[str, ...]
    part_labels: np.ndarray
    part_names: tuple[str, ...]
    lip_indices: np.ndarray
    upper_face_indices: np.ndarray
    identity_deltas: np.ndarray
    identity_names: tuple[str, ...]
    lip_gap_pairs: np.ndarray
    path: Path | None = None
    sha256: str = ""
    info: Mapping[str, Any] = field(default_factory=dict)

    # ---------------------------------------------------------------- properties
    @property
    def n_vertices(self) -> int:
        return int(self.neutral.shape[0])

    @property
    def n_blendshapes(self) -> int:
        return len(self.blendshape_names)

    def blendshape_index(self, name: str) -> int:
        """Index of an ARKit name in ``blendshape_names`` (TemplateError if unknown)."""
        try:
            return self.blendshape_names.index(name)
        except ValueError:
            raise TemplateError(
                f"unknown blendshape {name!r}; valid names: {', '.join(self.blendshape_names)}"
            ) from None

    def part_mask(self, part: str) -> np.ndarray:
        """(V,) bool mask of the vertices of one part (``skin``, ``teeth``, ...)."""
        if part not in self.part_names:
            raise TemplateError(f"unknown part {part!r}; valid parts: {', '.join(self.part_names)}")
        return self.part_labels == self.part_names.index(part)

    # ---------------------------------------------------------------- shapes
    def template(self, coeffs: Mapping[str, float] | None = None) -> np.ndarray:
        """Neutral shape of a speaker: ``neutral + sum_k coeffs[k] * identity_deltas[k]``.

        Args:
            coeffs: identity axis name -> coefficient (about [-1, 1] is the designed range);
                missing axes are 0.
        Returns:
            (V,3) float32 array in metres (a new, writable array).
        Raises:
            TemplateError: for an unknown axis name (the message lists the valid ones) or a
                non-finite coefficient.
        """
        out = self.neutral.astype(np.float32, copy=True)
        for name, value in (coeffs or {}).items():
            if name not in self.identity_names:
                raise TemplateError(
                    f"unknown identity coefficient {name!r}; valid names: "
                    f"{', '.join(self.identity_names)}"
                )
            v = float(value)
            if not np.isfinite(v):
                raise TemplateError(f"identity coefficient {name!r} is not finite: {value!r}")
            out += np.float32(v) * self.identity_deltas[self.identity_names.index(name)]
        return out

    def clamp_weights(self, weights: np.ndarray) -> np.ndarray:
        """ARKit weights (...,52) as float32 with ``mouthClose <= jawOpen`` (a copy).

        mouthClose is a corrective for an open jaw: on its own it folds the lower lip over
        the upper one, so it is limited to the jawOpen weight of the same frame.
        """
        w = np.array(weights, dtype=np.float32, copy=True)
        if w.shape[-1:] != (self.n_blendshapes,):
            raise TemplateError(
                f"blendshape weights must have {self.n_blendshapes} values in the last axis, "
                f"got shape {w.shape}"
            )
        jaw = self.blendshape_names.index("jawOpen")
        close = self.blendshape_names.index("mouthClose")
        w[..., close] = np.minimum(w[..., close], np.maximum(w[..., jaw], 0.0))
        return w

    def blend(self, weights: np.ndarray, template: np.ndarray | None = None) -> np.ndarray:
        """Vertices for ARKit weights: ``template + clamp(weights) @ blendshapes``.

        Args:
            weights: (T,52) or (52,) ARKit weights (usually in [0,1]), order of
                ``blendshape_names``; mouthClose is clamped to <= jawOpen per frame.
            template: (V,3) neutral shape of the speaker in metres; default ``neutral``.
        Returns:
            (T,V,3) float32 vertices in metres (T = 1 for a (52,) input).
        Raises:
            TemplateError: wrong weight or template shape, non-finite values.
        """
        w = self.clamp_weights(np.atleast_2d(np.asarray(weights, dtype=np.float32)))
        if w.ndim != 2:
            raise TemplateError(f"blendshape weights must be (T, 52) or (52,), got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise TemplateError("blendshape weights contain NaN or inf")
        base = self.neutral if template is None else np.asarray(template, dtype=np.float32)
        if base.shape != self.neutral.shape:
            raise TemplateError(
                f"template has shape {base.shape}, the face asset needs {self.neutral.shape}"
            )
        flat = self.blendshapes.reshape(self.n_blendshapes, -1)
        out = (w @ flat).reshape(len(w), self.n_vertices, 3)
        out += base[None]
        return out.astype(np.float32, copy=False)

    def lip_gap(self, vertices: np.ndarray) -> np.ndarray:
        """Vertical lip opening on the midline, metres.

        Mean over ``lip_gap_pairs`` of ``y[upper] - y[lower]``. About 1 mm with the lips
        closed at rest (vertices of the two lips do not coincide), tens of mm with the jaw
        open, negative when the lips press into / roll over each other.

        Args:
            vertices: (T,V,3) or (V,3) metres.
        Returns:
            (T,) float64 (T = 1 for a (V,3) input).
        """
        v = np.asarray(vertices)
        if v.ndim == 2:
            v = v[None]
        if v.ndim != 3 or v.shape[1:] != (self.n_vertices, 3):
            raise TemplateError(
                f"vertices must be (T, {self.n_vertices}, 3) or ({self.n_vertices}, 3), "
                f"got shape {v.shape}"
            )
        up, low = self.lip_gap_pairs[:, 0], self.lip_gap_pairs[:, 1]
        return (v[:, up, 1].astype(np.float64) - v[:, low, 1].astype(np.float64)).mean(axis=1)


def lip_gap(vertices: np.ndarray, face: FaceAsset | None = None) -> np.ndarray:
    """Module-level :meth:`FaceAsset.lip_gap` (default face: the bundled asset)."""
    return (face if face is not None else _default_face()).lip_gap(vertices)


_DEFAULT: FaceAsset | None = None


def _default_face() -> FaceAsset:
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = load_face_asset()
    return _DEFAULT


def bundled_face_for(n_vertices: int) -> FaceAsset | None:
    """The bundled face asset when it has ``n_vertices`` vertices, else None (another mesh,
    or no asset installed): where its triangles and lip set apply to a model's output."""
    try:
        face = _default_face()
    except TemplateError as err:
        log.debug("no bundled face asset: %s", err)
        return None
    return face if face.neutral.shape[0] == int(n_vertices) else None


def mouth_center(template: np.ndarray) -> np.ndarray | None:
    """(3,) lip centroid of ``template`` (V, 3) metres for the "mouth" camera, or None when the
    bundled asset's lip set does not apply to this mesh (the camera then estimates the mouth)."""
    t = np.asarray(template)
    face = bundled_face_for(t.shape[0]) if t.ndim == 2 and t.shape[1:] == (3,) else None
    if face is None or not len(face.lip_indices):
        return None
    return t[face.lip_indices].astype(np.float64).mean(axis=0)


@dataclass(frozen=True, eq=False)
class FaceRegions:
    """Named face regions of a mesh: ``labels`` (V,) int16 index into ``names``."""

    labels: np.ndarray
    names: tuple[str, ...]

    def name_of(self, vertex: int) -> str:
        return self.names[int(self.labels[int(vertex)])]


REGION_NAMES = ("upper lip", "lower lip", "mouth corners", "inside the mouth", "teeth",
                "tongue", "eyes", "chin", "jaw", "cheeks", "nose", "eyelids and brows",
                "forehead", "neck", "sides and back of the head")


def face_regions(template: np.ndarray) -> FaceRegions:
    """Name the region of every vertex of ``template`` (V, 3) metres (Y up, +Z forward): lips
    (upper, lower, corners), inside the mouth, teeth, tongue, eyes, chin, jaw, cheeks, nose,
    eyelids and brows, forehead, neck, sides and back of the head.

    With the bundled face's vertex count its parts and lip set are used; any other mesh is
    split by position only (mouth a fifth of the way up the head, eyes half way), which
    is coarse but names the same regions."""
    t = np.asarray(template, dtype=np.float64)
    if t.ndim != 2 or t.shape[1] != 3 or t.shape[0] == 0:
        raise TemplateError(f"template must be (V, 3), got {t.shape}")
    idx = {n: i for i, n in enumerate(REGION_NAMES)}
    lo, hi = t.min(axis=0), t.max(axis=0)
    size = np.maximum(hi - lo, 1e-9)
    h = size[1]
    cx = 0.5 * (lo[0] + hi[0])
    x, y, z = t[:, 0] - cx, t[:, 1], t[:, 2]
    face = bundled_face_for(t.shape[0])
    lips = np.zeros(t.shape[0], bool)
    if face is not None and len(face.lip_indices):
        lips[face.lip_indices] = True
        mouth = t[face.lip_indices].mean(axis=0)
        lip_half = float(np.abs(x[lips]).max())
        eye_mask = face.part_labels == face.part_names.index("eyes") if "eyes" in face.part_names else None
        eye_y = float(y[eye_mask].mean()) if eye_mask is not None and eye_mask.any() else lo[1] + 0.5 * h
    else:
        mouth = np.array([cx, lo[1] + 0.22 * h, hi[2]])
        lip_half = 0.14 * size[0]
        eye_y = lo[1] + 0.5 * h
        lips = (np.abs(x) < lip_half) & (np.abs(y - mouth[1]) < 0.045 * h) & (z > lo[2] + 0.85 * size[2])
    my = float(mouth[1])
    if face is not None and len(face.lip_gap_pairs):      # where the lips meet on the midline
        my = float(t[face.lip_gap_pairs.ravel(), 1].mean())
    front = z > lo[2] + 0.55 * size[2]
    labels = np.full(t.shape[0], idx["sides and back of the head"], np.int16)
    rules = [  # later rules win
        (front & (y >= eye_y + 0.12 * h), "forehead"),
        (front & (y >= eye_y - 0.07 * h) & (y < eye_y + 0.12 * h), "eyelids and brows"),
        (front & (y >= my - 0.05 * h) & (y < eye_y - 0.07 * h), "cheeks"),
        (front & (np.abs(x) < 0.12 * size[0]) & (y >= my + 0.06 * h) & (y < eye_y - 0.02 * h), "nose"),
        (front & (y < my + 0.04 * h) & (np.abs(x) >= 1.05 * lip_half), "jaw"),
        (front & (y < my - 0.04 * h) & (np.abs(x) < 1.05 * lip_half), "chin"),
        ((y < my - 0.2 * h) & ~front, "neck"),
    ]

    def part(name: str) -> np.ndarray:
        if face is None or name not in face.part_names:
            return np.zeros(t.shape[0], bool)
        return face.part_labels == face.part_names.index(name)

    rules += [(part("mouth_cavity"), "inside the mouth"),      # the lip set wins over it
              (lips & (y >= my), "upper lip"),
              (lips & (y < my), "lower lip"),
              (lips & (np.abs(x) > 0.75 * lip_half), "mouth corners"),
              (part("teeth"), "teeth"), (part("tongue"), "tongue"), (part("eyes"), "eyes")]
    for mask, name in rules:
        labels[mask] = idx[name]
    return FaceRegions(_ro(labels), REGION_NAMES)


def load_face_asset(path: str | os.PathLike[str] | None = None) -> FaceAsset:
    """Read a head asset npz (default: ``memorytalker.paths.default_face_asset()``).

    f16 deltas become float32; every array is read-only.

    Raises:
        TemplateError: missing/unreadable file, missing key or inconsistent shapes (the
            message names the file and the key).
    """
    p = check_input_file(path if path is not None else default_face_asset(), TemplateError, "face asset")
    if not p.is_file():
        raise TemplateError(f"face asset not found: {p}")
    raw = p.read_bytes()
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except Exception as exc:  # not a zip / corrupt member
        raise TemplateError(f"face asset {p} cannot be read as npz: {exc}") from exc
    for key in _REQUIRED_KEYS:
        if key not in data:
            raise TemplateError(f"face asset {p} lacks the key {key!r}")

    def names(key: str) -> tuple[str, ...]:
        return tuple(str(x) for x in data[key].reshape(-1))

    neutral = data["neutral"].astype(np.float32)
    n = neutral.shape[0] if neutral.ndim == 2 else -1
    info: dict[str, Any] = {}
    if "info_json" in data:
        try:
            info = json.loads(str(data["info_json"].reshape(-1)[0]))
        except (ValueError, IndexError) as exc:
            raise TemplateError(f"face asset {p}: key 'info_json' is not JSON: {exc}") from exc
    face = FaceAsset(
        neutral=_ro(neutral),
        triangles=_ro(data["triangles"].astype(np.int32)),
        blendshapes=_ro(data["blendshapes"].astype(np.float32)),
        blendshape_names=names("blendshape_names"),
        part_labels=_ro(data["part_labels"].astype(np.uint8)),
        part_names=names("part_names"),
        lip_indices=_ro(data["lip_indices"].astype(np.int64)),
        upper_face_indices=_ro(data["upper_face_indices"].astype(np.int64)),
        identity_deltas=_ro(data["identity_deltas"].astype(np.float32)),
        identity_names=names("identity_names"),
        lip_gap_pairs=_ro(data["lip_gap_pairs"].astype(np.int64).reshape(-1, 2)),
        path=p,
        sha256=hashlib.sha256(raw).hexdigest(),
        info=info,
    )
    checks = {
        "neutral": face.neutral.ndim == 2 and face.neutral.shape[1] == 3,
        "triangles": face.triangles.ndim == 2
        and face.triangles.shape[1] == 3
        and (face.triangles.size == 0 or (face.triangles.min() >= 0 and face.triangles.max() < n)),
        "blendshapes": face.blendshapes.shape == (len(face.blendshape_names), n, 3),
        "blendshape_names": {"jawOpen", "mouthClose"} <= set(face.blendshape_names),
        "part_labels": face.part_labels.shape == (n,),
        "identity_deltas": face.identity_deltas.shape == (len(face.identity_names), n, 3),
    }
    for key in ("lip_indices", "upper_face_indices", "lip_gap_pairs"):
        arr = getattr(face, key)
        checks[key] = arr.size > 0 and arr.min() >= 0 and arr.max() < n
    for key, ok in checks.items():
        if not ok:
            raise TemplateError(f"face asset {p}: key {key!r} has a wrong shape or content")
    log.debug("loaded face asset %s: %d vertices, sha256 %s", p, n, face.sha256[:12])
    return face


def read_templates(path: Path) -> dict[str, np.ndarray]:
    """Read a FaceFormer ``templates.pkl`` (VOCASET, BIWI, the synthetic corpus):
    ``{subject: (V, 3) float32}``, with the restricted unpickler of
    :func:`memorytalker.utils.files.read_pickle_latin1`.

    Values given flat as ``(3V,)`` are reshaped. Raises :class:`DatasetError` naming the file
    and the subject for anything that is not a finite (V, 3) array.
    """
    path = Path(path)
    raw = read_pickle_latin1(path, "templates file", DatasetError)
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


TEMPLATE_SUFFIXES = (".npy", ".obj", ".ply", ".pkl")


def load_template_file(path: str | Path) -> np.ndarray:
    """A user's neutral template, vertices only: .npy (V,3) or (3V,), .obj, .ply, or a
    FaceFormer ``templates.pkl`` as ``templates.pkl:SUBJECT`` (``templates.pkl`` alone when it
    holds one subject; read by :func:`read_templates`).

    Returns:
        (V,3) float32, in the file's units (metres expected).
    Raises:
        TemplateError: missing file, unknown suffix or subject, unreadable content, wrong shape, NaN.
    """
    return load_template_mesh(path)[0]


def load_template_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`load_template_file` plus the mesh's triangles when the file has faces.

    Returns:
        ``(vertices (V, 3) float32, triangles (F, 3) int32 or None)``: .obj / .ply faces
        (polygons fanned into triangles); .npy and .pkl carry none.
    Raises:
        TemplateError: as :func:`load_template_file`, and for faces naming missing vertices.
    """
    spec = str(path)
    faces = None
    subject = None
    if ".pkl:" in spec:
        spec, subject = spec.rsplit(":", 1)
    p = check_input_file(spec, TemplateError, "template")
    if p.is_dir():
        raise TemplateError(f"template file {p}: is a folder, not a template file")
    if not p.is_file():
        raise TemplateError(f"template file not found: {p}")
    suffix = p.suffix.lower()
    try:
        if suffix == ".pkl":
            templates = read_templates(p)
            if subject is None and len(templates) == 1:
                subject = next(iter(templates))
            if subject not in templates:
                raise TemplateError(
                    f"template file {p}: "
                    + (f"no subject {subject!r}" if subject else "name a subject as FILE.pkl:SUBJECT")
                    + f"; it holds {', '.join(sorted(templates)[:10])}{' ...' if len(templates) > 10 else ''}")
            v = templates[subject]
        elif suffix == ".npy":
            v = np.load(p, allow_pickle=False)
        elif suffix == ".obj":
            v, faces = _read_obj(p)
        elif suffix == ".ply":
            v, faces = _read_ply(p)
        else:
            raise TemplateError(f"template file {p}: unsupported type {suffix!r} "
                                "(use .npy, .obj, .ply or .pkl:SUBJECT)")
    except TemplateError:
        raise
    except Exception as exc:
        raise TemplateError(f"template file {p} cannot be read: {exc}") from exc
    v = np.asarray(v)
    if v.ndim == 1 and v.size % 3 == 0:
        v = v.reshape(-1, 3)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        raise TemplateError(f"template file {p}: expected (V, 3) vertices, got shape {v.shape}")
    if not np.issubdtype(v.dtype, np.number):
        raise TemplateError(f"template file {p}: vertices are not numbers (dtype {v.dtype})")
    v = v.astype(np.float32)
    if not np.all(np.isfinite(v)):
        raise TemplateError(f"template file {p}: vertices contain NaN or inf")
    if faces is not None:
        faces = np.asarray(faces, dtype=np.int64)
        if faces.size == 0:
            faces = None
        elif faces.min() < 0 or faces.max() >= v.shape[0]:
            raise TemplateError(f"template file {p}: faces name vertices outside 0..{v.shape[0] - 1}")
        else:
            faces = faces.astype(np.int32)
    return v, faces


def _read_obj(p: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Vertices (V, 3) and fan-triangulated faces (F, 3) (or None) of an OBJ file."""
    rows: list[list[float]] = []
    tris: list[list[int]] = []
    with p.open("r", encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, start=1):
            if line.startswith("v "):
                parts = line.split()
                if len(parts) < 4:
                    raise TemplateError(f"template file {p}, line {lineno}: a vertex needs x y z")
                rows.append([float(x) for x in parts[1:4]])
            elif line.startswith("f "):
                idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
                idx = [i - 1 if i > 0 else len(rows) + i for i in idx]  # 1-based or relative
                if len(idx) < 3:
                    raise TemplateError(f"template file {p}, line {lineno}: a face needs 3 vertices")
                tris += [[idx[0], idx[j], idx[j + 1]] for j in range(1, len(idx) - 1)]
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3), (np.asarray(tris) if tris else None)


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}


def _read_ply(p: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Vertices (V, 3) (``x, y, z`` of the ``vertex`` element) and fan-triangulated faces
    (F, 3) (the ``face`` element's index list, or None) of an ascii or binary PLY file.

    Read here rather than through VTK: a broken file gets one clear TemplateError instead of
    VTK's console noise. Elements before the vertices must have fixed-size rows (binary).
    """
    def bad(why: str) -> TemplateError:
        return TemplateError(f"template file {p}: {why}")

    with p.open("rb") as fh:
        if fh.readline().strip() != b"ply":
            raise bad("not a PLY file (no 'ply' magic line)")
        fmt: str | None = None
        # (name, count, [(dtype, name) | ("list", n, item, name)])
        elements: list[tuple[str, int, list[tuple[Any, ...]]]] = []
        while True:
            line = fh.readline()
            if not line:
                raise bad("the PLY header has no end_header line")
            words = line.decode("ascii", "replace").split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            if words[0] == "end_header":
                break
            if words[0] == "format" and len(words) >= 2:
                fmt = words[1]
            elif words[0] == "element" and len(words) == 3:
                elements.append((words[1], int(words[2]), []))
            elif words[0] == "property" and elements and len(words) >= 3:
                if words[1] == "list" and len(words) == 5:
                    elements[-1][2].append(("list", _PLY_TYPES.get(words[2]), _PLY_TYPES.get(words[3]), words[4]))
                else:
                    elements[-1][2].append((_PLY_TYPES.get(words[1]), words[-1]))
        if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
            raise bad(f"unknown PLY format {fmt!r}")
        end = "<" if fmt == "binary_little_endian" else ">"
        vertices = faces = None
        for name, count, props in elements:
            fixed = all(len(pr) == 2 and pr[0] is not None for pr in props)
            if name == "vertex":
                names = [pr[1] for pr in props]
                if not fixed or not {"x", "y", "z"} <= set(names):
                    raise bad("the PLY vertex element needs x, y, z number properties")
                cols = [names.index(c) for c in "xyz"]
                if fmt == "ascii":
                    try:
                        table = np.asarray([fh.readline().split() for _ in range(count)], dtype=np.float64)
                    except ValueError as err:
                        raise bad(f"bad PLY vertex rows ({err})") from err
                    if table.shape != (count, len(props)):
                        raise bad(f"the PLY header declares {count} vertices of {len(props)} values; "
                                  "the file holds fewer")
                    vertices = table[:, cols]
                else:
                    dtype = np.dtype([(pr[1], end + pr[0]) for pr in props])
                    raw = fh.read(dtype.itemsize * count)
                    if len(raw) < dtype.itemsize * count:
                        raise bad(f"the PLY header declares {count} vertices; the file is cut off "
                                  f"after {len(raw) // dtype.itemsize}")
                    records = np.frombuffer(raw, dtype=dtype)
                    vertices = np.stack([records[c].astype(np.float64) for c in "xyz"], axis=1)
            elif name == "face" and len(props) == 1 and props[0][0] == "list" and vertices is not None:
                faces = _read_ply_faces(fh, count, props[0], fmt, end, bad)
            elif vertices is not None:
                break                     # the rest (edges, materials...) is not needed
            elif fmt == "ascii":
                for _ in range(count):
                    fh.readline()
            elif fixed:
                fh.seek(count * np.dtype([(f"p{i}", end + pr[0]) for i, pr in enumerate(props)]).itemsize, 1)
            else:
                raise bad(f"PLY element {name!r} with lists comes before the vertices; cannot read it")
    if vertices is None:
        raise bad("the PLY file has no vertex element")
    return vertices, faces


def _read_ply_faces(fh, count: int, prop: tuple, fmt: str, end: str, bad) -> np.ndarray:
    """(F, 3) fan-triangulated faces of a PLY ``face`` element's index list."""
    _, n_type, i_type, _ = prop
    if n_type is None or i_type is None:
        raise bad("the PLY face list has an unknown number type")
    polys: list[list[int]] = []
    if fmt == "ascii":
        for _ in range(count):
            row = fh.readline().split()
            try:
                idx = [int(x) for x in row[1:1 + int(row[0])]]
            except (ValueError, IndexError) as err:
                raise bad(f"bad PLY face row {row!r} ({err})") from err
            polys.append(idx)
    else:
        n_size, i_dtype = np.dtype(n_type).itemsize, np.dtype(end + i_type)
        for _ in range(count):
            head = fh.read(n_size)
            if len(head) < n_size:
                raise bad(f"the PLY header declares {count} faces; the file is cut off after {len(polys)}")
            k = int(np.frombuffer(head, dtype=end + n_type)[0])
            body = fh.read(k * i_dtype.itemsize)
            if len(body) < k * i_dtype.itemsize:
                raise bad(f"the PLY header declares {count} faces; the file is cut off after {len(polys)}")
            polys.append(np.frombuffer(body, dtype=i_dtype).tolist())
    tris = [[q[0], q[j], q[j + 1]] for q in polys if len(q) >= 3 for j in range(1, len(q) - 1)]
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)
