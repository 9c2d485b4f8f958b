"""ARKit blendshape curves from predicted vertices: a bounded least-squares solver and writers.

For a mesh with an ARKit basis (the bundled head ships the 52 ARKit deltas ``B``, (52, V, 3))
:class:`ArkitSolver` finds, per frame, the 52 weights ``w`` in [0, 1] with
``template + w @ B`` closest to the predicted vertices (least squares over all vertex
coordinates), optionally with a temporal smoothness term::

    min_w  sum_t ||w_t @ B - d_t||^2 + smoothness * g * sum_t ||w_t - w_(t-1)||^2,  0 <= w <= 1

(``d_t`` = vertices - template, ``g`` = the mean eigenvalue of ``B B^T``, so ``smoothness``
is unitless). Without smoothness each frame is an exact bounded least-squares problem
(BVLS on the 52 x 52 Cholesky factor); with it the frames are solved together (ADMM, its
linear step diagonal in a DCT-over-time x eigenvectors-of-``B B^T`` basis). :class:`ArkitFit` holds the weights and the fit error (mm, mean
and max over the lip vertices and over all vertices) of the blend ``template + w @ B``, which
is what every ARKit consumer (and a glTF viewer) computes; the asset's own
``mouthClose <= jawOpen`` clamp is not applied on top.

Curves are written in ARKit's (Live Link Face's) order, :data:`ARKIT_NAMES`:

* :func:`write_live_link_csv`: Live Link Face's CSV: ``Timecode`` (``HH:MM:SS:FF.mmm`` at the
  clip's fps), ``BlendShapeCount`` (61, as the app writes), the 52 curves, then head and eye
  rotations (all zero: the model does not move the head or the eyes).
* :func:`write_arkit_json`: the same curves with the fit report.
"""

from __future__ import annotations

import csv
import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from memorytalker.errors import ExportError, TemplateError

log = logging.getLogger(__name__)

__all__ = ["ARKIT_NAMES", "LIVE_LINK_COLUMNS", "ArkitSolver", "ArkitFit", "arkit_face_for",
           "export_arkit", "write_live_link_csv", "write_arkit_json", "read_live_link_csv",
           "timecode", "ARKIT_SUFFIXES"]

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
#: Output suffixes of :func:`export_arkit`: Live Link Face CSV, JSON.
ARKIT_SUFFIXES = (".csv", ".json")


def arkit_face_for(n_vertices: int):
    """The bundled face asset when a model's mesh has its topology (``n_vertices``) and hence
    its ARKit basis, else None (another mesh: use a per-clip basis, ``memorytalker.media.gltf``)."""
    from memorytalker.media.face import bundled_face_for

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
        from scipy.linalg import cholesky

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
        self._r = cholesky(gram, lower=False)          # gram = R^T R
        self._g = float(np.trace(gram) / gram.shape[0])
        self._eig = np.linalg.eigh(gram)
        self.lip_indices = np.asarray(face.lip_indices, dtype=np.int64)

    # -- solving --------------------------------------------------------------------------------
    def solve(self, offsets: np.ndarray, *, fast: bool = False) -> np.ndarray:
        """(T, V, 3) displacements from the template (metres) -> (T, 52) float32 weights in [0, 1].

        ``fast``: ADMM for every frame at once to a weight tolerance of ~1e-3 (about 20x
        faster than the exact per-frame BVLS; for views, not for exports)."""
        from scipy.linalg import solve_triangular
        from scipy.optimize import lsq_linear

        d = np.asarray(offsets, dtype=np.float64)
        n_v = self.basis.shape[1]
        if d.ndim != 3 or d.shape[1:] != (n_v, 3):
            raise TemplateError(f"vertex offsets must be (T, {n_v}, 3), got shape {d.shape}")
        if not np.isfinite(d).all():
            raise TemplateError("vertex offsets contain NaN or inf")
        t = d.shape[0]
        rhs = d.reshape(t, -1) @ self._b.T                            # (T, 52) = B d
        if fast:
            return self._solve_smooth(rhs, np.zeros_like(rhs), tol=1e-6).astype(np.float32)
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
        from scipy.fft import dct, idct

        t, m = rhs.shape
        lam = self.smoothness * self._g if t > 1 else 0.0
        eig, vec = self._eig
        lap = 4.0 * np.sin(np.pi * np.arange(t) / (2.0 * t)) ** 2                 # (T,)
        rho = float(np.sqrt(max(eig.min(), 1e-12) * eig.max())) + lam
        denom = eig[None, :] + lap[:, None] * lam + rho                         # (T, m)
        z = np.clip(start, 0.0, 1.0)
        u = np.zeros_like(z)
        for it in range(max_iter):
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

    def fit(self, vertices: np.ndarray, template: np.ndarray, fps: float = 30.0, *,
            fast: bool = False) -> ArkitFit:
        """Solve the curves of (T, V, 3) vertices around ``template`` (V, 3); with the errors
        (``fast``: see :meth:`solve`)."""
        v = np.asarray(vertices, dtype=np.float32)
        tpl = np.asarray(template, dtype=np.float32)
        if tpl.shape != v.shape[1:]:
            raise TemplateError(f"template has shape {tpl.shape}, the vertices {v.shape[1:]}")
        weights = self.solve(v - tpl[None], fast=fast)
        err = np.linalg.norm(self.blend(weights, tpl) - v, axis=-1) * 1000.0     # (T, V) mm
        lip = err[:, self.lip_indices]

        def stats(e):
            return {"mean": float(e.mean()), "max": float(e.max())}

        return ArkitFit(weights, float(fps), self.smoothness, stats(lip), stats(err))


# -- writers -------------------------------------------------------------------------------------
def timecode(frame: int, fps: float) -> str:
    """Live Link Face timecode of ``frame`` at ``fps``: ``HH:MM:SS:FF.mmm`` (FF the frame within
    the second, .mmm the sub-frame fraction, 0 for whole frames)."""
    fps_i = max(1, int(round(fps)))
    t = frame / float(fps)
    secs = int(math.floor(t + 1e-9))
    ff = frame - int(round(secs * fps))
    ff = min(max(ff, 0), fps_i - 1)
    h, rem = divmod(secs, 3600)
    m, s = divmod(rem, 60)
    return f"{h:02d}:{m:02d}:{s:02d}:{ff:02d}.000"


def _check_weights(weights: np.ndarray) -> np.ndarray:
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != len(ARKIT_NAMES):
        raise ExportError(f"ARKit curves must be (T, {len(ARKIT_NAMES)}), got shape {w.shape}")
    if w.shape[0] == 0:
        raise ExportError("ARKit curves have no frames")
    if not np.isfinite(w).all():
        raise ExportError("ARKit curves contain NaN or inf: nothing was written")
    return w


def write_live_link_csv(path: str | Path, weights: np.ndarray, fps: float) -> Path:
    """Write (T, 52) curves (ARKit order) as a Live Link Face CSV; atomic (no partial file)."""
    from memorytalker.utils.files import atomic_output

    w = _check_weights(weights)
    zeros = ["0"] * len(ROTATIONS)
    dest = Path(path)
    with atomic_output(dest) as tmp:
        with open(tmp, "w", newline="") as fh:
            out = csv.writer(fh)
            out.writerow(LIVE_LINK_COLUMNS)
            for i, row in enumerate(w):
                out.writerow([timecode(i, fps), LIVE_LINK_COUNT, *(f"{x:.6f}" for x in row), *zeros])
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
    from memorytalker.utils.files import atomic_output

    w = _check_weights(fit.weights)
    doc = {"format": "memorytalker-arkit", "version": 1, "fps": fit.fps, "names": list(fit.names),
           "n_frames": int(w.shape[0]), "weights": np.round(w, 6).tolist(), "fit": fit.report()}
    doc.update(extra or {})
    dest = Path(path)
    with atomic_output(dest) as tmp:
        tmp.write_text(json.dumps(doc))
    return dest


def export_arkit(result, path: str | Path, *, smoothness: float = 0.0,
                 extra: Mapping[str, Any] | None = None) -> ArkitFit:
    """Solve the ARKit curves of ``result`` (an InferenceResult: vertices (T, V, 3), template,
    fps) and write them to ``path``: ``.csv`` Live Link Face, ``.json`` with the fit report.

    Raises ExportError for another suffix, a mesh without the ARKit basis, or bad vertices;
    the destination is checked before the (seconds-long) solve.
    """
    from memorytalker.utils.files import check_output_path

    dest = check_output_path(path)
    sfx = dest.suffix.lower()
    if sfx not in ARKIT_SUFFIXES:
        raise ExportError(f"{dest}: ARKit curves are written as .csv (Live Link Face) or .json")
    template = np.asarray(result.template)
    face = arkit_face_for(template.shape[0])
    if face is None:
        raise ExportError(f"the mesh has {template.shape[0]} vertices and no ARKit basis (only "
                          "meshes with the bundled head's topology do): export a .glb instead")
    try:
        fit = ArkitSolver(face, smoothness=smoothness).fit(result.vertices, template, float(result.fps))
    except (TemplateError, ValueError) as err:
        raise ExportError(f"cannot solve ARKit curves: {err}") from err
    if sfx == ".csv":
        write_live_link_csv(dest, fit.weights, fit.fps)
    else:
        write_arkit_json(dest, fit, extra=extra)
    log.info("%s -> %s", fit.summary(), dest)
    return fit
