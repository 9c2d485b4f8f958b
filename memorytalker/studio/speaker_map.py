"""Speaker map: do per-utterance style features cluster by speaker?

The paper's finding is that after stage 2 the style features ``f_s`` of utterances cluster by
speaker. This module collects, per clip, ``f_s`` (n,) and the mean recalled memory feature
(c,) (stylised memory, the decoder's input), projects both to 2-D with a small numpy PCA and
scores the clustering with the silhouette coefficient, so the claim can be measured rather
than eyeballed.

Collection is slow (one backbone pass per clip) and is meant to run off the GUI thread:
:func:`collect_clip_features` takes ``progress(done, total)`` and ``cancelled() -> bool``
callbacks and raises :class:`memorytalker.utils.progress.Cancelled` between clips when asked to stop.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from memorytalker.errors import MemoryTalkerError, SpeakerMapError
from memorytalker.evaluation.metrics import silhouette
from memorytalker.media.audio import load_audio
from memorytalker.model.inference import Engine, Overrides
from memorytalker.utils.progress import Cancelled

log = logging.getLogger(__name__)

__all__ = [
    "SpeakerMapError",
    "ClipPoint",
    "SpeakerMap",
    "speaker_from_filename",
    "collect_clip_features",
    "pca_2d",
    "build_speaker_map",
]

_SENTENCE = re.compile(r"^(?P<subject>.+?)_sentence\d+$", re.IGNORECASE)


@dataclass(frozen=True)
class ClipPoint:
    """One utterance in the map.

    ``style_features`` (n,) f_s; ``retrieved_mean`` (c,) mean over frames of the recalled
    (stylised) memory feature; ``style_scale`` the predicted scalar scale; ``path`` the wav
    (None for in-memory audio); ``n_frames`` the clip's mesh frames.
    """

    name: str
    speaker: str
    style_features: npt.NDArray[np.float32]
    retrieved_mean: npt.NDArray[np.float32]
    style_scale: float
    n_frames: int
    path: Path | None = None


def speaker_from_filename(name: str | Path) -> str:
    """VOCASET / synthetic-corpus rule: ``<subject>_sentenceNN[.wav]`` -> ``<subject>``.

    Other names: the part before the last ``_`` (``spk3_take2`` -> ``spk3``), else the whole
    stem (each such file is its own speaker).
    """
    stem = Path(str(name)).stem
    m = _SENTENCE.match(stem)
    if m:
        return m.group("subject")
    if "_" in stem.strip("_"):
        return stem.rsplit("_", 1)[0]
    return stem


def _items_from(sources: Any, speakers: Any) -> list[tuple[str, str, Any, Path | None]]:
    """Normalise the accepted inputs to ``[(name, speaker, wav_or_path, path|None)]``."""
    items: list[tuple[str, Any, Path | None]] = []
    dataset_subjects: list[str] | None = None
    if isinstance(sources, (str, Path)):
        root = Path(sources)
        if not root.is_dir():
            raise SpeakerMapError(f"{root}: not a folder of .wav files")
        wavs = sorted(p for p in root.iterdir() if p.suffix.lower() == ".wav")
        if not wavs:
            raise SpeakerMapError(f"{root}: contains no .wav files")
        items = [(p.stem, p, p) for p in wavs]
    elif hasattr(sources, "infos") and hasattr(sources, "item_subjects"):  # TalkingFaceDataset
        items = [(info.id, Path(info.wav_path), Path(info.wav_path)) for info in sources.infos]
        dataset_subjects = [info.subject for info in sources.infos]
    else:
        for i, s in enumerate(sources):
            if isinstance(s, (str, Path)):
                items.append((Path(s).stem, Path(s), Path(s)))
            elif hasattr(s, "wav_path") and hasattr(s, "subject"):  # Sequence / SequenceInfo
                items.append((str(s.id), Path(s.wav_path), Path(s.wav_path)))
                dataset_subjects = (dataset_subjects or []) + [str(s.subject)]
            else:
                items.append((f"clip{i:03d}", np.asarray(s, dtype=np.float32), None))
        if dataset_subjects is not None and len(dataset_subjects) != len(items):
            dataset_subjects = None
    if not items:
        raise SpeakerMapError("no clips given for the speaker map")

    if speakers is None:
        if dataset_subjects is not None:
            labels = dataset_subjects
        else:
            labels = [speaker_from_filename(name) for name, _, _ in items]
    elif callable(speakers):
        labels = [str(speakers(name)) for name, _, _ in items]
    elif isinstance(speakers, Mapping):
        missing = [name for name, _, _ in items if name not in speakers]
        if missing:
            raise SpeakerMapError(f"no speaker given for clip(s) {missing[:5]}")
        labels = [str(speakers[name]) for name, _, _ in items]
    else:
        labels = [str(s) for s in speakers]
        if len(labels) != len(items):
            raise SpeakerMapError(f"{len(labels)} speaker labels for {len(items)} clips")
    return [(name, spk, src, path) for (name, src, path), spk in zip(items, labels, strict=True)]


def collect_clip_features(engine: Engine, paths_or_waves: Any, speakers: Any = None, *,
                          overrides: Overrides | None = None,
                          progress: Callable[[int, int], None] | None = None,
                          cancelled: Callable[[], bool] | None = None,
                          on_skip: Callable[[str, str], None] | None = None) -> list[ClipPoint]:
    """Encode + decode every clip and keep its style and recalled features.

    Args:
        engine: an :class:`~memorytalker.model.inference.Engine`.
        paths_or_waves: a folder of ``.wav`` files; a dataset split (``open_dataset(...)``,
            speakers = its subjects, vertices are not loaded); or a sequence of wav paths,
            ``Sequence``/``SequenceInfo`` items or (N,) float32 16 kHz waveforms.
        speakers: None (dataset subjects, else :func:`speaker_from_filename`), a callable
            ``name -> speaker``, a mapping ``{name: speaker}`` or a list aligned with the clips.
        overrides: decode overrides (default none: the predicted style, stage-2 memory).
        progress: called ``progress(done, total)`` after each clip (and once with 0 first).
        cancelled: polled before each clip; when it returns True,
            :class:`memorytalker.utils.progress.Cancelled` is raised.

        on_skip: called ``on_skip(name, message)`` for a clip that cannot be used (its audio
            is missing or broken); the clip is left out and the others are still collected.
            Default: a log warning.

    Returns:
        One :class:`ClipPoint` per usable clip, in input order. SpeakerMapError when no clip
        is usable.
    """
    items = _items_from(paths_or_waves, speakers)
    ov = Overrides() if overrides is None else overrides
    total = len(items)
    if progress is not None:
        progress(0, total)
    points: list[ClipPoint] = []
    for i, (name, spk, src, path) in enumerate(items):
        if cancelled is not None and cancelled():
            raise Cancelled(f"speaker map cancelled after {i} of {total} clips")
        try:
            wav = load_audio(src) if isinstance(src, Path) else src
            r = engine.decode(engine.encode(wav), ov)
        except MemoryTalkerError as err:     # one bad clip does not spoil the map
            (on_skip or (lambda n, m: log.warning("speaker map: skipped %s: %s", n, m)))(name, str(err))
            if progress is not None:
                progress(i + 1, total)
            continue
        points.append(ClipPoint(
            name=name, speaker=spk,
            style_features=np.array(r.style_features, dtype=np.float32),
            retrieved_mean=np.asarray(r.retrieved, dtype=np.float32).mean(axis=0),
            style_scale=float(r.predicted_style_scale), n_frames=int(r.n_frames), path=path))
        if progress is not None:
            progress(i + 1, total)
    if not points and items:
        raise SpeakerMapError(f"none of the {total} clips could be used (see the log)")
    log.info("speaker map: %d clips of %d speakers", len(points), len({p.speaker for p in points}))
    return points


# --------------------------------------------------------------------------------------------
# numpy analysis


def pca_2d(X: npt.ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Principal-component projection to 2-D (numpy SVD).

    Centres the rows, takes the SVD ``Xc = U S V^T`` and projects onto the first two right
    singular vectors. Sign convention (deterministic): each component is flipped so that its
    loading of largest absolute value is positive.

    Args:
        X: (N, D) features, N >= 1.

    Returns:
        ``(Y, ratio)``: Y (N, 2) float64 coordinates (a missing component, D < 2 or N < 3, is
        a zero column) and ratio (2,) the explained-variance ratio of the two components
        (``S_i^2 / sum S^2``; zeros when all rows are equal), in decreasing order.
    """
    A = np.asarray(X, dtype=np.float64)
    if A.ndim != 2 or A.shape[0] == 0 or A.shape[1] == 0:
        raise SpeakerMapError(f"pca_2d: expected a non-empty (N, D) array, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise SpeakerMapError("pca_2d: features contain NaN or inf")
    Xc = A - A.mean(axis=0, keepdims=True)
    Y = np.zeros((A.shape[0], 2))
    ratio = np.zeros(2)
    _, s, vt = np.linalg.svd(Xc, full_matrices=False)
    total = float(np.sum(s * s))
    if total <= 0.0:
        return Y, ratio
    k = min(2, vt.shape[0])
    comps = vt[:k].copy()
    for i in range(k):
        j = int(np.argmax(np.abs(comps[i])))
        if comps[i, j] < 0:
            comps[i] = -comps[i]
    Y[:, :k] = Xc @ comps.T
    ratio[:k] = (s[:k] ** 2) / total
    return Y, ratio


@dataclass(frozen=True)
class SpeakerMap:
    """2-D maps of the clips' style features and mean recalled features.

    ``points`` the clips; ``labels`` (N,) speaker per clip; ``names`` (N,);
    ``style_xy``/``retrieved_xy`` (N, 2) PCA coordinates; ``style_ratio``/``retrieved_ratio``
    (2,) explained-variance ratios; ``speakers`` the distinct speakers, sorted.
    """

    points: tuple[ClipPoint, ...]
    labels: tuple[str, ...]
    names: tuple[str, ...]
    style_xy: npt.NDArray[np.float64]
    retrieved_xy: npt.NDArray[np.float64]
    style_ratio: npt.NDArray[np.float64]
    retrieved_ratio: npt.NDArray[np.float64]

    @property
    def speakers(self) -> tuple[str, ...]:
        return tuple(sorted(set(self.labels)))

    def features(self, which: str = "style") -> npt.NDArray[np.float32]:
        """(N, n) style features or (N, c) mean recalled features."""
        if which == "style":
            return np.stack([p.style_features for p in self.points])
        if which == "retrieved":
            return np.stack([p.retrieved_mean for p in self.points])
        raise SpeakerMapError(f"which must be 'style' or 'retrieved', got {which!r}")

    def silhouette(self, labels: Sequence[Any] | None = None, *, which: str = "style",
                   projected: bool = False) -> float:
        """Silhouette of ``labels`` (default: the speakers) on the full features
        (``projected=False``) or on the 2-D map; NaN if undefined (see :func:`silhouette`)."""
        labels = self.labels if labels is None else labels
        X: npt.NDArray[np.floating[Any]]
        if projected:
            if which not in ("style", "retrieved"):
                raise SpeakerMapError(f"which must be 'style' or 'retrieved', got {which!r}")
            X = self.style_xy if which == "style" else self.retrieved_xy
        else:
            X = self.features(which)
        return silhouette(X, labels)

    def summary(self) -> dict[str, float]:
        """Scores for a report: silhouettes (full / 2-D) and explained variance, both spaces."""
        return {
            "n_clips": float(len(self.points)), "n_speakers": float(len(self.speakers)),
            "style_silhouette": self.silhouette(which="style"),
            "style_silhouette_2d": self.silhouette(which="style", projected=True),
            "retrieved_silhouette": self.silhouette(which="retrieved"),
            "retrieved_silhouette_2d": self.silhouette(which="retrieved", projected=True),
            "style_ratio_pc1": float(self.style_ratio[0]), "style_ratio_pc2": float(self.style_ratio[1]),
            "retrieved_ratio_pc1": float(self.retrieved_ratio[0]),
            "retrieved_ratio_pc2": float(self.retrieved_ratio[1]),
        }


def build_speaker_map(points: Sequence[ClipPoint]) -> SpeakerMap:
    """Project collected clips to the two 2-D maps (pure numpy, fast)."""
    pts = tuple(points)
    if not pts:
        raise SpeakerMapError("speaker map: no clips")
    style_xy, style_ratio = pca_2d(np.stack([p.style_features for p in pts]))
    ret_xy, ret_ratio = pca_2d(np.stack([p.retrieved_mean for p in pts]))
    for a in (style_xy, ret_xy, style_ratio, ret_ratio):
        a.setflags(write=False)
    return SpeakerMap(points=pts, labels=tuple(p.speaker for p in pts), names=tuple(p.name for p in pts),
                      style_xy=style_xy, retrieved_xy=ret_xy, style_ratio=style_ratio,
                      retrieved_ratio=ret_ratio)
