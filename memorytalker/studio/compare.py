"""The comparison model (Qt-free): 2-4 panes on the comparison's own clock.

A *source* is anything with vertices ``(T, V, 3)`` in metres at the model's fps: an
:class:`~memorytalker.model.inference.InferenceResult`, a :class:`GroundTruthClip`, a
:class:`ComparisonSource` (a prediction, or a dataset sequence's ground truth) or a plain
array. :class:`Comparison` holds the panes (:class:`ComparisonPane`, observed like a session
by the 3D views and the internals panels), computes new ones off the GUI thread and re-decodes
same-clip panes when the main clip changes; the comparison window only draws it, and its export
renders ``Comparison.export_items()`` side by side.

Every pane carries its own mesh (its result's ``template``, :attr:`ComparisonPane.triangles`):
a model of another topology (a release checkpoint on VOCASET's FLAME mesh beside the default
face) is a pane like any other. What compares across meshes is shown for every pane (the lip
gap in mm where the mesh's lip pairs are known, key addresses, style weights, read-outs);
per-vertex errors only between panes that share a topology (:func:`same_mesh`).

The comparison is a :class:`~memorytalker.studio.transport.Transport` of its own (play, step,
seek, loop; the sound is one chosen pane's audio, :meth:`Comparison.set_sound`), independent of
the main window's playhead. Length policy (:mod:`memorytalker.utils.timeline`, shared with the
side-by-side export): the clock runs for the *longest* pane; a shorter pane has *ended* past
its last frame (:attr:`ComparisonPane.ended`) and holds that frame (:func:`frame_of`), so no
pane goes blank and none is cut short. Error metrics between two sources of different length
use their common prefix only (:class:`ErrorTrack`, :func:`live_errors`,
:meth:`Comparison.error_curves`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt

from memorytalker.data.datasets import Sequence as DatasetSequence
from memorytalker.data.datasets import TalkingFaceDataset, open_dataset
from memorytalker.errors import DatasetError, MemoryTalkerError, TemplateError
from memorytalker.evaluation.metrics import MetricInputError, fve, lve
from memorytalker.media.audio import load_audio
from memorytalker.media.export import Pane
from memorytalker.media.face import bundled_face_for
from memorytalker.media.provenance import pane_record
from memorytalker.model.decode_options import DecodeOptions
from memorytalker.model.inference import ClipFeatures, Engine, InferenceResult, Overrides
from memorytalker.model.release_import import import_release_cached
from memorytalker.model.vertex_track import vertex_frames
from memorytalker.studio.clock import Clock, TimerClock
from memorytalker.studio.jobs import Runner
from memorytalker.studio.transport import TRANSPORT_EVENTS, Transport
from memorytalker.utils import timeline
from memorytalker.utils.events import Observable

if TYPE_CHECKING:  # pragma: no cover
    from memorytalker.model.clip import MotionClip
    from memorytalker.model.vertex_track import VertexTrack
    from memorytalker.studio.session import Session

log = logging.getLogger(__name__)

#: A prediction pane's dataset sequence and the dataset it came from (to predict it again).
_DatasetItem = tuple[DatasetSequence, TalkingFaceDataset]
#: What a pane's recompute job returns: ``(result, features)``, or for a prediction pane
#: ``(source, error track)``.
_Recomputed = tuple["InferenceResult", "ClipFeatures"] | tuple["ComparisonSource", "ErrorTrack"]

__all__ = [
    "MAX_SOURCES",
    "ComparisonSource",
    "GroundTruthClip",
    "ErrorTrack",
    "ErrorCurve",
    "ComparisonPane",
    "Comparison",
    "lip_indices_for",
    "vertices_of",
    "align_lengths",
    "frame_of",
    "frame_at_time",
    "per_vertex_error_mm",
    "live_errors",
    "check_same_topology",
    "same_mesh",
    "ground_truth_result",
]

#: The comparison view shows at most this many panes.
MAX_SOURCES = 4


@dataclass(frozen=True, eq=False)
class ComparisonSource:
    """One pane of the comparison.

    ``result``: the prediction (None for a ground-truth-only pane); ``gt_vertices`` (T, V, 3)
    the ground truth when known, at ``gt_fps``; ``audio_path`` the wav the pane plays;
    ``triangles`` (F, 3) when known (for :func:`check_same_topology`). :attr:`vertices` is what
    the pane shows: the prediction, else the ground truth. A
    :class:`~memorytalker.model.clip.MotionClip` (its ``template`` and ``fps`` are the
    prediction's, else None and ``gt_fps``).
    """

    name: str
    result: InferenceResult | None = None
    gt_vertices: npt.NDArray[np.float32] | None = None
    audio_path: Path | None = None
    triangles: npt.NDArray[np.integer[Any]] | None = None
    gt_fps: float = 30.0

    def __post_init__(self) -> None:
        if self.result is None and self.gt_vertices is None:
            raise ValueError(f"comparison source {self.name!r} has neither a result nor ground truth")

    @property
    def vertices(self) -> np.ndarray | VertexTrack:
        """(T, V, 3) metres shown in the pane (array-like, see :func:`vertices_of`)."""
        return vertices_of(self.result if self.result is not None else self.gt_vertices)

    @property
    def template(self) -> npt.NDArray[np.float32] | None:
        """(V, 3) the prediction's template; None for a ground truth alone (not known here)."""
        return None if self.result is None else self.result.template

    @property
    def fps(self) -> float:
        """Frame rate of :attr:`vertices`: the prediction's, else ``gt_fps``."""
        return float(self.result.fps) if self.result is not None else float(self.gt_fps)

    @property
    def n_frames(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[1])

    def ground_truth(self) -> ComparisonSource:
        """A pane showing this source's ground truth (ValueError if it has none)."""
        if self.gt_vertices is None:
            raise ValueError(f"comparison source {self.name!r} has no ground truth")
        return ComparisonSource(f"{self.name} (ground truth)", None, self.gt_vertices,
                                self.audio_path, self.triangles, self.gt_fps)


def vertices_of(source: MotionClip | npt.ArrayLike | None) -> np.ndarray | VertexTrack:
    """(T, V, 3) vertices of a source (InferenceResult, ComparisonSource, Sequence or array):
    a numpy array, or a result's lazy :class:`~memorytalker.model.vertex_track.VertexTrack`
    (index it by frame; ``np.asarray`` makes the whole array). TemplateError for anything
    that is not (T, V, 3) with T >= 1 (None included)."""
    a: np.ndarray | VertexTrack = vertex_frames(source)
    if len(a.shape) != 3 or a.shape[-1] != 3 or a.shape[0] == 0:
        raise TemplateError(f"a comparison source needs vertices of shape (T, V, 3) with T >= 1, got {a.shape}")
    return a


def _as_list(sources: Any) -> list[tuple[str, Any]]:
    if isinstance(sources, Mapping):
        return [(str(k), v) for k, v in sources.items()]
    out = []
    for i, s in enumerate(sources):
        out.append((str(getattr(s, "name", f"source {i + 1}")), s))
    return out


def align_lengths(results: Sequence[MotionClip | np.ndarray] | Mapping[str, MotionClip | np.ndarray]) -> int:
    """The common frame count of the comparison: the longest source's (>= 1).

    Shorter sources hold their last frame (see :func:`frame_of`). ``results``: a sequence
    or ``{name: source}`` mapping of sources.
    """
    items = _as_list(results)
    if not items:
        raise ValueError("align_lengths: no sources to compare")
    lengths = [vertices_of(s).shape[0] for _, s in items]
    if len(set(lengths)) > 1:
        log.debug("comparison lengths differ: %s", dict(zip((n for n, _ in items), lengths, strict=True)))
    return timeline.common_length(lengths)


def frame_of(result: MotionClip | npt.ArrayLike, frame: int) -> np.ndarray:
    """(V, 3) vertices of ``result`` at shared-clock frame ``frame``.

    The index is clamped to ``[0, T-1]``: past its end a source holds its last frame.
    """
    v = vertices_of(result)
    return np.asarray(v[timeline.held_frame(frame, v.shape[0])])


def frame_at_time(time_s: float, fps: float, n_frames: int) -> int:
    """Shared-clock frame at ``time_s`` seconds: ``floor(time_s * fps)`` clamped to
    ``[0, n_frames - 1]`` (frame k covers ``[k/fps, (k+1)/fps)``)."""
    return timeline.frame_at_time(time_s, fps, n_frames)


def per_vertex_error_mm(pred: npt.ArrayLike, gt: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """(V,) float32 Euclidean error per vertex in millimetres (inputs (V, 3) metres).

    For the error colour map: ``1000 * ||pred[v] - gt[v]||``.
    """
    p = np.asarray(pred, dtype=np.float64)
    g = np.asarray(gt, dtype=np.float64)
    if p.ndim != 2 or p.shape[-1] != 3 or p.shape != g.shape:
        raise MetricInputError(f"per_vertex_error_mm: expected two (V, 3) arrays of equal shape, "
                               f"got {p.shape} and {g.shape}")
    return np.asarray(np.linalg.norm(p - g, axis=-1) * 1000.0, dtype=np.float32)


def live_errors(pred: MotionClip | npt.ArrayLike, gt: MotionClip | npt.ArrayLike, lip_indices: npt.ArrayLike,
                upto_frame: int | None = None) -> dict[str, float]:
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
    p = vertices_of(pred)
    g = vertices_of(gt)
    if p.shape[1:] != g.shape[1:]:
        raise MetricInputError(f"live_errors: prediction has {p.shape[1]} vertices, ground truth {g.shape[1]}")
    t = min(p.shape[0], g.shape[0])
    end = t if upto_frame is None else int(np.clip(int(upto_frame), 0, t - 1)) + 1
    return {"lve": lve(p[:end], g[:end], lip_indices), "fve": fve(p[:end], g[:end]), "frames": float(end)}


@dataclass(frozen=True, eq=False)
class GroundTruthClip:
    """A ground-truth sequence shown like a result: ``vertices`` (T, V, 3) m,
    ``template`` (V, 3) m, ``fps``. Has no internals (no key address). A
    :class:`~memorytalker.model.clip.MotionClip`."""

    vertices: npt.NDArray[np.float32]
    template: npt.NDArray[np.float32]
    fps: float

    @property
    def n_frames(self) -> int:
        return int(self.vertices.shape[0])


@dataclass
class ErrorTrack:
    """Per-frame error of a prediction against its ground truth, precomputed once.

    ``per_vertex_mm`` (T, V) float32 ``1000 * ||pred[t, v] - gt[t, v]||`` over the common
    prefix ``T = min(T_pred, T_gt)``; ``lve`` / ``fve`` (T,) running LVE / FVE in m^2 over
    frames ``0..t`` (the definitions of :func:`live_errors`, i.e. of
    :mod:`memorytalker.evaluation.metrics`; ``lve`` is NaN without lip indices).
    """

    per_vertex_mm: npt.NDArray[np.float32]
    lve: npt.NDArray[np.float64]
    fve: npt.NDArray[np.float64]

    @classmethod
    def compute(cls, pred: npt.ArrayLike, gt: npt.ArrayLike,
                lip_indices: npt.NDArray[np.integer[Any]] | Sequence[int] | None) -> ErrorTrack:
        p = np.asarray(pred, dtype=np.float64)
        g = np.asarray(gt, dtype=np.float64)
        t = min(p.shape[0], g.shape[0])
        d = p[:t] - g[:t]
        sq = np.sum(d * d, axis=-1)                       # (T, V) m^2
        frames = np.arange(1, t + 1, dtype=np.float64)
        fve = np.cumsum(sq.mean(axis=1)) / frames
        if lip_indices is not None and len(lip_indices):
            lve = np.cumsum(sq[:, np.asarray(lip_indices, dtype=np.int64)].max(axis=1)) / frames
        else:
            lve = np.full(t, np.nan)
        return cls(np.sqrt(sq).astype(np.float32) * 1000.0, lve, fve)

    def at(self, frame: int) -> tuple[npt.NDArray[np.float32], float, float]:
        """(per-vertex mm (V,), running LVE, running FVE) at ``frame`` (clamped)."""
        i = timeline.held_frame(frame, self.per_vertex_mm.shape[0])
        return self.per_vertex_mm[i], float(self.lve[i]), float(self.fve[i])


@dataclass(frozen=True, eq=False)
class ErrorCurve:
    """Per-frame error of one pane against the ground-truth pane over their common frames:
    ``values`` (T,) float64 mm at the ground truth's fps; ``what`` names it ("max lip-vertex
    error", "mean vertex error" on a shared mesh; "lip-gap difference" across meshes)."""

    pane: ComparisonPane
    values: npt.NDArray[np.float64]
    what: str


def lip_indices_for(n_vertices: int, dataset: TalkingFaceDataset | None = None) -> npt.NDArray[np.integer[Any]] | None:
    """Lip vertex indices for the LVE of a mesh of ``n_vertices``: the dataset's lip set,
    else the bundled face's when it is this mesh, else None (LVE is then n/a)."""
    if dataset is not None:
        try:
            return np.asarray(dataset.require_lip_indices())
        except MemoryTalkerError as err:
            log.debug("no lip set in the dataset: %s", err)
    face = bundled_face_for(n_vertices)
    return None if face is None else np.asarray(face.lip_indices)


def _topology_of(item: Any) -> tuple[int, npt.NDArray[np.integer[Any]] | None]:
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
                f"{ref_name!r} has {ref_v}: not the same face mesh")
        if tri is not None:
            if ref_tri is None:
                ref_tri, tri_owner = tri, name
            elif tri.shape != ref_tri.shape or not np.array_equal(tri, ref_tri):
                raise TemplateError(
                    f"cannot compare {name!r} with {tri_owner!r}: same vertex count ({v}) but "
                    f"different triangles ({tri.shape[0]} vs {ref_tri.shape[0]} faces"
                    f"{'' if tri.shape != ref_tri.shape else ', different connectivity'})")


def same_mesh(a: Any, b: Any) -> bool:
    """True when two sources (or ``(V or vertices, triangles or None)`` pairs, as for
    :func:`check_same_topology`) share one topology: per-vertex errors between them mean
    something. Unknown triangles (None) are taken to match."""
    try:
        check_same_topology([a, b])
    except TemplateError:
        return False
    return True


def ground_truth_result(sequence: DatasetSequence, engine: Engine, overrides: Overrides | None = None, *,
                        name: str | None = None) -> ComparisonSource:
    """Predict a dataset sequence from its audio and keep its ground truth beside it.

    Runs ``engine.encode`` on the sequence's wav with the sequence's frame count (so both
    share one clock), then ``engine.decode`` on the speaker's template with ``gt_vertices``
    (the result also carries the value address). Use the returned source as the prediction
    pane and ``source.ground_truth()`` as the ground-truth pane.

    Raises TemplateError when the sequence's mesh does not fit the model, DatasetError when
    its fps differs from the model's.
    """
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
                            audio_path=Path(sequence.wav_path), triangles=getattr(engine, "triangles", None),
                            gt_fps=fps)


# --------------------------------------------------------------------------------------------
# the panes and the comparison
# --------------------------------------------------------------------------------------------
PANE_EVENTS = ("engine", "result", "frame")
PANE_KINDS = ("main", "audio", "overrides", "checkpoint", "prediction", "ground_truth")


#: A dataset sequence's panes: (its prediction and error track, or None for a ground truth
#: alone), its ground truth, and the sequence with its dataset.
_SequencePanes = tuple["ComparisonSource | None", "ErrorTrack | None", "GroundTruthClip", _DatasetItem]


class ComparisonPane(Observable):
    """What one pane shows; observed like a Session (``result``, ``frame``, ``engine``) by
    the 3D view and the internals panels.

    ``frame`` is the comparison's playhead in this pane's frames, held at its last frame past
    its end (:attr:`ended`). ``seek`` seeks the comparison: one clock for every pane.

    Args:
        clock: the :class:`Comparison` (the clock the pane follows).
        name: pane title.
        result: an InferenceResult or a :class:`GroundTruthClip` (any
            :class:`~memorytalker.model.clip.MotionClip`).
        engine: the engine that made it (its ``triangles``/``slot_labels`` are used).
        kind: one of :data:`PANE_KINDS`.
        errors: an :class:`ErrorTrack` for a prediction pane with ground truth.
        features: the ClipFeatures the result was decoded from (for re-decoding).
        overrides: the overrides the pane was asked for (same-clip panes keep them).
        triangles: (F, 3) faces of the pane's mesh when the engine has none (a ground truth).
    """

    EVENT_NAMES = PANE_EVENTS

    def __init__(self, clock: Comparison, name: str, result: MotionClip | None, engine: Engine | None, *,
                 kind: str, errors: ErrorTrack | None = None, features: ClipFeatures | None = None,
                 overrides: Overrides | None = None, audio_path: Path | None = None,
                 audio: npt.NDArray[np.float32] | None = None, sequence: _DatasetItem | None = None,
                 triangles: npt.ArrayLike | None = None) -> None:
        super().__init__()
        if kind not in PANE_KINDS:
            raise ValueError(f"unknown pane kind {kind!r}; one of {', '.join(PANE_KINDS)}")
        self.clock = clock
        self.name = name
        self.kind = kind
        self.result = result
        self.engine = engine
        self.errors = errors
        self.features = features
        self.spec_overrides = overrides
        self.audio_path = audio_path
        self.audio = audio
        self.sequence = sequence            # prediction panes: (the dataset Sequence, dataset)
        self._triangles = None if triangles is None else np.asarray(triangles)
        self.stale = False                  # being recomputed for a new main clip/checkpoint
        self.job: object | None = None      # the latest recompute request
        self._gap: tuple[MotionClip | None, npt.NDArray[np.float64] | None] | None = None   # (result, lip gap) cache
        self.frame = 0
        self.sync(clock.frame, emit=False)

    @property
    def n_frames(self) -> int:
        return int(self.result.n_frames) if self.result is not None else 0

    @property
    def fps(self) -> float:
        return float(self.result.fps) if self.result is not None else 30.0

    @property
    def duration_s(self) -> float:
        """Seconds the pane's frames cover: ``n_frames / fps``."""
        return self.n_frames / self.fps

    @property
    def overrides(self) -> Overrides | None:
        """The overrides the pane's result was decoded with (None: a ground truth)."""
        return cast("Overrides | None", getattr(self.result, "overrides", None))

    @property
    def decode_pending(self) -> bool:
        return False

    @property
    def loop_range(self) -> tuple[int, int]:
        return 0, max(0, self.n_frames - 1)

    @property
    def has_internals(self) -> bool:
        return hasattr(self.result, "key_address")

    @property
    def n_vertices(self) -> int:
        return int(vertices_of(self.result).shape[1])

    @property
    def triangles(self) -> npt.NDArray[np.integer[Any]] | None:
        """(F, 3) faces of the pane's mesh: the ones given, else the engine's when it animates
        this mesh, else the bundled face's when it has this vertex count; None: points."""
        tri = self._triangles
        n_v = self.n_vertices
        engine_tri = getattr(self.engine, "triangles", None)
        if tri is None and engine_tri is not None \
                and int(getattr(getattr(self.engine, "config", None), "n_vertices", n_v)) == n_v:
            tri = engine_tri
        if tri is None:
            face = bundled_face_for(self.n_vertices)
            tri = None if face is None else face.triangles
        return None if tri is None else np.asarray(tri)

    @property
    def ended(self) -> bool:
        """The comparison's playhead is past this pane's last frame (it holds that frame)."""
        return timeline.frame_at_time(self.clock.frame / self.clock.fps, self.fps) > self.n_frames - 1

    def lip_gap_at(self, frame: int) -> float | None:
        """Lip opening (mm) at pane frame ``frame`` (:func:`gap_mm` with the mesh's
        :meth:`Comparison.lip_pairs`), or None when the mesh's lip pairs are unknown."""
        pairs = self.clock.lip_pairs(self)
        if pairs is None:
            return None
        v = vertices_of(self.result)
        return float(gap_mm(v[timeline.held_frame(frame, v.shape[0])], pairs)[0])

    def lip_gap_mm(self) -> npt.NDArray[np.float64] | None:
        """(T,) float64 lip opening in mm of every frame (whole clip: for the error curves of
        dataset-length clips), or None when the mesh's lip pairs are unknown."""
        if self._gap is not None and self._gap[0] is self.result:
            return self._gap[1]
        pairs = self.clock.lip_pairs(self)
        gap = None if pairs is None else gap_mm(np.asarray(vertices_of(self.result)), pairs)
        self._gap = (self.result, gap)
        return gap

    def seek(self, frame: int) -> None:
        """One clock: seeking a pane seeks the comparison (``frame`` in the pane's frames)."""
        self.clock.seek_time(int(frame) / self.fps)

    def sync(self, clock_frame: int, emit: bool = True) -> int:
        """Follow the comparison's playhead; returns this pane's (held) frame."""
        self.frame = timeline.frame_at_time(int(clock_frame) / self.clock.fps, self.fps, self.n_frames)
        if emit:
            self.emit("frame", self.frame)
        return self.frame

    def set_result(self, result: MotionClip | None, engine: Engine | None = None) -> None:
        if engine is not None and engine is not self.engine:
            self.engine = engine
            self.emit("engine", engine)
        self.result = result
        self.stale = False
        self.sync(self.clock.frame, emit=False)
        self.emit("result", result)


def _same_file(a: str | os.PathLike[str] | None, b: str | os.PathLike[str] | None) -> bool:
    """Both paths given and naming one file."""
    if a is None or b is None:
        return False
    try:
        return Path(a).resolve() == Path(b).resolve()
    except OSError:
        return False


def gap_mm(vertices: npt.ArrayLike, pairs: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """(T,) float64 lip opening in mm of ``vertices`` (T, V, 3) or (V, 3) metres: the mean over
    ``pairs`` (P, 2) (upper-lip, lower-lip) of ``y[upper] - y[lower]``, as
    :meth:`memorytalker.media.face.FaceAsset.lip_gap` measures it."""
    v = np.asarray(vertices)
    v = v[None] if v.ndim == 2 else v
    p = np.asarray(pairs, dtype=np.int64)
    gap = (v[:, p[:, 0], 1].astype(np.float64) - v[:, p[:, 1], 1].astype(np.float64)).mean(axis=1) * 1000.0
    return np.asarray(gap, dtype=np.float64)


def _encode_decode(engine: Engine, wav: npt.NDArray[np.float32], overrides: Overrides,
                   template: npt.NDArray[np.float32] | None) -> tuple[InferenceResult, ClipFeatures]:
    """``(result, features)`` of a clip through ``engine`` (a pane's job)."""
    feats = engine.encode(wav)
    return engine.decode(feats, overrides, template=template), feats


def _decode_again(engine: Engine, feats: ClipFeatures, overrides: Overrides,
                  template: npt.NDArray[np.float32] | None) -> tuple[InferenceResult, ClipFeatures]:
    """``(result, features)`` of a clip already encoded, decoded again (a pane's job)."""
    return engine.decode(feats, overrides, template=template), feats


def _predict_sequence(seq: DatasetSequence, engine: Engine,
                      dataset: TalkingFaceDataset | None) -> tuple[ComparisonSource, ErrorTrack]:
    """A dataset sequence's prediction (with its ground truth) and its error track."""
    src = ground_truth_result(seq, engine)
    # a prediction with the dataset sequence's ground truth
    assert src.result is not None and src.gt_vertices is not None
    track = ErrorTrack.compute(src.result.vertices, src.gt_vertices,
                               lip_indices_for(src.n_vertices, dataset))
    return src, track


def describe_overrides(ov: Overrides) -> str:
    """A short pane title for overrides: "generic memory", "scale 1.50, 2 slot overrides"."""
    if getattr(ov, "generic", False):
        return "generic memory"
    parts = []
    if getattr(ov, "style_scale", None) is not None:
        parts.append(f"scale {ov.style_scale:.2f}")
    if getattr(ov, "slot_weights", ()):
        parts.append(f"{len(ov.slot_weights)} slot overrides")
    return ", ".join(parts) or "predicted style"


COMPARISON_EVENTS = TRANSPORT_EVENTS + ("added", "removed", "changed", "busy", "error", "notice",
                                        "sound")


class Comparison(Transport):
    """The panes of a comparison on a clock of their own (Qt-free).

    The main pane (kind "main") shows the ``main`` session's current result (it follows
    override changes and new clips) until it is removed (:meth:`remove`; :meth:`add_main`
    brings it back); the others come from :meth:`add_audio` (another clip, main engine),
    :meth:`add_overrides` (the main clip with other overrides; follows the main clip),
    :meth:`add_checkpoint` (the main clip through another checkpoint, of any mesh),
    :meth:`add_dataset_sequence` (a prediction with its :class:`ErrorTrack` beside its ground
    truth, or the ground truth alone) or :meth:`add_source` (an already computed result). Jobs
    run on ``runner`` (default the session's); a full view or a failed job emits ``error`` and
    changes nothing.

    The transport (:class:`~memorytalker.studio.transport.Transport`: ``play``, ``pause``,
    ``step``, ``seek``, ``seek_time``, ``set_loop``, ...) is the comparison's own: ``n_frames``
    is the longest pane's length at ``fps`` (the first pane's frame rate), ``audio`` the
    sound pane's (:meth:`set_sound`; silent past its end). ``clock``: default a silent
    :class:`~memorytalker.studio.clock.TimerClock` when the main session plays silently, else
    the audio device.

    Events, besides the transport's (``frame``, ``playing``, ``loop``, ...): ``added`` (the
    new :class:`ComparisonPane`), ``removed`` (its former index), ``changed`` (None: a pane's
    result or name changed, or the length), ``busy`` (the label of the job that started, ""
    when one ended), ``error`` (the user-facing message), ``notice`` (what changed when the
    main window opened another clip or checkpoint: panes re-run, slot overrides dropped),
    ``sound`` (the index of the pane whose audio plays, or None).
    """

    EVENT_NAMES = COMPARISON_EVENTS

    def __init__(self, main: Session, runner: Runner | None = None, clock: Clock | None = None) -> None:
        if clock is None and not getattr(main, "audible", False):
            clock = TimerClock()
        super().__init__(clock)
        self.main = main
        self.runner = runner if runner is not None else main.runner
        self.panes: list[ComparisonPane] = []
        self.sound_pane: ComparisonPane | None = None
        self._silent = False                # "no sound" was chosen
        self.pending = 0                    # jobs not finished yet
        self.closed = False
        self.main_removed = False           # the user removed the main pane
        # (features, engine) last followed
        self._main_state: tuple[ClipFeatures | None, Engine | None] = (None, None)
        self._lip_sets: dict[int, npt.NDArray[np.integer[Any]]] = {}      # vertex count -> lip indices
        self._lip_pairs: dict[int, npt.NDArray[np.integer[Any]]] = {}     # vertex count -> (P, 2) gap pairs
        # (panes and results they were computed for, (curves, notes))
        self._curves: tuple[tuple[tuple[int, int], ...], tuple[list[ErrorCurve], list[str]]] | None = None
        self._unsub = [main.subscribe("result", self._on_main_result)]
        self.subscribe("frame", self._on_frame)
        if main.result is not None:
            self._on_main_result(main.result)

    # -- the clock ---------------------------------------------------------------------------
    @property
    def fps(self) -> float:
        """Frame rate of the clock: the first pane's (the main session's without panes)."""
        if self.panes:
            return self.panes[0].fps
        return float(getattr(self.main, "fps", 30.0) or 30.0)

    @property
    def n_frames(self) -> int:
        """Frames of the clock: the longest pane's length (0 without panes)."""
        if not self.panes:
            return 0
        fps = self.fps
        return timeline.common_length(int(np.ceil(p.duration_s * fps - 1e-6)) for p in self.panes)

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.fps

    @property
    def audio(self) -> npt.NDArray[np.float32] | None:  # type: ignore[override]  # read-only here: the sound pane's
        """(N,) float32 16 kHz: the sound pane's audio (None: silent)."""
        p = self.sound_pane
        if p is None:
            return None
        if p.audio is None and p.audio_path is not None and Path(p.audio_path).is_file():
            try:
                p.audio = load_audio(p.audio_path)
            except MemoryTalkerError as err:
                self._error(f"cannot play the sound of {p.name!r}: {err}")
                self.sound_pane = None
                self.emit("sound", None)
        return p.audio

    @property
    def sound(self) -> int | None:
        """Index of the pane whose audio plays (None: silent)."""
        return None if self.sound_pane is None else self.panes.index(self.sound_pane)

    def set_sound(self, index: int | None) -> None:
        """Play the audio of pane ``index`` (None: silent); playback continues from the
        playhead with it. An index that is no pane, or a pane without audio, is refused
        (``error``) and changes nothing."""
        if index is not None:
            if not 0 <= int(index) < len(self.panes):
                self._error(f"no pane {index} to take the sound from")
                return
            pane = self.panes[int(index)]
            if pane.audio is None and (pane.audio_path is None or not Path(pane.audio_path).is_file()):
                self._error(f"pane {int(index) + 1} ({pane.name}) has no audio")
                return
        else:
            pane = None
        self._silent = pane is None
        if pane is self.sound_pane:
            return
        playing = self.playing
        self.pause()
        self.sound_pane = pane
        self.emit("sound", self.sound)
        if playing:
            self.play()

    def _on_frame(self, frame: int) -> None:
        for p in self.panes:
            p.sync(frame)

    def _length_changed(self) -> None:
        """After panes came, went or changed: the playhead stays inside the clock."""
        if self.n_frames and self.frame > self.n_frames - 1:
            self._set_frame(self.n_frames - 1)
        if self.playing and not self.n_frames:
            self.pause()

    # -- queries ---------------------------------------------------------------------------
    @property
    def idle(self) -> bool:
        return self.pending == 0

    @property
    def main_pane(self) -> ComparisonPane | None:
        return next((p for p in self.panes if p.kind == "main"), None)

    @property
    def ground_truth_pane(self) -> ComparisonPane | None:
        """The first ground-truth pane (the reference of :meth:`error_curves`), or None."""
        return next((p for p in self.panes if p.kind == "ground_truth"), None)

    def frames(self) -> list[int]:
        """The frame index each pane shows now."""
        return [p.frame for p in self.panes]

    def results(self) -> dict[str, InferenceResult]:
        """``{pane name: InferenceResult}`` of the panes that have internals."""
        return {p.name: cast("InferenceResult", p.result) for p in self.panes if p.has_internals}

    def export_items(self) -> list[tuple[str, MotionClip | None]]:
        """``[(pane name, result), ...]`` in pane order: what the export renders side by side."""
        return [(p.name, p.result) for p in self.panes]

    def same_mesh(self, a: ComparisonPane, b: ComparisonPane) -> bool:
        """True when panes ``a`` and ``b`` share one topology (:func:`same_mesh`)."""
        return same_mesh((a.n_vertices, a.triangles), (b.n_vertices, b.triangles))

    def lip_indices(self, pane: ComparisonPane) -> npt.NDArray[np.integer[Any]] | None:
        """(L,) lip vertex indices of the pane's mesh: those of a dataset of this vertex count
        opened in the comparison, else the bundled face's when it is this mesh, else None."""
        n = pane.n_vertices
        return self._lip_sets.get(n, lip_indices_for(n))

    def lip_pairs(self, pane: ComparisonPane) -> npt.NDArray[np.integer[Any]] | None:
        """(P, 2) (upper, lower) lip vertex pairs of the pane's mesh for the lip gap: the
        bundled face's (:attr:`~memorytalker.media.face.FaceAsset.lip_gap_pairs`) or a dataset's
        of this vertex count; None when they are unknown (the lip gap is then n/a)."""
        n = pane.n_vertices
        if n in self._lip_pairs:
            return self._lip_pairs[n]
        face = bundled_face_for(n)
        return None if face is None or not len(face.lip_gap_pairs) else np.asarray(face.lip_gap_pairs)

    def set_lip_set(self, n_vertices: int, lip_indices: npt.ArrayLike | None = None,
                    lip_pairs: npt.ArrayLike | None = None) -> None:
        """Use ``lip_indices`` (L,) (the lip-vertex error, LVE) and ``lip_pairs`` (P, 2)
        (upper, lower) vertex pairs (the lip gap) for every pane of a mesh of ``n_vertices``
        (a dataset's; None keeps what is known). An index outside the mesh is refused
        (``error``)."""
        n = int(n_vertices)
        for what, arr in (("lip indices", lip_indices), ("lip pairs", lip_pairs)):
            a = None if arr is None else np.asarray(arr, dtype=np.int64)
            if a is None:
                continue
            if a.size == 0 or a.min() < 0 or a.max() >= n or (what == "lip pairs" and (a.ndim != 2 or a.shape[1] != 2)):
                self._error(f"{what} of shape {a.shape} do not fit a mesh of {n} vertices")
                return
            (self._lip_sets if what == "lip indices" else self._lip_pairs)[n] = a
        for p in self.panes:
            p._gap = None
        self._curves = None
        self.emit("changed")

    def _template_path(self, pane: ComparisonPane) -> Path | None:
        """The template file a pane was decoded on: the main session's for the panes of the
        main model (main, another clip, other overrides), the checkpoint's own (None) for
        another checkpoint; a dataset pane's comes from its dataset (None here)."""
        return self.main.template_path if pane.kind in ("main", "audio", "overrides") else None

    def export_panes(self) -> tuple[list[Pane], str | None]:
        """The panes as :class:`~memorytalker.media.export.Pane` (audio file, checkpoint,
        template, overrides, name) for the equivalent ``memorytalker export`` command, and
        None; or ``([], why there is none)``: a pane of a dataset sequence (prediction or
        ground truth, which the command cannot make) or a pane whose audio is not a file."""
        out = []
        for i, p in enumerate(self.panes, start=1):
            if p.kind in ("prediction", "ground_truth"):
                return [], (f"pane {i} ({p.name}) shows a dataset sequence's "
                            f"{'ground truth' if p.kind == 'ground_truth' else 'prediction'}, "
                            "which memorytalker export does not make")
            if p.audio_path is None or not Path(p.audio_path).is_file():
                return [], f"pane {i} ({p.name}) has no audio file"
            options = DecodeOptions(getattr(p.engine, "checkpoint_path", None), self._template_path(p),
                                    getattr(p.result, "overrides", None) or Overrides())
            out.append(Pane(Path(p.audio_path), options, p.name))
        return out, None

    def pane_records(self) -> list[dict[str, Any]]:
        """What ``run.json`` records of every pane
        (:func:`memorytalker.media.provenance.pane_record`: audio and checkpoint with their
        sha256, template, overrides; a ground-truth pane has no checkpoint)."""
        return [pane_record(name=p.name, kind=p.kind, engine=None if p.kind == "ground_truth" else p.engine,
                            audio_path=p.audio_path, overrides=getattr(p.result, "overrides", None),
                            template_path=self._template_path(p)) for p in self.panes]

    def triangles(self) -> list[npt.NDArray[np.integer[Any]] | None]:
        """(F, 3) triangles of every pane's mesh, in pane order (None: unknown)."""
        return [p.triangles for p in self.panes]

    def error_curves(self) -> tuple[list[ErrorCurve], list[str]]:
        """Per-frame error of every other pane against the ground-truth pane, for the
        error-over-time plot; and a note for each pane that has none (and why).

        A pane on the same audio file and the same mesh gets its max lip-vertex error per
        frame (mm: the square root of the frame's LVE term), or the mean vertex error
        where the mesh has no lip set; on the same audio but another mesh, the difference
        of the lip gaps (mm) where both meshes' lip pairs are known. Common frames only.
        Cached until a pane or result changes."""
        gt = self.ground_truth_pane
        key = tuple((id(p), id(p.result)) for p in self.panes)
        if self._curves is not None and self._curves[0] == key:
            return self._curves[1]
        curves: list[ErrorCurve] = []
        notes: list[str] = []
        if gt is not None:
            g = np.asarray(vertices_of(gt.result), dtype=np.float64)
            for i, p in enumerate(self.panes, start=1):
                if p is gt or p.kind == "ground_truth":
                    continue
                why = None
                if not _same_file(p.audio_path, gt.audio_path):
                    why = "another clip than the ground truth's"
                elif abs(p.fps - gt.fps) > 1e-6:
                    why = f"runs at {p.fps:g} fps, the ground truth at {gt.fps:g}"
                elif self.same_mesh(p, gt):
                    if p.errors is not None:
                        per_vertex = p.errors.per_vertex_mm.astype(np.float64)
                    else:
                        v = np.asarray(vertices_of(p.result), dtype=np.float64)
                        t = min(v.shape[0], g.shape[0])
                        per_vertex = np.linalg.norm(v[:t] - g[:t], axis=-1) * 1000.0
                    lips = self.lip_indices(gt)
                    if lips is not None and len(lips):
                        curves.append(ErrorCurve(p, per_vertex[:, np.asarray(lips)].max(axis=1),
                                                 "max lip-vertex error"))
                    else:
                        curves.append(ErrorCurve(p, per_vertex.mean(axis=1), "mean vertex error"))
                else:
                    a, b = p.lip_gap_mm(), gt.lip_gap_mm()
                    if a is None or b is None:
                        why = (f"another mesh ({p.n_vertices} vs {gt.n_vertices} vertices) and no "
                               f"lip pairs known for the {(p if a is None else gt).n_vertices}-vertex mesh")
                    else:
                        t = min(a.size, b.size)
                        curves.append(ErrorCurve(p, np.abs(a[:t] - b[:t]), "lip-gap difference"))
                if why:
                    notes.append(f"pane {i} ({p.name}): no error curve: {why}")
        self._curves = (key, (curves, notes))
        return curves, notes

    # -- adding and removing ---------------------------------------------------------------
    def add_source(self, name: str, result: MotionClip, engine: Engine | None = None, *, kind: str = "audio",
                   errors: ErrorTrack | None = None, features: ClipFeatures | None = None,
                   overrides: Overrides | None = None, audio_path: Path | None = None,
                   audio: npt.NDArray[np.float32] | None = None, sequence: _DatasetItem | None = None,
                   triangles: npt.ArrayLike | None = None) -> bool:
        """Add a pane for an already computed ``result`` (InferenceResult or
        :class:`GroundTruthClip`) on its own mesh. Returns False (after ``error``) when the
        view is full or the faces do not fit the vertices; nothing changes then."""
        if not self._free():
            return False
        engine = engine if engine is not None else self.main.engine
        n_v = int(vertices_of(result).shape[1])
        if triangles is not None:
            tri = np.asarray(triangles)
            if tri.ndim != 2 or tri.shape[1] != 3 or tri.size == 0 or tri.min() < 0 or tri.max() >= n_v:
                self._error(f"cannot show {name!r}: its faces (shape {tri.shape}) do not index its "
                            f"{n_v} vertices")
                return False
        pane = ComparisonPane(self, self._unique(name), result, engine, kind=kind,
                              errors=errors, features=features, overrides=overrides,
                              audio_path=audio_path, audio=audio, sequence=sequence,
                              triangles=triangles)
        self._add(pane)
        return True

    def add_audio(self, path: str | Path, overrides: Overrides | None = None) -> None:
        """Another clip (speaker A vs B) with the main engine and template; encode + decode
        in the runner. ``overrides`` default: none (the clip's own predicted style)."""
        if not self._free() or not self._need_main(audio=False):
            return
        path = Path(path)
        engine, template = self.main.engine, self.main.template
        assert engine is not None            # _need_main
        ov = overrides if overrides is not None else Overrides()

        def job() -> tuple[npt.NDArray[np.float32], ClipFeatures, InferenceResult]:
            wav = load_audio(path)
            feats = engine.encode(wav)
            return wav, feats, engine.decode(feats, ov, template=template)

        def done(value: tuple[npt.NDArray[np.float32], ClipFeatures, InferenceResult]) -> None:
            wav, feats, result = value
            self.add_source(path.name, result, engine, kind="audio", features=feats,
                            overrides=ov, audio_path=path, audio=wav)

        self._submit(f"encoding {path.name}", job, done)

    def add_overrides(self, overrides: Overrides, name: str | None = None) -> None:
        """The main clip decoded with other ``overrides`` (decode only, in the runner);
        follows the main clip when it changes."""
        if not self._free():
            return
        s = self.main
        engine, feats, template = s.engine, s.features, s.template
        if engine is None or feats is None:
            self._error("open a checkpoint and an audio clip in the main window first")
            return
        try:
            engine.check_overrides(overrides)
        except MemoryTalkerError as err:
            self._error(str(err))
            return
        name = name or describe_overrides(overrides)

        def done(result: InferenceResult) -> None:
            self.add_source(name, result, engine, kind="overrides", features=feats,
                            overrides=overrides, audio_path=s.audio_path, audio=s.audio)

        self._submit(f"decoding {name}", lambda: engine.decode(feats, overrides, template=template),
                     done)

    def add_checkpoint(self, path: str | Path, release: dict[str, Any] | None = None) -> None:
        """The main clip through another checkpoint (loaded + encoded in the runner).

        ``release``: ``path`` is a release ``.pth``, converted first with these keyword
        arguments of :func:`memorytalker.model.release_import.import_release_cached`
        (dataset, template, stage, hubert_config), as ``Session.import_release`` does."""
        if not self._free():
            return
        path = Path(path)
        wav = self.main.audio
        if wav is None:
            self._error("open an audio clip in the main window first")
            return
        ov = Overrides()

        def job() -> tuple[Engine, ClipFeatures, InferenceResult]:
            ckpt = path if release is None else import_release_cached(path, **release)
            engine = Engine.from_checkpoint(ckpt, device=getattr(self.main, "device", None))
            feats = engine.encode(wav)
            return engine, feats, engine.decode(feats, ov)

        def done(value: tuple[Engine, ClipFeatures, InferenceResult]) -> None:
            engine, feats, result = value
            name = path.stem if release is None else f"{path.stem} (release, {release.get('dataset')})"
            self.add_source(name, result, engine, kind="checkpoint", features=feats,
                            overrides=ov, audio_path=self.main.audio_path, audio=wav)

        self._submit(f"loading {path.name}", job, done)

    def add_dataset_sequence(self, root: str | Path, split: str, sequence_id: str, *,
                             kind: str = "auto", dataset: TalkingFaceDataset | None = None,
                             ground_truth_only: bool = False) -> None:
        """Prediction (with its :class:`ErrorTrack`: per-vertex error, running LVE/FVE) and
        ground-truth panes of one dataset sequence (FaceFormer layout or synthetic corpus),
        computed in the runner; ``ground_truth_only``: the ground truth alone, on its own mesh
        (no model needed). The dataset's lip set (and lip-gap pairs) serve every pane of its
        mesh (:meth:`lip_indices`, :meth:`lip_pairs`)."""
        needed = 1 if ground_truth_only else 2
        if not self._free(needed) or (not ground_truth_only and not self._need_main(audio=False)):
            return
        engine = self.main.engine

        def job() -> _SequencePanes:
            ds = dataset if dataset is not None else open_dataset(root, split, kind)
            seq = ds[ds.index_of(sequence_id)]
            if ground_truth_only:
                verts = np.asarray(seq.vertices, dtype=np.float32)
                return None, None, GroundTruthClip(verts, np.asarray(seq.template, np.float32),
                                                   float(seq.fps)), (seq, ds)
            assert engine is not None        # _need_main
            src, track = _predict_sequence(seq, engine, ds)
            assert src.gt_vertices is not None   # a dataset sequence has its ground truth
            gt = GroundTruthClip(src.gt_vertices, np.asarray(seq.template, np.float32), float(seq.fps))
            return src, track, gt, (seq, ds)

        def done(value: _SequencePanes) -> None:
            src, track, gt, (seq, ds) = value
            if not self._free(needed):
                return
            n = int(gt.vertices.shape[1])
            self.set_lip_set(n, getattr(ds, "lip_indices", None), getattr(ds, "lip_gap_pairs", None))
            name = str(getattr(seq, "id", sequence_id))
            if src is not None:
                assert src.result is not None        # ground_truth_result predicts
                if not self.add_source(f"{name} prediction", src.result, engine, kind="prediction",
                                       errors=track, audio_path=src.audio_path, sequence=(seq, ds)):
                    return
            # a mesh of the ground truth's vertex count: the faces of a pane's engine that has it
            gt_engine = next((q.engine for q in self.panes if q.engine is not None
                              and int(q.engine.config.n_vertices) == n), engine)
            self.add_source(f"{name} ground truth", gt, gt_engine, kind="ground_truth",
                            audio_path=Path(seq.wav_path) if getattr(seq, "wav_path", None) else None)

        self._submit(f"{'opening' if ground_truth_only else 'predicting'} {sequence_id}", job, done)

    def add_main(self) -> bool:
        """Show the main window's clip again as the first pane (after :meth:`remove` took it
        away); False (after ``error``) when it is shown already, the view is full or the main
        window has no clip."""
        if self.main_pane is not None:
            self._error("the main window's clip is shown already")
            return False
        if self.main.result is None:
            self._error("open a checkpoint and an audio clip in the main window first")
            return False
        if not self._free():
            return False
        self.main_removed = False
        self._insert_main(self.main.result)
        return True

    def remove(self, index: int) -> None:
        """Remove pane ``index``. The main pane may go too (a ground truth compared without
        the main window's unrelated clip); :meth:`add_main` brings it back. The sound moves
        to the first pane when its pane goes."""
        if not 0 <= index < len(self.panes):
            return
        pane = self.panes.pop(index)
        if pane.kind == "main":
            self.main_removed = True
        if pane is self.sound_pane:
            self.sound_pane = next((p for p in self.panes if p.audio is not None or p.audio_path is not None), None)
            if self.playing:
                self.pause()
            self.emit("sound", self.sound)
        self._curves = None
        self._length_changed()
        self.emit("removed", index)

    def close(self) -> None:
        """Stop playback and following the main session; results of jobs still running are
        dropped."""
        self.closed = True
        for u in self._unsub:
            u()
        self._unsub = []
        super().close()

    # -- internals -------------------------------------------------------------------------
    def _main_name(self) -> str:
        p = self.main.audio_path
        return f"main: {Path(p).name}" if p else "main"

    def _unique(self, name: str) -> str:
        names = {p.name for p in self.panes}
        out, i = name, 2
        while out in names:
            out, i = f"{name} ({i})", i + 1
        return out

    def _free(self, needed: int = 1) -> bool:
        if len(self.panes) + needed > MAX_SOURCES:
            self._error(f"the comparison shows at most {MAX_SOURCES} panes; remove one first")
            return False
        return True

    def _need_main(self, audio: bool = True) -> bool:
        """The main window has a model (and a clip): the jobs that use them can run."""
        s = self.main
        if s.engine is None or (audio and s.audio is None):
            self._error("open a checkpoint and an audio clip in the main window first")
            return False
        return True

    def _add(self, pane: ComparisonPane, index: int | None = None) -> None:
        self.panes.insert(len(self.panes) if index is None else index, pane)
        if self.sound_pane is None and not self._silent and (pane.audio is not None or pane.audio_path is not None):
            self.sound_pane = pane          # the first pane with audio plays until another is chosen
            self.emit("sound", self.sound)
        self._curves = None
        pane.sync(self.frame, emit=False)
        self._length_changed()
        self.emit("added", pane)

    def _insert_main(self, result: InferenceResult) -> None:
        s = self.main
        self._main_state = (s.features, s.engine)
        self._add(ComparisonPane(self, self._main_name(), result, s.engine, kind="main",
                                 features=s.features, audio_path=s.audio_path, audio=s.audio), 0)

    def _error(self, msg: str) -> None:
        log.warning("compare: %s", msg)
        self.emit("error", str(msg))

    def _submit(self, label: str, job: Callable[[], Any], done: Callable[[Any], None],
                on_error: Callable[[str], None] | None = None) -> None:
        """Run ``job`` in the runner, then ``done(value)``; a failure becomes ``error`` (or
        ``on_error(message)`` when given)."""
        self.pending += 1
        self.emit("busy", label)
        report = on_error or self._error

        def ok(value: Any) -> None:
            self.pending -= 1
            if self.closed:
                return
            self.emit("busy", "")
            try:
                done(value)
            except MemoryTalkerError as err:
                report(str(err))

        def failed(err: BaseException) -> None:
            self.pending -= 1
            if self.closed:
                return
            self.emit("busy", "")
            if isinstance(err, MemoryTalkerError):
                report(str(err))
            else:
                log.error("compare job %s failed", label, exc_info=err)
                report(f"{label} failed with an internal error: {type(err).__name__}: {err}")

        self.runner.submit(job, ok, failed, label)

    def _on_main_result(self, result: InferenceResult) -> None:
        s = self.main
        main = self.main_pane
        features, engine = self._main_state
        new_clip, new_engine = s.features is not features, s.engine is not engine
        self._main_state = (s.features, s.engine)
        if main is None:
            if not self.main_removed and self._free():
                self._insert_main(result)
        else:
            main.features, main.audio_path, main.audio = s.features, s.audio_path, s.audio
            main.set_result(result, s.engine)
            main.name = self._main_name()
        if (new_clip or new_engine) and s.engine is not None and s.features is not None \
                and features is not None:
            self._follow_main(new_clip, new_engine)
        self._curves = None
        self._length_changed()
        self.emit("changed")

    def _follow_main(self, new_clip: bool, new_engine: bool) -> None:
        """The main window opened another clip or checkpoint: no pane keeps showing what no
        longer fits. Panes of the main model follow it: same-clip panes are re-decoded on the
        new clip (slot overrides the model lacks dropped), other-clip and prediction panes
        re-run through a new model; other-checkpoint panes run the new clip (each on its own
        mesh). Ground-truth panes stay. Until its job ends a pane is ``stale``; a ``notice``
        says what changed."""
        s = self.main
        engine, feats = s.engine, s.features
        assert engine is not None and feats is not None   # called when the main window has a clip
        n_slots = engine.config.n_slots
        notes = []
        for p in list(self.panes):
            if p.kind == "main":
                continue
            ov, dropped = (p.spec_overrides or Overrides()).fitted(n_slots)
            if dropped and p.kind in ("overrides", "audio"):
                notes.append(f"{p.name!r}: slot override(s) {', '.join(map(str, dropped))} dropped "
                             f"(the model has {n_slots} slots)")
                p.spec_overrides = ov
            # each job binds this pane's values now (functools.partial), not the loop's last
            if p.kind == "overrides":
                self._recompute(p, engine, partial(_decode_again, engine, feats, ov, s.template),
                                audio=(s.audio_path, s.audio))
            elif p.kind == "audio" and new_engine and p.audio is not None:
                self._recompute(p, engine, partial(_encode_decode, engine, p.audio, ov, s.template))
            elif p.kind == "checkpoint" and new_clip and s.audio is not None and p.engine is not None:
                self._recompute(p, p.engine, partial(_encode_decode, p.engine, s.audio,
                                                     p.spec_overrides or Overrides(), None),
                                audio=(s.audio_path, s.audio))
            elif p.kind == "prediction" and new_engine and p.sequence is not None:
                seq, ds = p.sequence
                self._recompute(p, engine, partial(_predict_sequence, seq, engine, ds))
        if notes:
            msg = "; ".join(notes)
            log.warning("compare: %s", msg)
            self.emit("notice", msg)

    def _recompute(self, pane: ComparisonPane, engine: Engine | None, job: Callable[[], _Recomputed],
                   audio: tuple[Path | None, npt.NDArray[np.float32] | None] | None = None) -> None:
        """Run ``job()`` -> ``(result, features)`` (a prediction: ``(source, error track)``)
        in the runner and show it in ``pane``; the pane is ``stale`` meanwhile. A pane whose
        job fails (e.g. a dataset of another mesh) is removed, with the reason as ``notice``."""
        pane.stale = True
        token = pane.job = object()          # a later request for this pane wins

        def failed(msg: str) -> None:
            if pane in self.panes and pane.job is token:
                self.remove(self.panes.index(pane))
                self.emit("notice", f"removed {pane.name!r}: {msg}")

        def done(value: _Recomputed) -> None:
            if pane not in self.panes or pane.job is not token:
                return
            first, second = value
            result: MotionClip | None
            if isinstance(first, ComparisonSource):       # a prediction and its error track
                pane.errors = cast("ErrorTrack", second)
                result = first.result
            else:
                result, pane.features = first, cast("ClipFeatures", second)
            if audio is not None:
                pane.audio_path, pane.audio = audio
            pane.set_result(result, engine)
            self._curves = None
            self._length_changed()
            self.emit("changed")

        self._submit(f"updating {pane.name}", job, done, failed)


if TYPE_CHECKING:  # pragma: no cover
    def _clip_types(a: InferenceResult, b: GroundTruthClip, c: ComparisonSource,
                    d: DatasetSequence) -> list[MotionClip]:
        """Never called: mypy checks here that every clip class is a MotionClip."""
        return [a, b, c, d]
