"""glTF 2.0 binary (``.glb``) export: the head mesh, morph targets and a weights animation.

:func:`export_glb` writes one clip as a single mesh node whose morph targets reproduce the
animation (glTF blends ``POSITION + sum_k weight_k * target_k``, linearly):

* **ARKit basis** (the bundled head, or any mesh with its topology): the 52 ARKit deltas as
  targets, named in ARKit order, animated by the curves
  :class:`~memorytalker.media.arkit.ArkitSolver` solves (bounded least squares, weights in
  [0, 1]); the fit error is the solver's.
* **per-clip basis** (any other mesh): a PCA of the clip's offsets (uncentred, so weight 0 is
  the template): the fewest components whose reconstruction error stays under ``tol_mm``
  (at most ``max_targets``); the error is stated (:class:`GlbReport`).

The animation has one keyframe per mesh frame (``t = i / fps``, LINEAR), the audio goes
beside it as a wav of the same name (``OUT.wav``). The layout follows the glTF 2.0 spec: a
12-byte header, a JSON chunk padded with spaces and a BIN chunk padded with zeros to 4
bytes, every bufferView 4-byte aligned, ``min``/``max`` on every POSITION accessor and on
the animation's input, vertex normals of the template, target names in
``mesh.extras.targetNames`` (the de facto convention Blender and three.js read).
"""

from __future__ import annotations

import json
import logging
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import soundfile as sf

from memorytalker.errors import ExportError, TemplateError
from memorytalker.media.arkit import ARKIT_NAMES, ArkitSolver, ErrorStats, arkit_face_for
from memorytalker.media.audio import audio_file_info
from memorytalker.media.ffmpeg import write_wav
from memorytalker.model.vertex_track import frame_blocks, vertex_frames
from memorytalker.utils.files import atomic_output, check_output_path

if TYPE_CHECKING:  # pragma: no cover
    from memorytalker.model.clip import MotionClip

log = logging.getLogger(__name__)

__all__ = ["GlbReport", "MorphBasis", "export_glb", "pca_basis", "arkit_basis", "vertex_normals",
           "GLB_MAGIC"]

GLB_MAGIC = 0x46546C67          # b"glTF"
_JSON_CHUNK = 0x4E4F534A        # b"JSON"
_BIN_CHUNK = 0x004E4942         # b"BIN\0"
_FLOAT, _USHORT, _UINT = 5126, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


@dataclass(frozen=True)
class MorphBasis:
    """Morph targets and their per-frame weights for one clip.

    targets (K, V, 3) float32 metres; weights (T, K) float32; names (K,); kind "arkit" or
    "pca"; error_mm {"mean", "max"} of ``template + weights @ targets`` against the clip's
    vertices (per vertex, all frames; ``lip_mean``/``lip_max`` too when lips are known).
    """

    targets: np.ndarray
    weights: np.ndarray
    names: tuple[str, ...]
    kind: str
    error_mm: Mapping[str, float]
    info: Mapping[str, Any] = field(default_factory=dict)

    def reconstruct(self, template: np.ndarray) -> np.ndarray:
        """(T, V, 3) float32: what a glTF viewer shows."""
        k, v = self.targets.shape[:2]
        flat = self.weights.astype(np.float64) @ self.targets.reshape(k, -1).astype(np.float64)
        return (np.asarray(template, np.float64)[None] + flat.reshape(-1, v, 3)).astype(np.float32)


@dataclass(frozen=True)
class GlbReport:
    """What :func:`export_glb` wrote: paths, basis kind, target and keyframe counts, error."""

    path: Path
    audio_path: Path | None
    kind: str
    n_targets: int
    n_keyframes: int
    fps: float
    error_mm: Mapping[str, float]
    bytes: int

    def summary(self) -> str:
        e = self.error_mm
        lips = f", lips mean {e['lip_mean']:.3f} / max {e['lip_max']:.3f} mm" if "lip_mean" in e else ""
        return (f"{self.path.name}: {self.n_targets} {self.kind} morph targets, {self.n_keyframes} "
                f"keyframes at {self.fps:g} fps; reconstruction error mean {e['mean']:.3f} / max "
                f"{e['max']:.3f} mm{lips}")


def _offset_blocks(v: Any, template: np.ndarray):
    """``(a, b, (b - a, 3V) float64 offsets)`` of ``v`` block by block; ExportError for a
    non-finite vertex (a long clip's offsets never exist in float64 at once)."""
    tpl = np.asarray(template, np.float64).reshape(1, -1)
    for a, b, blk in frame_blocks(v):
        x = blk.astype(np.float64).reshape(b - a, -1) - tpl
        if not np.isfinite(x).all():
            raise ExportError("the animation has NaN or infinite vertices: nothing was written")
        yield a, b, x


def arkit_basis(vertices: np.ndarray, template: np.ndarray, face, *, smoothness: float = 0.0,
                fps: float = 30.0, fit=None) -> tuple[MorphBasis, Any]:
    """The 52 ARKit deltas of ``face`` with the solved curves (or those of ``fit``, an ArkitFit
    of these vertices); returns (basis, ArkitFit). ``vertices``: (T, V, 3) array or
    VertexTrack, read block by block. The error is the fit's: ``template + w @ B`` is what
    a glTF viewer shows."""
    solver = ArkitSolver(face, smoothness=smoothness)
    v = vertex_frames(vertices)
    if fit is None or fit.weights.shape[0] != v.shape[0]:
        try:
            fit = solver.fit(v, template, fps)
        except TemplateError as err:
            raise ExportError(f"cannot solve ARKit curves: {err}") from err
    error_mm = {**fit.error_mm, "lip_mean": fit.lip_error_mm["mean"], "lip_max": fit.lip_error_mm["max"]}
    return MorphBasis(solver.basis, fit.weights, ARKIT_NAMES, "arkit", error_mm), fit


def pca_basis(vertices: np.ndarray, template: np.ndarray, *, tol_mm: float = 0.5,
              max_targets: int = 64, max_fit_frames: int = 3000,
              lip_indices: np.ndarray | None = None) -> MorphBasis:
    """A compact per-clip basis: principal directions of the offsets (no centring).

    Picks the fewest components (1..``max_targets``) whose largest per-vertex reconstruction
    error over the clip is at most ``tol_mm`` (a bisection: the error falls as components
    are added; all ``max_targets`` when none is enough); the directions come from at most
    ``max_fit_frames`` evenly spaced frames (the top eigenvectors of their Gram matrix, float64),
    the weights project every frame. ``vertices``: (T, V, 3) array or VertexTrack, read block
    by block (a 10-minute clip's offsets never exist at once; the sampled frames are kept in
    float32). Raises ExportError for a non-finite vertex.
    """
    v = vertex_frames(vertices)
    tpl = np.asarray(template, dtype=np.float64)
    t, n_v = int(v.shape[0]), int(v.shape[1])
    picks = np.arange(t) if t <= max_fit_frames else np.linspace(0, t - 1, max_fit_frames).round().astype(int)
    rows = np.empty((len(picks), 3 * n_v), np.float32)
    for a, b, x in _offset_blocks(v, tpl):                        # every frame checked
        sel = (picks >= a) & (picks < b)
        rows[sel] = x[picks[sel] - a]
    step = 256
    spans = [(a, min(a + step, len(rows))) for a in range(0, len(rows), step)]
    gram = np.empty((len(rows), len(rows)))
    for i, (a, b) in enumerate(spans):
        xi = rows[a:b].astype(np.float64)
        for c, d in spans[:i + 1]:
            gram[a:b, c:d] = xi @ rows[c:d].astype(np.float64).T
            gram[c:d, a:b] = gram[a:b, c:d].T
    n = len(rows)
    top = min(int(max_targets), n)          # the largest eigenpairs only (a 3000 x 3000 U: 72 MB)
    from scipy.linalg import eigh  # here: scipy stays off the studio's start-up (~0.4 s)

    lam, u = eigh(gram, subset_by_index=[n - top, n - 1], driver="evr", overwrite_a=True,
                  check_finite=False)
    del gram
    lam, u = lam[::-1], u[:, ::-1]
    s = np.sqrt(np.maximum(lam, 0.0))
    limit = int(max(1, min(max_targets, (s > s[0] * 1e-6).sum() if s.size and s[0] > 0 else 1)))
    vt = np.zeros((limit, 3 * n_v))
    for a, b in spans:
        vt += u[a:b, :limit].T @ rows[a:b].astype(np.float64)
    del rows
    q, r = np.linalg.qr(vt.T)                           # orthonormal, nested spans kept
    vt = (q * np.where(np.diag(r) < 0, -1.0, 1.0)).T
    coeffs = np.empty((t, limit))
    for a, b, x in _offset_blocks(v, tpl):
        coeffs[a:b] = x @ vt.T

    def worst(k: int) -> float:
        out = 0.0
        for a, b, x in _offset_blocks(v, tpl):
            res = (x - coeffs[a:b, :k] @ vt[:k]).reshape(b - a, n_v, 3)
            out = max(out, float(np.sqrt((res ** 2).sum(-1)).max()) * 1000.0)
        return out

    chosen = limit
    if worst(limit) <= tol_mm:
        lo, hi = 1, limit                                # worst(hi) <= tol
        while lo < hi:
            mid = (lo + hi) // 2
            if worst(mid) <= tol_mm:
                hi = mid
            else:
                lo = mid + 1
        chosen = lo
    targets = vt[:chosen].reshape(chosen, n_v, 3).astype(np.float32)
    weights = coeffs[:, :chosen].astype(np.float32)
    stats = ErrorStats(lip_indices)                      # of what is written: float32
    flat = targets.reshape(chosen, -1).astype(np.float64)
    for a, b, x in _offset_blocks(v, tpl):
        res = (weights[a:b].astype(np.float64) @ flat - x).reshape(b - a, n_v, 3)
        stats.add(np.sqrt((res ** 2).sum(-1)) * 1000.0)
    return MorphBasis(targets, weights, tuple(f"pca{i:02d}" for i in range(chosen)), "pca",
                      stats.result(), {"tol_mm": float(tol_mm), "max_targets": int(max_targets)})


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(V, 3) float32 unit area-weighted vertex normals (zero-area vertices get +Z)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(triangles, dtype=np.int64)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    out = np.zeros_like(v)
    for i in range(3):
        np.add.at(out, f[:, i], n)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    out = np.where(length > 1e-20, out / np.maximum(length, 1e-20), np.array([0.0, 0.0, 1.0]))
    return out.astype(np.float32)


def normal_deltas(template: np.ndarray, triangles: np.ndarray, basis: MorphBasis) -> np.ndarray:
    """(K, V, 3) float32 NORMAL deltas of the morph targets, so that a viewer's
    ``normalize(N + sum_k w_k dN_k)`` follows the moving surface: the normals of the target
    at the largest weight the clip gives it (1 for an ARKit shape: exact for one shape at full
    weight; the clip's max |w| for a PCA direction) minus the template's, per unit weight."""
    tpl = np.asarray(template, np.float64)
    base = vertex_normals(tpl, triangles).astype(np.float64)
    out = np.empty(basis.targets.shape, np.float32)
    for k, target in enumerate(basis.targets):
        if basis.kind == "arkit":
            scale = 1.0
        else:
            peak = float(np.abs(basis.weights[:, k]).max()) if basis.weights.size else 0.0
            scale = peak if peak > 0 else 1.0
        moved = vertex_normals(tpl + scale * np.asarray(target, np.float64), triangles)
        out[k] = (moved - base) / scale
    return out


#: The head's material (glTF PBR metallic-roughness): an untextured skin tone, the studio's
#: face colour (``render.DEFAULT_COLOR`` #e0bfa8, linear RGB), non-metallic, fairly rough,
#: both sides shaded (the head is an open mesh): a viewer shows a face, not white plastic.
SKIN_MATERIAL: dict = {
    "name": "skin",
    "pbrMetallicRoughness": {"baseColorFactor": [0.7454, 0.521, 0.3916, 1.0],
                             "metallicFactor": 0.0, "roughnessFactor": 0.65},
    "doubleSided": True,
}


class _Bin:
    """The BIN chunk under construction: every view starts on a 4-byte boundary."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.size = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def view(self, data: bytes, target: int | None = None) -> int:
        pad = (-self.size) % 4
        if pad:
            self.parts.append(b"\0" * pad)
            self.size += pad
        view = {"buffer": 0, "byteOffset": self.size, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.parts.append(data)
        self.size += len(data)
        self.views.append(view)
        return len(self.views) - 1

    def accessor(self, array: np.ndarray, kind: str, component: int, *, target: int | None = None,
                 bounds: bool = False) -> int:
        arr = np.ascontiguousarray(array)
        acc = {"bufferView": self.view(arr.tobytes(), target), "componentType": component,
               "count": int(arr.shape[0]), "type": kind}
        if bounds:
            a = arr.reshape(arr.shape[0], -1)
            acc["min"] = [float(x) for x in a.min(axis=0)]
            acc["max"] = [float(x) for x in a.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def data(self) -> bytes:
        blob = b"".join(self.parts)
        return blob + b"\0" * ((-len(blob)) % 4)


def _document(template: np.ndarray, triangles: np.ndarray, basis: MorphBasis, fps: float,
              name: str, extras: Mapping[str, Any]) -> tuple[dict, bytes]:
    b = _Bin()
    tpl = np.asarray(template, dtype=np.float32)
    tri = np.asarray(triangles)
    n_v = tpl.shape[0]
    index_type, index_dtype = (_USHORT, np.uint16) if n_v <= 65535 else (_UINT, np.uint32)
    pos = b.accessor(tpl, "VEC3", _FLOAT, target=_ARRAY_BUFFER, bounds=True)
    nrm = b.accessor(vertex_normals(tpl, tri), "VEC3", _FLOAT, target=_ARRAY_BUFFER)
    idx = b.accessor(tri.astype(index_dtype).reshape(-1), "SCALAR", index_type,
                     target=_ELEMENT_ARRAY_BUFFER, bounds=True)
    targets = [{"POSITION": b.accessor(t, "VEC3", _FLOAT, target=_ARRAY_BUFFER, bounds=True),
                "NORMAL": b.accessor(n, "VEC3", _FLOAT, target=_ARRAY_BUFFER)}
               for t, n in zip(basis.targets.astype(np.float32), normal_deltas(tpl, tri, basis), strict=True)]
    n_t = basis.weights.shape[0]
    times = (np.arange(n_t, dtype=np.float64) / fps).astype(np.float32)
    t_in = b.accessor(times, "SCALAR", _FLOAT, bounds=True)
    t_out = b.accessor(basis.weights.astype(np.float32).reshape(-1), "SCALAR", _FLOAT)
    doc: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": "MemoryTalker Studio"},
        "scene": 0,
        "scenes": [{"name": name, "nodes": [0]}],
        "nodes": [{"name": name, "mesh": 0}],
        "meshes": [{
            "name": name,
            "primitives": [{"attributes": {"POSITION": pos, "NORMAL": nrm}, "indices": idx,
                            "material": 0, "mode": 4, "targets": targets}],
            "weights": [0.0] * len(targets),
            "extras": {"targetNames": list(basis.names)},
        }],
        "materials": [SKIN_MATERIAL],
        "animations": [{
            "name": f"{name} ({basis.kind})",
            "samplers": [{"input": t_in, "output": t_out, "interpolation": "LINEAR"}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
        }],
        "buffers": [{"byteLength": 0}],
        "bufferViews": b.views,
        "accessors": b.accessors,
        "extras": dict(extras),
    }
    blob = b.data()
    doc["buffers"][0]["byteLength"] = len(blob)
    return doc, blob


def _glb_bytes(doc: dict, blob: bytes) -> bytes:
    js = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    js += b" " * ((-len(js)) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    return b"".join([struct.pack("<III", GLB_MAGIC, 2, total),
                     struct.pack("<II", len(js), _JSON_CHUNK), js,
                     struct.pack("<II", len(blob), _BIN_CHUNK), blob])


def export_glb(result: MotionClip, path: str | Path, triangles: np.ndarray, *, audio: np.ndarray | None = None,
               audio_path: str | Path | None = None, basis: str = "auto", smoothness: float = 0.0,
               tol_mm: float = 0.5, max_targets: int = 64, fit=None,
               extras: Mapping[str, Any] | None = None) -> GlbReport:
    """Write ``result`` (an InferenceResult: vertices (T, V, 3) array or VertexTrack,
    template, fps) as ``path``; the vertices are read block by block.

    Args:
        triangles: (F, 3) faces of the mesh.
        audio: (N,) float32 16 kHz, or ``audio_path``: an audio file, whose own sound (rate,
            channels; 16-bit PCM, 24-bit or float for such sources) is written beside as
            ``path`` with the suffix ``.wav`` (give one of them, or neither).
        basis: "arkit" (needs a mesh with the bundled ARKit basis), "pca", or "auto" (ARKit
            when the mesh has it, else PCA).
        smoothness: ARKit solver smoothness; tol_mm / max_targets: the PCA basis.
        fit: an ArkitFit of these vertices already solved (e.g. for a CSV export beside).
        extras: JSON-able provenance stored in the document's ``extras``.
    Raises ExportError (bad path, no basis, non-finite vertices, unreadable audio); nothing
    is left behind.
    """
    dest = check_output_path(path)
    if dest.suffix.lower() != ".glb":
        raise ExportError(f"{dest}: a glTF binary must end in .glb")
    if audio is not None and audio_path is not None:
        raise ExportError("give either audio or audio_path for the .wav beside the .glb, not both")
    vertices = vertex_frames(result)
    template = np.asarray(result.template, dtype=np.float32)
    tri = np.asarray(triangles)
    if len(vertices.shape) != 3 or tuple(vertices.shape[1:]) != template.shape or vertices.shape[0] < 1:
        raise ExportError(f"cannot export vertices of shape {tuple(vertices.shape)} on a template {template.shape}")
    if tri.ndim != 2 or tri.shape[1] != 3 or tri.size == 0 or tri.min() < 0 or tri.max() >= template.shape[0]:
        raise ExportError(f"triangles of shape {tri.shape} do not index the {template.shape[0]} vertices")
    face = arkit_face_for(template.shape[0])
    if basis not in ("auto", "arkit", "pca"):
        raise ExportError(f"unknown morph basis {basis!r}: choose auto, arkit or pca")
    if basis == "arkit" and face is None:
        raise ExportError(f"the mesh ({template.shape[0]} vertices) has no ARKit basis; use the PCA basis")
    wav_path = dest.with_suffix(".wav") if audio is not None or audio_path is not None else None
    if audio is not None:
        wav = np.asarray(audio, dtype=np.float32).reshape(-1)
        if wav.size == 0 or not np.isfinite(wav).all():
            raise ExportError("the sidecar audio is empty or not finite: nothing was written")
    if audio_path is not None and not Path(audio_path).is_file():
        raise ExportError(f"audio file {audio_path} does not exist")
    fps = float(result.fps)
    if basis == "pca" or (basis == "auto" and face is None):
        lips = face.lip_indices if face is not None else None
        morph = pca_basis(vertices, template, tol_mm=tol_mm, max_targets=max_targets, lip_indices=lips)
    else:
        morph, _ = arkit_basis(vertices, template, face, smoothness=smoothness, fps=fps, fit=fit)
    doc, blob = _document(template, tri, morph, fps, dest.stem,
                          {"memorytalker": {**dict(extras or {}), "basis": morph.kind,
                                            "error_mm": dict(morph.error_mm), "fps": fps}})
    data = _glb_bytes(doc, blob)
    del blob
    with atomic_output(dest) as tmp:
        tmp.write_bytes(data)
        if wav_path is not None:
            with atomic_output(wav_path) as wtmp:
                if audio_path is not None:
                    write_wav(audio_path, wtmp, codec=_wav_codec(audio_path))
                else:
                    sf.write(str(wtmp), np.clip(wav, -1.0, 1.0), 16000, subtype="PCM_16", format="WAV")
    report = GlbReport(dest, wav_path, morph.kind, len(morph.names), int(vertices.shape[0]), fps,
                       dict(morph.error_mm), len(data))
    log.info("%s (%d bytes)", report.summary(), len(data))
    return report


def _wav_codec(path: str | Path) -> str:
    """The WAV sample format that keeps ``path``'s precision: 24-bit for 24/32-bit integer
    sources, float for float ones, else 16-bit (lossy containers decode to 16 bits' worth)."""
    info = audio_file_info(path)
    sub = info.subtype if info is not None else ""
    if sub in ("PCM_24", "PCM_32"):
        return "pcm_s24le"
    if sub in ("FLOAT", "DOUBLE"):
        return "pcm_f32le"
    return "pcm_s16le"
