"""ARKit blendshape curves from predicted vertices: a bounded least-squares solver and writers.

For a mesh with an ARKit basis (the bundled head ships the 52 ARKit deltas ``B``, (52, V, 3))
:class:`ArkitSolver` finds, per frame, the 52 weights ``w`` in [0, 1] with
``template + w @ B`` closest to the predicted vertices (least squares over all vertex
coordinates), optionally with a temporal smoothness term::

    min_w  sum_t ||w_t @ B - d_t||^2 + smoothness * g * sum_t ||w_t - w_(t-1)||^2,  0 <= w <= 1

(``d_t`` = vertices - template, ``g`` = the mean eigenvalue of ``B B^T``, so ``smoothness``
is unitless). Without smoothness each frame is an exact bounded least-squares problem
(BVLS on the 52 x 52 Cholesky factor); with it the frames are solved together (ADMM, its
linear step diagonal in a DCT-over-time x eigenvectors-of-``B B^T`` basis). :class:`ArkitFit` holds the weights and the
fit error (mm, mean and max over the lip vertices and over all vertices) of the blend ``template + w @ B``, which
is what every ARKit consumer (and a glTF viewer) computes; the asset's own
``mouthClose <= jawOpen`` clamp is not applied on top.

Curves are written in ARKit's (Live Link Face's) order, :data:`ARKIT_NAMES`:

* :func:`write_live_link_csv`: Live Link Face's CSV, in the app's own layout byte for byte
  (compared with recordings the app wrote, published in
  github.com/alexdjulin/LiveLinkFace-CSV-Retarget-For-Motionbuilder: ``anim/S07-001.csv``,
  ``anim/alex_rom_3.csv``, ``csv/facial.csv``): the header ``Timecode,BlendShapeCount,
  EyeBlinkLeft,...,RightEyeRoll`` (:data:`LIVE_LINK_COLUMNS`), one row per frame, LF line
  endings and a final LF, no quoting; ``Timecode`` ``HH:MM:SS:FF.fff`` (a time of day, ``FF``
  the frame within the second at 30 fps, or 60 for clips above 30 fps, ``.fff`` the fraction
  of a frame, three digits), ``BlendShapeCount`` 61, the 52 curves, then the head and eye
  rotations (zero: the model moves neither), every number with 10 decimals
  (``0.0000000000``). The timecode follows Epic's importer (``LiveLinkFaceImporterFactory.cpp``,
  UE 5): it reads ``FF.fff`` as fractional frames and infers 60 fps when a frame number is
  above 30, else 30, so a 25 fps clip is stamped at 30 fps with fractional frames
  (``00:00:00:01.200`` is its frame 1).
* :func:`write_audio2face_json`: NVIDIA Audio2Face's blendshape-weights JSON
  (``{exportFps, trackPath, numPoses, numFrames, facsNames, weightMat, joints, rotations,
  translations}``, what A2F's exporter writes and Audio2Face-pipeline importers read), the
  names in Audio2Face's order (:data:`A2F_NAMES`).
* :func:`write_arkit_json`: the same curves with the fit report.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from memorytalker.errors import ExportError, TemplateError
from memorytalker.media.face import bundled_face_for
from memorytalker.model.vertex_track import frame_blocks, vertex_frames
from memorytalker.utils.files import atomic_output, check_output_path

if TYPE_CHECKING:  # pragma: no cover
    from memorytalker.model.clip import MotionClip
    from memorytalker.model.vertex_track import VertexTrack

log = logging.getLogger(__name__)

#: Frames per block when the solver reads an array of offsets.
_BLOCK = 256

__all__ = ["ARKIT_NAMES", "A2F_NAMES", "LIVE_LINK_COLUMNS", "ArkitSolver", "ArkitFit",
           "arkit_face_for", "export_arkit", "write_live_link_csv", "write_arkit_json",
           "write_audio2face_json", "read_live_link_csv", "timecode", "timecode_rate",
           "parse_timecode", "arkit_format", "ErrorStats", "ARKIT_SUFFIXES", "A2F_SUFFIX"]

#: The 52 ARKit blendshapes in ARKit's / Live Link Face's order (camelCase, as in ARKit).
ARKIT_NAMES: tuple[str, ...] = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft", "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight",
    "eyeLookOutRight", "eyeLookUpRight", "eyeSquintRight", "eyeWideRight", "jawForward",
    "jawRight", "jawLeft", "jawOpen", "mouthClose", "mouthFunnel", "mouthPucker", "mouthRight",
    "mouthLeft", "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthPressLeft",
    "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft",
    "mouthUpperUpRight", "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft",
    "browOuterUpRight", "cheekPuff", "cheekSquintLeft", "cheekSquintRight", "noseSneerLeft",
    "noseSneerRight", "tongueOut",
)
#: Head and eye rotation columns of a Live Link Face CSV (after the 52 curves).
ROTATIONS = ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
             "RightEyeYaw", "RightEyePitch", "RightEyeRoll")
#: Every column of a Live Link Face CSV.
LIVE_LINK_COLUMNS: tuple[str, ...] = (("Timecode", "BlendShapeCount")
                                      + tuple(n[0].upper() + n[1:] for n in ARKIT_NAMES) + ROTATIONS)
#: ``BlendShapeCount`` as Live Link Face writes it (52 curves + 9 rotations).
LIVE_LINK_COUNT = len(ARKIT_NAMES) + len(ROTATIONS)
#: The 52 ARKit names as NVIDIA Audio2Face writes them in an export's ``facsNames``:
#: camelCase, in Audio2Face's order, which differs from ARKit's in two pairs (jawLeft before
#: jawRight, mouthLeft before mouthRight): the order of the blendshape parameters of NVIDIA's
#: Audio2Face-3D samples (github.com/NVIDIA/Audio2Face-3D-Samples,
#: ``configs/mark_stylization_config.yaml``).
A2F_NAMES: tuple[str, ...] = tuple(
    ARKIT_NAMES[:15] + ("jawLeft", "jawRight") + ARKIT_NAMES[17:21] + ("mouthLeft", "mouthRight")
    + ARKIT_NAMES[23:])
#: Output suffixes of :func:`export_arkit`: Live Link Face CSV, JSON (``.a2f.json``:
#: Audio2Face's layout, any other ``.json``: the curves with the fit report).
ARKIT_SUFFIXES = (".csv", ".json")
A2F_SUFFIX = ".a2f.json"


def arkit_format(path: str | Path) -> str:
    """The format :func:`export_arkit` writes to ``path``, from its name: "csv" (Live Link
    Face), "a2f" (``*.a2f.json``, NVIDIA Audio2Face) or "json"; ExportError for another suffix."""
    name = Path(path).name.lower()
    if name.endswith(A2F_SUFFIX):
        return "a2f"
    sfx = Path(name).suffix
    if sfx not in ARKIT_SUFFIXES:
        raise ExportError(f"{path}: ARKit curves are written as .csv (Live Link Face), "
                          f"{A2F_SUFFIX} (NVIDIA Audio2Face) or .json (with the fit error)")
    return sfx[1:]


def arkit_face_for(n_vertices: int):
    """The bundled face asset when a model's mesh has its topology (``n_vertices``) and hence
    its ARKit basis, else None (another mesh: use a per-clip basis, ``memorytalker.media.gltf``)."""
    face = bundled_face_for(n_vertices)
    if face is None or not set(ARKIT_NAMES) <= set(face.blendshape_names):
        return None
    return face


@dataclass(frozen=True)
class ArkitFit:
    """Solved curves and how well they reproduce the vertices.

    weights: (T, 52) float32 in [0, 1], columns in :data:`ARKIT_NAMES` order.
    fps: frames per second; smoothness: the solver's smoothness.
    lip_error_mm / error_mm: {"mean": .., "max": ..} of per-vertex distances between
        ``template + w @ B`` and the vertices, over the lip vertices / all vertices and all
        frames, millimetres.
    """

    weights: np.ndarray
    fps: float
    smoothness: float
    lip_error_mm: Mapping[str, float]
    error_mm: Mapping[str, float]
    names: tuple[str, ...] = ARKIT_NAMES
    info: Mapping[str, Any] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.weights.shape[0])

    def report(self) -> dict:
        """The fit figures as JSON-able dict."""
        return {"frames": self.n_frames, "fps": self.fps, "smoothness": self.smoothness,
                "lip_error_mm": dict(self.lip_error_mm), "error_mm": dict(self.error_mm)}

    def summary(self) -> str:
        return (f"ARKit fit: lip error mean {self.lip_error_mm['mean']:.3f} mm, max "
                f"{self.lip_error_mm['max']:.3f} mm (all vertices: mean {self.error_mm['mean']:.3f}, "
                f"max {self.error_mm['max']:.3f} mm)")

    def top_moving(self, k: int = 8) -> list[int]:
        """Indices of the ``k`` curves with the largest range over the clip, largest first."""
        span = np.nanmax(self.weights, axis=0) - np.nanmin(self.weights, axis=0)   # NaN: unsolved
        return [int(i) for i in np.argsort(-span, kind="stable")[:k]]


class ArkitSolver:
    """Bounded least-squares ARKit weights for a face with the 52 ARKit deltas.

    Args:
        face: a FaceAsset whose ``blendshape_names`` include all of :data:`ARKIT_NAMES`.
        smoothness: >= 0, weight of the temporal smoothness term (0: frames independent).
    Raises TemplateError if the face lacks an ARKit shape, ValueError for a bad smoothness.
    """

    def __init__(self, face, *, smoothness: float = 0.0) -> None:
        missing = [n for n in ARKIT_NAMES if n not in face.blendshape_names]
        if missing:
            raise TemplateError(f"the face asset has no ARKit shape(s) {', '.join(missing)}")
        smoothness = float(smoothness)
        if not (math.isfinite(smoothness) and smoothness >= 0):
            raise ValueError(f"smoothness must be a finite number >= 0, got {smoothness}")
        self.face = face
        self.smoothness = smoothness
        order = [face.blendshape_names.index(n) for n in ARKIT_NAMES]
        self.basis = np.ascontiguousarray(face.blendshapes[order], dtype=np.float32)   # (52, V, 3)
        b = self.basis.reshape(len(order), -1).astype(np.float64)
        self._b = b
        gram = b @ b.T
        from scipy.linalg import cholesky  # here: scipy stays off the studio's start-up (~0.4 s)

        self._r = cholesky(gram, lower=False)          # gram = R^T R
        self._g = float(np.trace(gram) / gram.shape[0])
        self._eig = np.linalg.eigh(gram)
        self.lip_indices = np.asarray(face.lip_indices, dtype=np.int64)

    # -- solving --------------------------------------------------------------------------------
    def solve(self, offsets: np.ndarray, *, fast: bool = False) -> np.ndarray:
        """(T, V, 3) displacements from the template (metres) -> (T, 52) float32 weights in [0, 1].

        ``fast``: ADMM for every frame at once to a weight tolerance of ~1e-3 (about 20x
        faster than the exact per-frame BVLS; for views, not for exports)."""
        d = np.asarray(offsets)
        n_v = self.basis.shape[1]
        if d.ndim != 3 or d.shape[1:] != (n_v, 3):
            raise TemplateError(f"vertex offsets must be (T, {n_v}, 3), got shape {d.shape}")
        return self._solve_rhs(self._rhs(d[a:a + _BLOCK] for a in range(0, len(d), _BLOCK)), fast)

    def _rhs(self, blocks) -> np.ndarray:
        """``B d`` (T, 52) float64 of (n, V, 3) offset blocks in frame order (a long clip's
        offsets never exist in float64 at once)."""
        out = []
        for block in blocks:
            d = np.asarray(block, dtype=np.float64)
            if not np.isfinite(d).all():
                raise TemplateError("vertex offsets contain NaN or inf")
            out.append(d.reshape(d.shape[0], -1) @ self._b.T)
        return np.concatenate(out) if out else np.zeros((0, self._b.shape[0]))

    def _solve_rhs(self, rhs: np.ndarray, fast: bool) -> np.ndarray:
        t = rhs.shape[0]
        if fast:
            return self._solve_smooth(rhs, np.zeros_like(rhs), tol=1e-6).astype(np.float32)
        from scipy.linalg import solve_triangular  # here: scipy stays off the studio's start-up (~0.4 s)
        from scipy.optimize import lsq_linear  # here: scipy stays off the studio's start-up (~0.4 s)

        c = solve_triangular(self._r, rhs.T, trans="T", lower=False).T   # R^-T B d
        out = np.empty((t, self._r.shape[0]), np.float64)
        for i in range(t):
            out[i] = lsq_linear(self._r, c[i], bounds=(0.0, 1.0), method="bvls").x
        if self.smoothness > 0 and t > 1:
            out = self._solve_smooth(rhs, out)
        return np.clip(out, 0.0, 1.0).astype(np.float32)

    def _solve_smooth(self, rhs: np.ndarray, start: np.ndarray, *, tol: float = 1e-6,
                      max_iter: int = 5000) -> np.ndarray:
        """All frames at once by ADMM on ``1/2 w'Hw - rhs'w`` over the box [0, 1], with
        ``H W = W G + s g L W`` (G = B B^T, L the path Laplacian over frames).

        The linear step ``(H + rho I) X = Y`` is diagonal in the basis (DCT-II over time) x
        (eigenvectors of G), so an iteration costs two (T, 52) x (52, 52) products and two
        DCTs. Stops when the primal and dual residuals are below ``tol`` (weight units).
        """
        from scipy.fft import dct, idct  # here: scipy stays off the studio's start-up (~0.4 s)

        t, m = rhs.shape
        lam = self.smoothness * self._g if t > 1 else 0.0
        eig, vec = self._eig
        lap = 4.0 * np.sin(np.pi * np.arange(t) / (2.0 * t)) ** 2                 # (T,)
        rho = float(np.sqrt(max(eig.min(), 1e-12) * eig.max())) + lam
        denom = eig[None, :] + lap[:, None] * lam + rho                         # (T, m)
        z = np.clip(start, 0.0, 1.0)
        u = np.zeros_like(z)
        for _ in range(max_iter):
            y = rhs + rho * (z - u)
            x = idct(dct(y @ vec, type=2, norm="ortho", axis=0) / denom, type=2, norm="ortho", axis=0) @ vec.T
            z_old = z
            z = np.clip(x + u, 0.0, 1.0)
            u += x - z
            if np.abs(x - z).max() < tol and rho * np.abs(z - z_old).max() < tol * eig.max():
                break
        else:
            log.warning("smooth ARKit solve: no convergence in %d iterations", max_iter)
        return z

    def blend(self, weights: np.ndarray, template: np.ndarray) -> np.ndarray:
        """``template + w @ B``: (T, 52) weights in ARKit order -> (T, V, 3) float32 metres."""
        w = np.asarray(weights, dtype=np.float32)
        flat = w @ self.basis.reshape(self.basis.shape[0], -1)
        return (np.asarray(template, dtype=np.float32)[None] + flat.reshape(len(w), -1, 3)).astype(np.float32)

    def fit(self, vertices: np.ndarray | VertexTrack, template: np.ndarray, fps: float = 30.0, *,
            fast: bool = False) -> ArkitFit:
        """Solve the curves of (T, V, 3) vertices (an array or a lazy
        :class:`~memorytalker.model.vertex_track.VertexTrack`) around ``template`` (V, 3);
        with the errors (``fast``: see :meth:`solve`). The vertices are read block by block,
        twice (solve, then errors): a 10-minute clip's (T, V, 3) never exists in memory."""
        v = vertex_frames(vertices)
        tpl = np.asarray(template, dtype=np.float32)
        if tuple(tpl.shape) != tuple(v.shape[1:]):
            raise TemplateError(f"template has shape {tpl.shape}, the vertices {tuple(v.shape[1:])}")
        weights = self._solve_rhs(self._rhs(blk - tpl[None] for _, _, blk in frame_blocks(v)), fast)
        stats = ErrorStats(self.lip_indices)
        for a, b, blk in frame_blocks(v):
            stats.add(np.linalg.norm(self.blend(weights[a:b], tpl) - blk, axis=-1) * 1000.0)
        err = stats.result()
        return ArkitFit(weights, float(fps), self.smoothness,
                        {"mean": err["lip_mean"], "max": err["lip_max"]},
                        {"mean": err["mean"], "max": err["max"]})


class ErrorStats:
    """Mean and max of (n, V) per-vertex distances (mm) added block by block, over all
    vertices and over the ``lips`` indices: ``result()`` {"mean", "max", "lip_mean",
    "lip_max"} (the lip keys only with lips)."""

    def __init__(self, lips: np.ndarray | None) -> None:
        self.lips = None if lips is None or not len(lips) else np.asarray(lips)
        self.sum = self.lip_sum = 0.0
        self.max = self.lip_max = 0.0
        self.n = self.lip_n = 0

    def add(self, err_mm: np.ndarray) -> None:
        self.sum += float(err_mm.sum(dtype=np.float64))
        self.max = max(self.max, float(err_mm.max()))
        self.n += err_mm.size
        if self.lips is not None:
            lip = err_mm[:, self.lips]
            self.lip_sum += float(lip.sum(dtype=np.float64))
            self.lip_max = max(self.lip_max, float(lip.max()))
            self.lip_n += lip.size

    def result(self) -> dict[str, float]:
        out = {"mean": self.sum / max(1, self.n), "max": self.max}
        if self.lips is not None:
            out.update(lip_mean=self.lip_sum / max(1, self.lip_n), lip_max=self.lip_max)
        return out


# -- writers -------------------------------------------------------------------------------------
def timecode_rate(fps: float) -> int:
    """The frame rate of a clip's Live Link Face timecode: 60 above 30 fps, else 30 (the two
    rates the app records at, and all Epic's importer tells apart)."""
    return 60 if float(fps) > 30.0 + 1e-6 else 30


def parse_timecode(text: str, rate: int) -> int:
    """``HH:MM:SS:FF`` (a time of day, ``FF`` frames at ``rate``) -> frames since midnight at
    ``rate``. Raises ExportError naming the problem."""
    m = re.fullmatch(r"\s*(\d{1,2}):(\d{2}):(\d{2}):(\d{2})\s*", str(text))
    if m is None:
        raise ExportError(f"timecode {text!r} is not HH:MM:SS:FF (e.g. 14:03:27:00)")
    h, mi, sec, ff = (int(x) for x in m.groups())
    if h > 23 or mi > 59 or sec > 59 or ff >= rate:
        raise ExportError(f"timecode {text!r} is out of range: hours 0-23, minutes and seconds "
                          f"0-59, frames 0-{rate - 1} (at {rate} fps)")
    return ((h * 60 + mi) * 60 + sec) * rate + ff


def timecode(frame: int, fps: float, start: int = 0) -> str:
    """Live Link Face timecode of ``frame`` of a clip at ``fps``: ``HH:MM:SS:FF.fff`` at the
    clip's :func:`timecode_rate` R (``FF`` the frame within the second at R, ``.fff`` the
    fraction of a frame; ``.000`` when the clip runs at R), starting ``start`` frames (at R)
    after midnight; the hours wrap at 24, as a time of day does."""
    rate = timecode_rate(fps)
    milli = int(start) * 1000 + int(round(int(frame) * rate * 1000 / float(fps)))
    whole, frac = divmod(milli, 1000)
    secs, ff = divmod(whole, rate)
    mins, s = divmod(secs, 60)
    h, m = divmod(mins, 60)
    return f"{h % 24:02d}:{m:02d}:{s:02d}:{ff:02d}.{frac:03d}"


def _check_weights(weights: np.ndarray) -> np.ndarray:
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != len(ARKIT_NAMES):
        raise ExportError(f"ARKit curves must be (T, {len(ARKIT_NAMES)}), got shape {w.shape}")
    if w.shape[0] == 0:
        raise ExportError("ARKit curves have no frames")
    if not np.isfinite(w).all():
        raise ExportError("ARKit curves contain NaN or inf: nothing was written")
    return w


def write_live_link_csv(path: str | Path, weights: np.ndarray, fps: float, *,
                        timecode_start: str | None = None) -> Path:
    """Write (T, 52) curves (ARKit order) at ``fps`` as a Live Link Face CSV in the app's layout
    (module doc); atomic (no partial file). ``timecode_start``: the first frame's
    ``HH:MM:SS:FF`` (frames at the clip's :func:`timecode_rate`; default midnight)."""
    w = _check_weights(weights) + 0.0           # + 0.0: no "-0.0000000000"
    start = 0 if timecode_start is None else parse_timecode(timecode_start, timecode_rate(fps))
    rotations = ",0.0000000000" * len(ROTATIONS)
    dest = Path(path)
    with atomic_output(dest) as tmp:
        with open(tmp, "w", encoding="ascii", newline="\n") as fh:
            fh.write(",".join(LIVE_LINK_COLUMNS) + "\n")
            for i, row in enumerate(w):
                fh.write(f"{timecode(i, fps, start)},{LIVE_LINK_COUNT},"
                         + ",".join(f"{x:.10f}" for x in row) + rotations + "\n")
    return dest


def read_live_link_csv(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Timecodes and (T, 52) curves of a Live Link Face CSV (its own header order)."""
    p = Path(path)
    try:
        with open(p, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as err:
        raise ExportError(f"cannot read {p}: {err.strerror or err}") from err
    if not rows or rows[0][:2] != ["Timecode", "BlendShapeCount"]:
        raise ExportError(f"{p}: not a Live Link Face CSV (no Timecode,BlendShapeCount header)")
    header = rows[0]
    cols = [header.index(n[0].upper() + n[1:]) for n in ARKIT_NAMES]
    return [r[0] for r in rows[1:]], np.array([[float(r[c]) for c in cols] for r in rows[1:]], np.float32)


def write_arkit_json(path: str | Path, fit: ArkitFit, *, extra: Mapping[str, Any] | None = None) -> Path:
    """Write the curves with names, fps and the fit report as JSON; atomic.

    ``{"format": "memorytalker-arkit", "version": 1, "fps", "names" [52], "n_frames",
    "weights" [[52] x T], "fit" {...}, ...extra}``.
    """
    w = _check_weights(fit.weights)
    doc = {"format": "memorytalker-arkit", "version": 1, "fps": fit.fps, "names": list(fit.names),
           "n_frames": int(w.shape[0]), "weights": np.round(w, 6).tolist(), "fit": fit.report()}
    doc.update(extra or {})
    dest = Path(path)
    with atomic_output(dest) as tmp:
        tmp.write_text(json.dumps(doc))
    return dest


def write_audio2face_json(path: str | Path, weights: np.ndarray, fps: float, *,
                          track_path: str | Path | None = None) -> Path:
    """Write (T, 52) curves (ARKit order) at ``fps`` as NVIDIA Audio2Face's blendshape-weights
    JSON; atomic. The layout of Audio2Face's exporter, as its readers take it (the Blender
    "A2F Import Weights" add-on, Babylon.js and Unreal importers index ``weightMat[frame]
    [pose]`` and match ``facsNames`` to shape names): ``exportFps`` (float), ``trackPath``
    (the audio file, "" without one), ``numPoses`` 52, ``numFrames`` T, ``facsNames``
    (:data:`A2F_NAMES`), ``weightMat`` (T x 52, 7 decimals), ``joints`` [] and ``rotations`` /
    ``translations`` one empty list per frame (the model moves no jaw or eye joint: its jaw
    motion is in the blendshapes)."""
    w = _check_weights(weights)
    order = [ARKIT_NAMES.index(n) for n in A2F_NAMES]
    rows = np.round(w[:, order], 7) + 0.0
    t = int(w.shape[0])
    head = {"exportFps": float(fps), "trackPath": "" if track_path is None else str(track_path),
            "numPoses": len(A2F_NAMES), "numFrames": t}
    empty = "[" + ", ".join(["[]"] * t) + "]"
    dest = Path(path)
    with atomic_output(dest) as tmp:
        # written row by row (json.dumps of a 10-minute clip's nested lists, indented, held
        # ~160 MB of small strings): the same JSON, one frame's weights per line
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write("{\n")
            for key, value in head.items():
                fh.write(f"    {json.dumps(key)}: {json.dumps(value)},\n")
            fh.write('    "facsNames": [\n' + ",\n".join(f"        {json.dumps(n)}" for n in A2F_NAMES)
                     + "\n    ],\n")
            fh.write('    "weightMat": [\n')
            for i, row in enumerate(rows):
                fh.write("        " + json.dumps(row.tolist()) + (",\n" if i < t - 1 else "\n"))
            fh.write("    ],\n")
            fh.write(f'    "joints": [],\n    "rotations": {empty},\n    "translations": {empty}\n}}\n')
    return dest


def export_arkit(result: MotionClip, path: str | Path, *, smoothness: float = 0.0,
                 extra: Mapping[str, Any] | None = None, timecode_start: str | None = None,
                 track_path: str | Path | None = None) -> ArkitFit:
    """Solve the ARKit curves of ``result`` (an InferenceResult: vertices (T, V, 3), template,
    fps) and write them to ``path`` (:func:`arkit_format`): ``.csv`` Live Link Face (its
    first timecode ``timecode_start``), ``.a2f.json`` NVIDIA Audio2Face (``trackPath``
    ``track_path``), ``.json`` with the fit report (and ``extra``).

    Raises ExportError for another suffix, a bad timecode, a mesh without the ARKit basis, or
    bad vertices; the destination is checked before the (seconds-long) solve.
    """
    dest = check_output_path(path)
    kind = arkit_format(dest)
    fps = float(result.fps)
    if kind == "csv" and timecode_start is not None:
        parse_timecode(timecode_start, timecode_rate(fps))       # before the solve
    template = np.asarray(result.template)
    face = arkit_face_for(template.shape[0])
    if face is None:
        raise ExportError(f"the mesh has {template.shape[0]} vertices and no ARKit basis (only "
                          "meshes with the bundled head's topology do): export a .glb instead")
    try:
        fit = ArkitSolver(face, smoothness=smoothness).fit(result.vertices, template, fps)
    except (TemplateError, ValueError) as err:
        raise ExportError(f"cannot solve ARKit curves: {err}") from err
    if kind == "csv":
        write_live_link_csv(dest, fit.weights, fit.fps, timecode_start=timecode_start)
    elif kind == "a2f":
        write_audio2face_json(dest, fit.weights, fit.fps, track_path=track_path)
    else:
        write_arkit_json(dest, fit, extra=extra)
    log.info("%s -> %s", fit.summary(), dest)
    return fit
