"""Evaluation metrics of the paper (numpy only).

Inputs are vertex arrays ``(T, V, 3)`` in the dataset's units (metres for the synthetic corpus
and VOCASET); every function states the unit of its result in terms of that input unit
("m" below). Per-sequence functions return plain floats; :class:`MetricAccumulator` collects
a test set and returns the corpus-level values of the paper's table.

Metrics
-------
- LVE (lip vertex error): per frame, the max over lip vertices of the squared L2 error;
  mean over frames (m^2). Corpus level: mean over *all* test frames.
- lip max L2: per frame, the max over lip vertices of the L2 error (sqrt of the LVE term);
  mean over frames (m).
- mean lip error: mean L2 error over lip vertices and frames (m).
- FVE (face vertex error): per frame, the mean over all vertices of the squared L2 error;
  mean over frames (m^2).
- FDD (upper-face dynamics deviation, as CodeTalker's ``main/cal_metric.py`` computes it): per
  upper-face vertex, the temporal std of the *squared* motion norm ``||v_t - template||^2``;
  mean over vertices; GT minus prediction (m^2). Corpus level: mean over sequences. VOCASET
  papers print it x1e-7.
- LDTW (lip dynamic time warping): DTW between predicted and GT lip trajectories normalised
  by the warping-path length (m); see :func:`ldtw`. Corpus level: mean over sequences.

Lip max L2 and LDTW are this project's definitions: the paper names them but gives no formula
or code (see :func:`lip_max_l2` and :func:`ldtw`).
- mouth-opening amplitude per utterance (m) and its Pearson r between prediction and GT
  across test utterances (the style-correlation target).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from memorytalker.errors import MemoryTalkerError, SpeakerMapError

logger = logging.getLogger(__name__)

__all__ = [
    "MetricInputError",
    "SCALES",
    "METRIC_INFO",
    "lve",
    "lip_max_l2",
    "mean_lip_error",
    "fve",
    "fdd",
    "ldtw",
    "dtw",
    "mouth_opening_amplitude",
    "pearson_r",
    "silhouette",
    "MetricAccumulator",
    "format_table",
]


class MetricInputError(MemoryTalkerError, ValueError):
    """Arrays given to a metric have the wrong shape, indices or values.

    Both a :class:`ValueError` (programming use) and a :class:`MemoryTalkerError` (the CLI
    shows the message when an evaluation is given mismatched ground truth).
    """


# --------------------------------------------------------------------------------------------
# validation helpers


def _as_vertices(name: str, x: Any) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 3 or a.shape[-1] != 3:
        raise MetricInputError(f"{name}: expected vertices of shape (T, V, 3), got {a.shape}")
    if a.shape[0] == 0:
        raise MetricInputError(f"{name}: needs at least one frame, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise MetricInputError(f"{name}: contains NaN or inf values")
    return a


def _pair(fn: str, pred: Any, gt: Any) -> tuple[np.ndarray, np.ndarray]:
    p = _as_vertices(f"{fn}: pred", pred)
    g = _as_vertices(f"{fn}: gt", gt)
    if p.shape != g.shape:
        raise MetricInputError(
            f"{fn}: pred and gt must have the same shape (T, V, 3), got {p.shape} and {g.shape}"
        )
    return p, g


def _indices(fn: str, what: str, idx: Any, n_vertices: int) -> np.ndarray:
    a = np.asarray(idx)
    if a.ndim != 1 or a.size == 0:
        raise MetricInputError(f"{fn}: {what} must be a non-empty 1-D index array, got shape {a.shape}")
    if not np.issubdtype(a.dtype, np.integer):
        raise MetricInputError(f"{fn}: {what} must be integers, got dtype {a.dtype}")
    if a.min() < 0 or a.max() >= n_vertices:
        raise MetricInputError(
            f"{fn}: {what} must lie in [0, {n_vertices}), got range [{a.min()}, {a.max()}]"
        )
    return a.astype(np.int64)


# --------------------------------------------------------------------------------------------
# per-frame terms (used by the per-sequence functions and the accumulator)


def _lip_sq_err(fn: str, pred: Any, gt: Any, lip_indices: Any) -> np.ndarray:
    """(T, L) squared L2 error at the lip vertices."""
    p, g = _pair(fn, pred, gt)
    idx = _indices(fn, "lip_indices", lip_indices, p.shape[1])
    d = p[:, idx] - g[:, idx]
    return np.sum(d * d, axis=-1)


def _motion_std(v: np.ndarray, template: np.ndarray, idx: np.ndarray) -> float:
    """Mean over ``idx`` vertices of the temporal std (ddof 0) of ``||v_t - template||^2``."""
    d = v[:, idx] - template[None, idx]
    return float(np.mean(np.std(np.sum(d * d, axis=-1), axis=0)))  # (T, U) -> std over T


# --------------------------------------------------------------------------------------------
# per-sequence metrics


def lve(pred: Any, gt: Any, lip_indices: Any) -> float:
    """Lip vertex error of one sequence, m^2.

    ``mean_t max_{l in lips} ||pred[t, l] - gt[t, l]||^2``.

    Args:
        pred, gt: ``(T, V, 3)``.
        lip_indices: ``(L,)`` vertex indices.
    """
    return float(np.mean(np.max(_lip_sq_err("lve", pred, gt, lip_indices), axis=1)))


def lip_max_l2(pred: Any, gt: Any, lip_indices: Any) -> float:
    """Mean over frames of the largest lip-vertex L2 error, m.

    ``mean_t max_l ||pred[t, l] - gt[t, l]||`` (the sqrt of the LVE term, before the mean).
    This project's definition: the paper reports a lip-max L2 without defining it.
    """
    sq = _lip_sq_err("lip_max_l2", pred, gt, lip_indices)
    return float(np.mean(np.sqrt(np.max(sq, axis=1))))


def mean_lip_error(pred: Any, gt: Any, lip_indices: Any) -> float:
    """Mean L2 error over lip vertices and frames, m: ``mean_{t,l} ||pred[t,l] - gt[t,l]||``."""
    return float(np.mean(np.sqrt(_lip_sq_err("mean_lip_error", pred, gt, lip_indices))))


def fve(pred: Any, gt: Any) -> float:
    """Face vertex error, m^2: ``mean_t mean_v ||pred[t, v] - gt[t, v]||^2`` over all vertices."""
    p, g = _pair("fve", pred, gt)
    d = p - g
    return float(np.mean(np.sum(d * d, axis=-1)))


def fdd(pred: Any, gt: Any, template: Any, upper_face_indices: Any, *, absolute: bool = False) -> float:
    """Upper-face dynamics deviation of one sequence, m^2 (CodeTalker's ``cal_metric.py``).

    For each upper-face vertex ``u`` the squared motion norm
    ``m_t(u) = ||x[t, u] - template[u]||^2`` over frames, its temporal standard deviation
    ``s(u) = std_t m_t(u)`` (population std, ddof 0, as ``np.std``), then ``S = mean_u s(u)``.
    The result is ``S_gt - S_pred`` (signed, as in the papers: positive when the prediction
    is too static). With ``absolute=True`` it is
    ``|S_gt - S_pred|``, the variant some papers report; note the accumulator averages the
    per-sequence values, so the mean of absolute values differs from the absolute mean.

    Args:
        pred, gt: ``(T, V, 3)``.
        template: ``(V, 3)`` the neutral face of the subject.
        upper_face_indices: ``(U,)`` vertex indices.
        absolute: return ``|S_gt - S_pred|``.
    """
    p, g = _pair("fdd", pred, gt)
    tpl = np.asarray(template, dtype=np.float64)
    if tpl.shape != p.shape[1:]:
        raise MetricInputError(f"fdd: template must have shape {p.shape[1:]} (V, 3), got {tpl.shape}")
    idx = _indices("fdd", "upper_face_indices", upper_face_indices, p.shape[1])
    diff = _motion_std(g, tpl, idx) - _motion_std(p, tpl, idx)
    return abs(diff) if absolute else diff


#: Largest DTW table (N * M cells, about 24 bytes each) that :func:`dtw` builds.
DTW_MAX_CELLS = 10_000_000


def dtw(a: Any, b: Any, *, max_cells: int = DTW_MAX_CELLS) -> tuple[float, int]:
    """Classic DTW between two feature sequences with Euclidean local cost.

    ``C[i, j] = ||a_i - b_j||_2``; ``D[0, 0] = C[0, 0]``;
    ``D[i, j] = C[i, j] + min(D[i-1, j-1], D[i-1, j], D[i, j-1])`` (steps (1,1), (1,0),
    (0,1); out-of-range cells are +inf). Returns ``(D[N-1, M-1], path_length)``, where
    ``path_length`` is the number of cells on the optimal path found by following the arg-min
    predecessor back from ``(N-1, M-1)``; ties prefer the diagonal, then (i-1, j), then
    (i, j-1). Computed by anti-diagonal wavefronts (vectorised, O(N M) time and memory).

    Args:
        a: ``(N, F)``; b: ``(M, F)``.
        max_cells: refuse (``MetricInputError``) tables larger than this (memory guard).
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or len(a) == 0 or len(b) == 0:
        raise MetricInputError(f"dtw: expected non-empty (N, F) and (M, F) arrays, got {a.shape} and {b.shape}")
    n, m = len(a), len(b)
    if n * m > max_cells:
        raise MetricInputError(
            f"dtw: {n} x {m} frames exceed the {max_cells}-cell limit; evaluate shorter clips "
            "or turn LDTW off (MetricAccumulator(compute_ldtw=False))"
        )
    # Direct differences give exact zeros on equal rows; the expansion (clipped at 0 against
    # rounding) saves memory when N * M * F is large.
    if n * m * a.shape[1] <= 2_000_000:
        cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    else:
        sq = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
        cost = np.sqrt(np.maximum(sq, 0.0))
    acc = np.full((n, m), np.inf)
    length = np.zeros((n, m), dtype=np.int64)
    acc[0, 0] = cost[0, 0]
    length[0, 0] = 1
    for k in range(1, n + m - 1):
        i = np.arange(max(0, k - m + 1), min(n - 1, k) + 1)
        j = k - i
        # candidates: diagonal, up (i-1, j), left (i, j-1)
        cand = np.full((3, len(i)), np.inf)
        clen = np.zeros((3, len(i)), dtype=np.int64)
        ok = (i > 0) & (j > 0)
        cand[0, ok] = acc[i[ok] - 1, j[ok] - 1]
        clen[0, ok] = length[i[ok] - 1, j[ok] - 1]
        ok = i > 0
        cand[1, ok] = acc[i[ok] - 1, j[ok]]
        clen[1, ok] = length[i[ok] - 1, j[ok]]
        ok = j > 0
        cand[2, ok] = acc[i[ok], j[ok] - 1]
        clen[2, ok] = length[i[ok], j[ok] - 1]
        best = np.argmin(cand, axis=0)  # first minimum: diagonal preferred on ties
        cols = np.arange(len(i))
        acc[i, j] = cost[i, j] + cand[best, cols]
        length[i, j] = clen[best, cols] + 1
    return float(acc[n - 1, m - 1]), int(length[n - 1, m - 1])


def ldtw(pred: Any, gt: Any, lip_indices: Any) -> float:
    """Lip DTW distance of one sequence, m.

    Definition (this project's; the paper gives no code): the frame feature is the flattened
    lip vertices, ``a_t = pred[t, lips].reshape(L*3)`` and ``b_t = gt[t, lips].reshape(L*3)``;
    the local cost is the Euclidean distance ``||a_i - b_j||`` (m); the warping is classic DTW
    with steps (1,0), (0,1), (1,1) and boundary conditions (0,0) -> (T_pred-1, T_gt-1) (see
    :func:`dtw`); LDTW = total cost of the optimal path / number of cells on that path, i.e.
    the mean local cost along the optimal alignment. It is 0 for identical sequences and
    tolerant to small time shifts. For equal lengths T it never exceeds the frame-wise mean
    distance ``mean_t ||a_t - b_t||``: the diagonal is an admissible path of total cost
    ``T * mean``, so the optimal total is at most that, and every path has at least
    ``max(T1, T2) = T`` cells.

    Args:
        pred: ``(T1, V, 3)``; gt: ``(T2, V, 3)`` (lengths may differ, vertex counts must not).
        lip_indices: ``(L,)`` vertex indices.
    """
    p = _as_vertices("ldtw: pred", pred)
    g = _as_vertices("ldtw: gt", gt)
    if p.shape[1:] != g.shape[1:]:
        raise MetricInputError(f"ldtw: pred and gt must have the same (V, 3), got {p.shape} and {g.shape}")
    idx = _indices("ldtw", "lip_indices", lip_indices, p.shape[1])
    a = p[:, idx].reshape(len(p), -1)
    b = g[:, idx].reshape(len(g), -1)
    total, length = dtw(a, b)
    return total / length


def mouth_opening_amplitude(
    vertices: Any,
    lip_gap_pairs: Any,
    *,
    axis: int = 1,
    low: float = 5.0,
    high: float = 95.0,
) -> float:
    """Mouth-opening amplitude of one utterance, m.

    The gap at frame t is the mean over the given (upper, lower) lip vertex pairs of the
    coordinate difference ``x[t, upper, axis] - x[t, lower, axis]`` (``axis=1``: the vertical
    y axis of this project's face, y up). The amplitude is the ``high``-th minus the ``low``-th
    percentile of the gap over frames (numpy's linear interpolation), robust to single-frame
    outliers and independent of the sign convention and of the resting gap.

    Args:
        vertices: ``(T, V, 3)``.
        lip_gap_pairs: ``(P, 2)`` int, columns (upper-lip vertex, lower-lip vertex).
        axis: coordinate axis of the opening (0, 1 or 2).
        low, high: percentiles, ``0 <= low < high <= 100``.
    """
    v = _as_vertices("mouth_opening_amplitude: vertices", vertices)
    pairs = np.asarray(lip_gap_pairs)
    if pairs.ndim != 2 or pairs.shape[1] != 2 or pairs.shape[0] == 0:
        raise MetricInputError(
            f"mouth_opening_amplitude: lip_gap_pairs must have shape (P, 2) with P >= 1, got {pairs.shape}"
        )
    _indices("mouth_opening_amplitude", "lip_gap_pairs", pairs.reshape(-1), v.shape[1])
    if axis not in (0, 1, 2):
        raise MetricInputError(f"mouth_opening_amplitude: axis must be 0, 1 or 2, got {axis}")
    if not 0.0 <= low < high <= 100.0:
        raise MetricInputError(f"mouth_opening_amplitude: need 0 <= low < high <= 100, got {low}, {high}")
    gap = np.mean(v[:, pairs[:, 0], axis] - v[:, pairs[:, 1], axis], axis=1)  # (T,)
    return float(np.percentile(gap, high) - np.percentile(gap, low))


def pearson_r(x: Any, y: Any) -> float:
    """Pearson correlation coefficient of two 1-D samples (unitless, in [-1, 1]).

    ``sum (x - mx)(y - my) / sqrt(sum (x - mx)^2 * sum (y - my)^2)``. Returns NaN (and logs a
    warning) when either sample is constant; raises for fewer than 2 points or unequal sizes.
    """
    a = np.asarray(x, dtype=np.float64).reshape(-1) if np.ndim(x) <= 1 else None
    b = np.asarray(y, dtype=np.float64).reshape(-1) if np.ndim(y) <= 1 else None
    if a is None or b is None:
        raise MetricInputError(f"pearson_r: expected 1-D samples, got shapes {np.shape(x)} and {np.shape(y)}")
    if a.shape != b.shape:
        raise MetricInputError(f"pearson_r: samples must have the same length, got {a.size} and {b.size}")
    if a.size < 2:
        raise MetricInputError(f"pearson_r: needs at least 2 points, got {a.size}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise MetricInputError("pearson_r: samples contain NaN or inf values")
    da = a - a.mean()
    db = b - b.mean()
    denom = math.sqrt(float(np.sum(da * da)) * float(np.sum(db * db)))
    if denom == 0.0:
        logger.warning("pearson_r: a sample is constant; correlation undefined (NaN)")
        return float("nan")
    return float(np.clip(np.sum(da * db) / denom, -1.0, 1.0))


# --------------------------------------------------------------------------------------------
# corpus level


def silhouette(X: Any, labels: Sequence[Any]) -> float:
    """Mean silhouette coefficient of ``labels`` on points ``X`` (N, D), Euclidean, in [-1, 1].

    For point i: ``a`` = mean distance to the other members of its cluster, ``b`` = the
    smallest mean distance to the members of another cluster, ``s = (b - a) / max(a, b)``
    (0 for a point alone in its cluster, and 0 when a = b = 0). Near 1: tight separated
    clusters; near 0: no structure; negative: points sit closer to another cluster.
    Returns NaN when there are fewer than 2 clusters or as many clusters as points.
    """
    A = np.asarray(X, dtype=np.float64)
    if A.ndim == 1:
        A = A[:, None]
    lab = np.asarray([str(x) for x in labels])
    if A.ndim != 2 or A.shape[0] != lab.shape[0]:
        raise SpeakerMapError(f"silhouette: {lab.shape[0]} labels for points of shape {A.shape}")
    uniq, inv = np.unique(lab, return_inverse=True)
    n = A.shape[0]
    if len(uniq) < 2 or len(uniq) >= n:
        return float("nan")
    sq = np.sum(A * A, axis=1)
    d = np.sqrt(np.maximum(sq[:, None] + sq[None, :] - 2.0 * A @ A.T, 0.0))
    np.fill_diagonal(d, 0.0)
    onehot = np.zeros((n, len(uniq)))
    onehot[np.arange(n), inv] = 1.0
    sizes = onehot.sum(axis=0)                       # (K,)
    sums = d @ onehot                                # (N, K) total distance to each cluster
    own = sizes[inv] - 1.0
    a = np.where(own > 0, sums[np.arange(n), inv] / np.maximum(own, 1.0), 0.0)
    mean_other = sums / sizes[None, :]
    mean_other[np.arange(n), inv] = np.inf
    b = mean_other.min(axis=1)
    denom = np.maximum(a, b)
    s = np.where((own > 0) & (denom > 0), (b - a) / np.where(denom > 0, denom, 1.0), 0.0)
    return float(np.mean(s))


@dataclass
class MetricAccumulator:
    """Collects test sequences and returns the corpus-level values of the paper's table.

    Frame-level metrics (LVE, lip max L2, FVE) are means over *all* test frames (a long
    sequence weighs more: not a mean of per-sequence means); mean lip error is over all frames
    and lip vertices; FDD and LDTW are means over sequences; ``mouth_amplitude_r`` is the
    Pearson r between predicted and GT mouth-opening amplitudes across sequences (needs
    ``lip_gap_pairs`` and at least 2 sequences).

    Args:
        lip_indices: ``(L,)`` lip vertex indices.
        upper_face_indices: ``(U,)``; FDD is reported only when given (and a template is
            passed to :meth:`add`).
        lip_gap_pairs: ``(P, 2)``; the amplitude correlation is reported only when given.
        fdd_absolute: average ``|S_gt - S_pred|`` instead of the signed difference.
        compute_ldtw: LDTW is O(T^2) per sequence; turn it off for very long clips.
    """

    lip_indices: Sequence[int] | np.ndarray
    upper_face_indices: Sequence[int] | np.ndarray | None = None
    lip_gap_pairs: Sequence[Sequence[int]] | np.ndarray | None = None
    fdd_absolute: bool = False
    compute_ldtw: bool = True
    per_sequence: list[dict[str, Any]] = field(default_factory=list, init=False)
    _sums: dict[str, float] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        self._sums = {"lve": 0.0, "lip_max_l2": 0.0, "fve": 0.0, "lip_err": 0.0, "frames": 0.0, "lip_points": 0.0}

    def add(self, pred: Any, gt: Any, template: Any = None, *, seq_id: str | None = None) -> dict[str, Any]:
        """Add one test sequence (``pred``, ``gt`` ``(T, V, 3)``, ``template`` ``(V, 3)``).

        Returns the per-sequence record (also appended to :attr:`per_sequence`).
        """
        sq = _lip_sq_err("MetricAccumulator.add", pred, gt, self.lip_indices)  # validates
        p = np.asarray(pred, dtype=np.float64)
        g = np.asarray(gt, dtype=np.float64)
        t = sq.shape[0]
        frame_max = np.max(sq, axis=1)
        d = p - g
        frame_fve = np.mean(np.sum(d * d, axis=-1), axis=1)
        self._sums["lve"] += float(frame_max.sum())
        self._sums["lip_max_l2"] += float(np.sqrt(frame_max).sum())
        self._sums["fve"] += float(frame_fve.sum())
        self._sums["lip_err"] += float(np.sqrt(sq).sum())
        self._sums["frames"] += t
        self._sums["lip_points"] += sq.size
        rec: dict[str, Any] = {
            "id": seq_id if seq_id is not None else f"seq{len(self.per_sequence)}",
            "n_frames": t,
            "lve": float(frame_max.mean()),
            "lip_max_l2": float(np.sqrt(frame_max).mean()),
            "mean_lip_error": float(np.sqrt(sq).mean()),
            "fve": float(frame_fve.mean()),
        }
        if self.upper_face_indices is not None and template is not None:
            rec["fdd"] = fdd(p, g, template, self.upper_face_indices, absolute=self.fdd_absolute)
        if self.compute_ldtw:
            rec["ldtw"] = ldtw(p, g, self.lip_indices)
        if self.lip_gap_pairs is not None:
            rec["amp_pred"] = mouth_opening_amplitude(p, self.lip_gap_pairs)
            rec["amp_gt"] = mouth_opening_amplitude(g, self.lip_gap_pairs)
        self.per_sequence.append(rec)
        return rec

    def __len__(self) -> int:
        return len(self.per_sequence)

    def results(self) -> dict[str, float]:
        """Corpus-level values, in the input units (see :data:`METRIC_INFO`).

        Keys: ``lve``, ``lip_max_l2``, ``mean_lip_error``, ``fve``, ``fdd`` (when available),
        ``ldtw`` (when computed), ``mouth_amplitude_r`` (when available), ``n_sequences``,
        ``n_frames``. Raises :class:`MetricInputError` when nothing was added.
        """
        if not self.per_sequence:
            raise MetricInputError("MetricAccumulator.results: no sequence was added")
        s = self._sums
        out: dict[str, float] = {
            "lve": s["lve"] / s["frames"],
            "lip_max_l2": s["lip_max_l2"] / s["frames"],
            "mean_lip_error": s["lip_err"] / s["lip_points"],
            "fve": s["fve"] / s["frames"],
        }
        fdds = [r["fdd"] for r in self.per_sequence if "fdd" in r]
        if fdds:
            out["fdd"] = float(np.mean(fdds))
        if self.compute_ldtw:
            out["ldtw"] = float(np.mean([r["ldtw"] for r in self.per_sequence]))
        if self.lip_gap_pairs is not None and len(self.per_sequence) >= 2:
            out["mouth_amplitude_r"] = pearson_r(
                [r["amp_pred"] for r in self.per_sequence], [r["amp_gt"] for r in self.per_sequence]
            )
        out["n_sequences"] = float(len(self.per_sequence))
        out["n_frames"] = float(s["frames"])
        return out


# --------------------------------------------------------------------------------------------
# reporting

#: Display factors: a table shows ``value / scale``. Keyed by dataset then metric. Values are in
#: the dataset's own units: metres for VOCASET and the synthetic corpus; BIWI as distributed
#: (the papers label its LVE mm^2). ``ldtw`` and the L2 errors are this project's choice
#: (shown in mm for metre data); the paper's scales are LVE x1e-5 (VOCASET) / x1e-4 (BIWI),
#: FVE x1e-6 (VOCASET) and FDD x1e-7 (VOCASET) / x1e-5 (BIWI), FDD in squared units.
SCALES: dict[str, dict[str, float]] = {
    "vocaset": {"lve": 1e-5, "fve": 1e-6, "fdd": 1e-7, "lip_max_l2": 1e-3, "mean_lip_error": 1e-3, "ldtw": 1e-3,
                "bilabial_median_gap": 1e-3},
    "biwi": {"lve": 1e-4, "fve": 1e-4, "fdd": 1e-5, "lip_max_l2": 1.0, "mean_lip_error": 1.0, "ldtw": 1.0},
}
SCALES["synthetic"] = dict(SCALES["vocaset"])

#: metric -> (column label, unit kind: "sq" squared length, "len" length, "none", "count";
#: arrow: ↓ lower is better, ↑ higher is better, "" neither).
METRIC_INFO: dict[str, tuple[str, str, str]] = {
    "lve": ("LVE", "sq", "↓"),
    "lip_max_l2": ("Lip max L2", "len", "↓"),
    "mean_lip_error": ("Mean lip err", "len", "↓"),
    "fve": ("FVE", "sq", "↓"),
    "fdd": ("FDD", "sq", ""),  # signed GT - pred (squared motion norms): closer to 0 is better
    "ldtw": ("LDTW", "len", "↓"),
    "mouth_amplitude_r": ("Amplitude r", "none", "↑"),
    "bilabials_closed": ("Bilabials closed", "none", "↑"),   # share <= 2.5 mm (evaluate.closure_figures)
    "bilabial_median_gap": ("Bilabial gap", "len", "↓"),     # median tightest lip gap
    "n_sequences": ("Sequences", "count", ""),
    "n_frames": ("Frames", "count", ""),
}

_BASE_UNIT = {"vocaset": "m", "synthetic": "m", "biwi": "mm"}


def _fmt_scale(scale: float) -> str:
    if scale == 1.0:
        return ""
    exp = math.log10(scale)
    if abs(exp - round(exp)) < 1e-9:
        return f"×1e{int(round(exp))} "
    return f"×{scale:g} "


def _column_header(metric: str, dataset: str) -> str:
    label, kind, arrow = METRIC_INFO.get(metric, (metric, "none", ""))
    base = _BASE_UNIT[dataset]
    scale = SCALES[dataset].get(metric, 1.0)
    if kind in ("sq", "len"):
        unit = f"{base}²" if kind == "sq" else base
        if scale == 1e-3 and kind == "len" and base == "m":
            unit_txt = "mm"
        else:
            unit_txt = f"{_fmt_scale(scale)}{unit}"
        return f"{label} ({unit_txt}) {arrow}".rstrip()
    return f"{label} {arrow}".rstrip()


def format_table(results: Mapping[str, Any], dataset: str = "synthetic") -> str:
    """A Markdown table of metric results with units and scale factors in the header.

    Args:
        results: either one result dict (``MetricAccumulator.results()``) or
            ``{row_name: result_dict}`` for several rows (e.g. the ablation: "no memory",
            "+ stage 1", "+ stage 2"). Unknown metric keys get their own column, unscaled;
            a missing value shows as ``-``.
        dataset: ``"synthetic"`` (metres, VOCASET scales), ``"vocaset"`` or ``"biwi"``.

    Returns:
        The table as a string (header, separator, one line per row), each value shown as
        ``value / scale`` with 3 decimals (counts as integers, r with 3 decimals).
    """
    if dataset not in SCALES:
        raise MetricInputError(f"format_table: unknown dataset {dataset!r}; known: {sorted(SCALES)}")
    if results and all(isinstance(v, Mapping) for v in results.values()):
        rows: dict[str, Mapping[str, Any]] = dict(results)
    else:
        rows = {"model": results}
    if not rows:
        raise MetricInputError("format_table: no results to show")
    keys: list[str] = [k for k in METRIC_INFO if any(k in r for r in rows.values())]
    for r in rows.values():
        for k in r:
            if k not in keys:
                keys.append(k)
    header = "| Method | " + " | ".join(_column_header(k, dataset) for k in keys) + " |"
    sep = "|---|" + "|".join("---:" for _ in keys) + "|"
    lines = [header, sep]
    for name, r in rows.items():
        cells = []
        for k in keys:
            v = r.get(k)
            if v is None:
                cells.append("-")
                continue
            kind = METRIC_INFO.get(k, ("", "none", ""))[1]
            fv = float(v)
            if math.isnan(fv):
                cells.append("nan")
            elif kind == "count":
                cells.append(f"{int(round(fv))}")
            else:
                cells.append(f"{fv / SCALES[dataset].get(k, 1.0):.3f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
