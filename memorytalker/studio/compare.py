"""Side-by-side comparison of 2-4 sources on one clock (Qt-free).

A *source* is anything with vertices ``(T, V, 3)`` in metres at the model's fps: an
:class:`~memorytalker.model.inference.InferenceResult`, a :class:`ComparisonSource` (a prediction,
or a dataset sequence's ground truth) or a plain array. All panes share one playhead.

Length policy (:func:`align_lengths`): the common clock runs for the *longest* source; a
shorter source holds its last frame after it ends (:func:`frame_of` clamps the index), so no
pane ever goes blank and no source is cut short. Error metrics between two sources of
different length use their common prefix only (:func:`live_errors`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from memorytalker.errors import DatasetError, TemplateError

log = logging.getLogger(__name__)

__all__ = [
    "MAX_SOURCES",
    "ComparisonSource",
    "vertices_of",
    "align_lengths",
    "frame_of",
    "frame_at_time",
    "per_vertex_error_mm",
    "live_errors",
    "check_same_topology",
    "ground_truth_result",
]

#: The comparison view shows at most this many panes.
MAX_SOURCES = 4


@dataclass(frozen=True, eq=False)
class ComparisonSource:
    """One pane of the comparison.

    ``result``: the prediction (None for a ground-truth-only pane); ``gt_vertices`` (T, V, 3)
    the ground truth when known; ``audio_path`` the wav the pane plays; ``triangles`` (F, 3)
    when known (for :func:`check_same_topology`). :attr:`vertices` is what the pane shows:
    the prediction, else the ground truth.
    """

    name: str
    result: Any = None
    gt_vertices: np.ndarray | None = None
    audio_path: Path | None = None
    triangles: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.result is None and self.gt_vertices is None:
            raise ValueError(f"comparison source {self.name!r} has neither a result nor ground truth")

    @property
    def vertices(self) -> np.ndarray:
        """(T, V, 3) metres shown in the pane."""
        return np.asarray(self.result.vertices if self.result is not None else self.gt_vertices)

    @property
    def n_frames(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[1])

    def ground_truth(self) -> "ComparisonSource":
        """A pane showing this source's ground truth (ValueError if it has none)."""
        if self.gt_vertices is None:
            raise ValueError(f"comparison source {self.name!r} has no ground truth")
        return ComparisonSource(f"{self.name} (ground truth)", None, self.gt_vertices,
                                self.audio_path, self.triangles)


def vertices_of(source: Any) -> np.ndarray:
    """(T, V, 3) vertices of a source (InferenceResult, ComparisonSource, Sequence or array)."""
    v = getattr(source, "vertices", source)
    a = np.asarray(v)
    if a.ndim != 3 or a.shape[-1] != 3 or a.shape[0] == 0:
        raise TemplateError(f"a comparison source needs vertices of shape (T, V, 3) with T >= 1, got {a.shape}")
    return a


def _as_list(sources: Any) -> list[tuple[str, Any]]:
    if isinstance(sources, Mapping):
        return [(str(k), v) for k, v in sources.items()]
    out = []
    for i, s in enumerate(sources):
        out.append((str(getattr(s, "name", f"source {i + 1}")), s))
    return out


def align_lengths(results: Any) -> int:
    """The common frame count of the comparison: the longest source's (>= 1).

    Shorter sources hold their last frame (see :func:`frame_of`). ``results``: a sequence
    or ``{name: source}`` mapping of sources.
    """
    items = _as_list(results)
    if not items:
        raise ValueError("align_lengths: no sources to compare")
    lengths = [vertices_of(s).shape[0] for _, s in items]
    if len(set(lengths)) > 1:
        log.debug("comparison lengths differ: %s", dict(zip((n for n, _ in items), lengths)))
    return int(max(lengths))


def frame_of(result: Any, frame: int) -> np.ndarray:
    """(V, 3) vertices of ``result`` at shared-clock frame ``frame``.

    The index is clamped to ``[0, T-1]``: past its end a source holds its last frame.
    """
    v = vertices_of(result)
    return v[int(np.clip(int(frame), 0, v.shape[0] - 1))]


def frame_at_time(time_s: float, fps: float, n_frames: int) -> int:
    """Shared-clock frame at ``time_s`` seconds: ``floor(time_s * fps)`` clamped to
    ``[0, n_frames - 1]`` (frame k covers ``[k/fps, (k+1)/fps)``)."""
    return int(np.clip(int(np.floor(float(time_s) * float(fps) + 1e-9)), 0, max(0, int(n_frames) - 1)))


def per_vertex_error_mm(pred: Any, gt: Any) -> np.ndarray:
    """(V,) float32 Euclidean error per vertex in millimetres (inputs (V, 3) metres).

    For the error colour map: ``1000 * ||pred[v] - gt[v]||``.
    """
    from memorytalker.evaluation.metrics import MetricInputError

    p = np.asarray(pred, dtype=np.float64)
    g = np.asarray(gt, dtype=np.float64)
    if p.ndim != 2 or p.shape[-1] != 3 or p.shape != g.shape:
        raise MetricInputError(f"per_vertex_error_mm: expected two (V, 3) arrays of equal shape, "
                               f"got {p.shape} and {g.shape}")
    return (np.linalg.norm(p - g, axis=-1) * 1000.0).astype(np.float32)


def live_errors(pred: Any, gt: Any, lip_indices: Any, upto_frame: int | None = None) -> dict[str, float]:
    """Running LVE and FVE over frames ``0 .. upto_frame`` (inclusive), via
    :mod:`memorytalker.evaluation.metrics`.

    Args:
        pred, gt: (T, V, 3) metres; lengths may differ by a few frames (a prediction from the
            audio vs the capture): only the common prefix ``min(T_pred, T_gt)`` is compared.
        lip_indices: (L,) lip vertex indices.
        upto_frame: the playhead; None = the whole common prefix. Clamped to the prefix.

    Returns:
        ``{"lve": m^2, "fve": m^2, "frames": number of frames used}``.
    """
    from memorytalker.evaluation.metrics import MetricInputError, fve, lve

    p = vertices_of(pred)
    g = vertices_of(gt)
    if p.shape[1:] != g.shape[1:]:
        raise MetricInputError(f"live_errors: prediction has {p.shape[1]} vertices, ground truth {g.shape[1]}")
    t = min(p.shape[0], g.shape[0])
    end = t if upto_frame is None else int(np.clip(int(upto_frame), 0, t - 1)) + 1
    return {"lve": lve(p[:end], g[:end], lip_indices), "fve": fve(p[:end], g[:end]), "frames": float(end)}


def _topology_of(item: Any) -> tuple[int, np.ndarray | None]:
    """(vertex count, triangles or None) of a source or a ``(V or vertices, triangles)`` pair."""
    if isinstance(item, tuple) and len(item) == 2:
        v, tri = item
        n = int(v) if np.ndim(v) == 0 else int(np.asarray(v).shape[-2])
        return n, None if tri is None else np.asarray(tri)
    tri = getattr(item, "triangles", None)
    return int(vertices_of(item).shape[1]), None if tri is None else np.asarray(tri)


def check_same_topology(sources: Any) -> None:
    """Raise :class:`~memorytalker.errors.TemplateError` unless all sources share one mesh.

    ``sources``: a sequence or ``{name: item}`` mapping; an item is a source (its vertex
    count, and its ``triangles`` when it has them) or a pair ``(V or vertices, triangles or
    None)``. Vertex counts must be equal; triangle arrays, where given, must be identical.
    """
    items = _as_list(sources)
    if len(items) > MAX_SOURCES:
        log.warning("comparing %d sources; the view shows at most %d", len(items), MAX_SOURCES)
    if len(items) < 2:
        return
    ref_name, ref = items[0]
    ref_v, ref_tri = _topology_of(ref)
    tri_owner = ref_name if ref_tri is not None else None
    for name, item in items[1:]:
        v, tri = _topology_of(item)
        if v != ref_v:
            raise TemplateError(
                f"cannot compare {name!r} with {ref_name!r}: {name!r} has {v} vertices, "
                f"{ref_name!r} has {ref_v}; all panes must use the same face mesh")
        if tri is not None:
            if ref_tri is None:
                ref_tri, tri_owner = tri, name
            elif tri.shape != ref_tri.shape or not np.array_equal(tri, ref_tri):
                raise TemplateError(
                    f"cannot compare {name!r} with {tri_owner!r}: same vertex count ({v}) but "
                    f"different triangles ({tri.shape[0]} vs {ref_tri.shape[0]} faces"
                    f"{'' if tri.shape != ref_tri.shape else ', different connectivity'})")


def ground_truth_result(sequence: Any, engine: Any, overrides: Any = None, *,
                        name: str | None = None) -> ComparisonSource:
    """Predict a dataset sequence from its audio and keep its ground truth beside it.

    Runs ``engine.encode`` on the sequence's wav with the sequence's frame count (so both
    share one clock), then ``engine.decode`` on the speaker's template with ``gt_vertices``
    (the result also carries the value address). Use the returned source as the prediction
    pane and ``source.ground_truth()`` as the ground-truth pane.

    Raises TemplateError when the sequence's mesh does not fit the model, DatasetError when
    its fps differs from the model's.
    """
    from memorytalker.model.inference import Overrides

    verts = np.asarray(sequence.vertices, dtype=np.float32)
    n_model = int(engine.config.n_vertices)
    if verts.ndim != 3 or verts.shape[1:] != (n_model, 3):
        raise TemplateError(f"{sequence.id}: ground truth has shape {verts.shape}, but the model "
                            f"animates ({n_model}, 3) vertices per frame")
    fps = float(getattr(sequence, "fps", engine.config.fps))
    if abs(fps - float(engine.config.fps)) > 1e-6:
        raise DatasetError(f"{sequence.id}: sequence is at {fps:g} fps but the model runs at "
                           f"{float(engine.config.fps):g} fps; open the dataset at the model's fps")
    wav = sequence.load_audio()
    clip = engine.encode(wav, n_frames=verts.shape[0])
    result = engine.decode(clip, Overrides() if overrides is None else overrides,
                           template=np.asarray(sequence.template, dtype=np.float32), gt_vertices=verts)
    gt = np.array(verts, copy=True)
    gt.setflags(write=False)
    return ComparisonSource(name=name or str(sequence.id), result=result, gt_vertices=gt,
                            audio_path=Path(sequence.wav_path), triangles=getattr(engine, "triangles", None))
