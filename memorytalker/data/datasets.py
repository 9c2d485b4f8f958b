"""Dataset loaders: the synthetic corpus, VOCASET (FaceFormer layout) and BIWI.

``open_dataset(root, split)`` scans a dataset folder, checks that every sequence has its audio,
its vertices (or ARKit weights) and its speaker's template, and returns a
:class:`TalkingFaceDataset` whose items are :class:`Sequence` objects. Opening reads only file
headers (npy headers, wav headers, ``templates.pkl``, ``metadata.json``); the vertex arrays of a
sequence are read when the item is accessed.

Kinds (``kind=``):

``synthetic``
    ``memorytalker data synth`` output (``metadata.json`` with ``"format": "memorytalker-synth"``).
    Vertices = ``templates.pkl[SPK] + FaceAsset.blend(arkit/<id>.npy)`` at the corpus fps (30).
    Splits come from ``metadata["speakers"][SPK]["split"]`` (every utterance the corpus holds for
    those speakers: the writer already restricts val/test speakers to sentences 21-40).
    ``phone_labels`` and ``style`` are filled. Lip/upper-face indices default to the asset's.
``vocaset``
    FaceFormer layout, ``vertices_npy/*.npy`` (frames, 3V) at ``source_fps`` (60) -> every 2nd
    frame -> 30 fps. Standard split: train 8 subjects x sentences 1-40, val 2 subjects x 21-40,
    test 2 subjects x 21-40 (:data:`VOCASET_SPLITS`).
``biwi``
    FaceFormer layout, 23,370 vertices, 25 fps (no frame dropping). Train F2 F3 F4 M3 M4 M5 x
    sentences 1-32, val the same subjects x 33-36, test x 37-40; ``test_unseen`` F1 F5 F6 F7 F8
    M1 M2 M6 x 37-40 (FaceFormer's "BIWI-Test-B": 8 unseen subjects x 4 sentences = 32 clips;
    the design notes name the subjects but not the sentences, 37-40 is our documented choice).

Bad input raises :class:`~memorytalker.errors.DatasetError` naming the file at fault, except
these documented skips, each logged as a warning: a wav without its vertex file (or a vertex
file without its wav) in the FaceFormer layouts, and a file whose name is not
``<subject>_<sentenceNN>``. A present but unreadable/truncated npy, a subject without a template
and a vertex count that differs from the template always raise.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import soundfile as sf

from memorytalker.data.faceformer import (
    NpyHeader,
    load_vertex_indices,
    parse_sequence_name,
    read_npy_header,
)
from memorytalker.errors import DatasetError
from memorytalker.media import face as face_mod
from memorytalker.media.audio import load_audio
from memorytalker.media.face import read_templates
from memorytalker.paths import default_face_asset
from memorytalker.phonetics.phones import frame_phone_labels
from memorytalker.utils.files import check_input_file, sha256_file

log = logging.getLogger(__name__)

KINDS: tuple[str, ...] = ("synthetic", "vocaset", "biwi")
SYNTH_FORMAT = "memorytalker-synth"

VOCASET_FPS = 30.0
VOCASET_SOURCE_FPS = 60.0
VOCASET_N_VERTICES = 5023
BIWI_FPS = 25.0
BIWI_N_VERTICES = 23370

VOCASET_TRAIN_SUBJECTS: tuple[str, ...] = (
    "FaceTalk_170728_03272_TA", "FaceTalk_170904_00128_TA", "FaceTalk_170725_00137_TA",
    "FaceTalk_170915_00223_TA", "FaceTalk_170811_03274_TA", "FaceTalk_170913_03279_TA",
    "FaceTalk_170904_03276_TA", "FaceTalk_170912_03278_TA",
)
VOCASET_VAL_SUBJECTS: tuple[str, ...] = ("FaceTalk_170811_03275_TA", "FaceTalk_170908_03277_TA")
VOCASET_TEST_SUBJECTS: tuple[str, ...] = ("FaceTalk_170809_00138_TA", "FaceTalk_170731_00024_TA")

#: split -> (subjects, sentence numbers)
VOCASET_SPLITS: Mapping[str, tuple[tuple[str, ...], range]] = MappingProxyType({
    "train": (VOCASET_TRAIN_SUBJECTS, range(1, 41)),
    "val": (VOCASET_VAL_SUBJECTS, range(21, 41)),
    "test": (VOCASET_TEST_SUBJECTS, range(21, 41)),
})

BIWI_TRAIN_SUBJECTS: tuple[str, ...] = ("F2", "F3", "F4", "M3", "M4", "M5")
BIWI_UNSEEN_SUBJECTS: tuple[str, ...] = ("F1", "F5", "F6", "F7", "F8", "M1", "M2", "M6")
BIWI_SPLITS: Mapping[str, tuple[tuple[str, ...], range]] = MappingProxyType({
    "train": (BIWI_TRAIN_SUBJECTS, range(1, 33)),
    "val": (BIWI_TRAIN_SUBJECTS, range(33, 37)),
    "test": (BIWI_TRAIN_SUBJECTS, range(37, 41)),
    "test_unseen": (BIWI_UNSEEN_SUBJECTS, range(37, 41)),
})

SPLITS_BY_KIND: Mapping[str, tuple[str, ...]] = MappingProxyType({
    "synthetic": ("train", "val", "test", "all"),
    "vocaset": ("train", "val", "test", "all"),
    "biwi": ("train", "val", "test", "test_unseen", "all"),
})

#: default tolerance (in mesh frames) between the wav duration x fps and the frame count
ALIGNMENT_TOLERANCE_FRAMES = 2.0


# --------------------------------------------------------------------------------------------
# items


@dataclass(frozen=True)
class SequenceInfo:
    """What is known about one sequence without loading its vertices.

    ``n_frames`` is the frame count at the dataset's ``fps`` (after frame dropping);
    ``audio_samples``/``audio_sr`` come from the wav header (``None`` if not checked).
    """

    id: str
    subject: str
    sentence: int
    wav_path: Path
    data_path: Path          # vertices_npy/<id>.npy or (synthetic) arkit/<id>.npy
    n_frames: int
    audio_samples: int | None = None
    audio_sr: int | None = None
    phones: tuple[tuple[str, float, float], ...] | None = None   # synthetic only
    text: str | None = None                                      # synthetic only

    @property
    def audio_seconds(self) -> float | None:
        """Duration of the wav in seconds, from its header."""
        if self.audio_samples is None or not self.audio_sr:
            return None
        return self.audio_samples / self.audio_sr


@dataclass(frozen=True, eq=False)
class Sequence:
    """One utterance: audio path, vertices (T, V, 3) float32 in metres at ``fps``, template.

    ``phone_labels`` (T,) int64 indexes :data:`memorytalker.phonetics.phones.PHONES` (synthetic
    corpus only, else ``None``); ``style`` holds the speaker's true style parameters (synthetic
    only). Audio is not kept in memory: :meth:`load_audio` reads it (16 kHz mono float32).
    """

    id: str
    subject: str
    sentence: int
    wav_path: Path
    vertices: np.ndarray
    template: np.ndarray
    fps: float
    phone_labels: np.ndarray | None = None
    style: Mapping[str, float] | None = None
    text: str | None = field(default=None)

    @property
    def n_frames(self) -> int:
        """T, the number of mesh frames."""
        return int(self.vertices.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.template.shape[0])

    @property
    def duration_s(self) -> float:
        """T / fps in seconds."""
        return self.n_frames / self.fps

    @property
    def offsets(self) -> np.ndarray:
        """(T, V, 3) float32 ``vertices - template``."""
        return self.vertices - self.template[None]

    def load_audio(self) -> np.ndarray:
        """(N,) float32 mono at 16 kHz via :func:`memorytalker.media.audio.load_audio` (AudioError)."""
        return load_audio(self.wav_path)


def _wav_header(path: Path) -> tuple[int, int]:
    """(frames, samplerate) of an audio file from its header; DatasetError naming the file."""
    try:
        info = sf.info(str(path))
    except Exception as exc:  # libsndfile raises several types
        raise DatasetError(f"cannot read audio file {path}: {exc}") from exc
    if info.frames <= 0 or info.samplerate <= 0:
        raise DatasetError(f"audio file {path} has no samples")
    return int(info.frames), int(info.samplerate)


def alignment_offset_frames(n_frames: int, audio_samples: int, audio_sr: int,
                            fps: float) -> float:
    """``audio_samples / audio_sr * fps - n_frames``: positive when the audio is longer."""
    return audio_samples / audio_sr * fps - n_frames


def check_alignment(seq: Sequence | SequenceInfo, fps: float | None = None, *,
                    tolerance_frames: float = ALIGNMENT_TOLERANCE_FRAMES,
                    strict: bool = False) -> float:
    """Compare the wav duration x fps with the sequence's frame count.

    ``seq`` is a :class:`Sequence` (fps taken from it) or a :class:`SequenceInfo` (pass
    ``fps``). Returns the offset in frames (audio minus mesh; positive = audio longer). If
    ``|offset| > tolerance_frames`` it logs a warning, or raises :class:`DatasetError` when
    ``strict``. Reads only the wav header.
    """
    if isinstance(seq, Sequence):
        fps = seq.fps
        samples, sr = _wav_header(seq.wav_path)
    else:
        if fps is None:
            raise ValueError("check_alignment(SequenceInfo) needs fps")
        if seq.audio_samples is not None and seq.audio_sr:
            samples, sr = seq.audio_samples, seq.audio_sr
        else:
            samples, sr = _wav_header(seq.wav_path)
    off = alignment_offset_frames(seq.n_frames, samples, sr, float(fps))
    if abs(off) > tolerance_frames:
        msg = (f"{seq.wav_path}: audio lasts {samples / sr:.3f} s = {samples / sr * fps:.1f} "
               f"frames at {fps:g} fps, but the mesh sequence {seq.id} has {seq.n_frames} "
               f"frames (off by {off:+.1f}, tolerance {tolerance_frames:g})")
        if strict:
            raise DatasetError(msg)
        log.warning(msg)
    return off


# --------------------------------------------------------------------------------------------
# the dataset


class TalkingFaceDataset:
    """An indexable collection of :class:`Sequence` (vertices read on item access).

    Attributes: ``kind``, ``root``, ``split``, ``fps``, ``source_fps``, ``frame_step``,
    ``templates`` {subject: (V,3)}, ``n_vertices``, ``lip_indices`` / ``upper_face_indices``
    ((K,) int64 or ``None``), ``triangles`` ((F,3) int32 or ``None``), ``metadata`` (the
    synthetic corpus's metadata.json or ``None``), ``infos`` (tuple of :class:`SequenceInfo`).
    Works as a ``torch.utils.data.Dataset`` (``len`` + ``[]``); a collate function is the
    consumer's business. ``skipped``: one line per listed clip left out (its audio is
    missing), also logged as a warning.
    """

    skipped: tuple[str, ...] = ()

    def __init__(self, *, kind: str, root: Path, split: str, fps: float, source_fps: float,
                 infos: Iterable[SequenceInfo], templates: Mapping[str, np.ndarray],
                 lip_indices: np.ndarray | None = None,
                 upper_face_indices: np.ndarray | None = None,
                 triangles: np.ndarray | None = None,
                 metadata: Mapping[str, Any] | None = None,
                 face_asset: Any = None) -> None:
        self.kind = kind
        self.root = Path(root)
        self.split = split
        self.fps = float(fps)
        self.source_fps = float(source_fps)
        self.frame_step = int(round(self.source_fps / self.fps))
        self.infos: tuple[SequenceInfo, ...] = tuple(infos)
        self.templates: Mapping[str, np.ndarray] = MappingProxyType(dict(templates))
        self.lip_indices = lip_indices
        self.upper_face_indices = upper_face_indices
        self.triangles = triangles
        self.metadata = metadata
        self._asset = face_asset
        self._index = {info.id: i for i, info in enumerate(self.infos)}
        subjects = sorted({info.subject for info in self.infos})
        self.subjects: tuple[str, ...] = tuple(subjects)
        self.item_subjects: tuple[str, ...] = tuple(info.subject for info in self.infos)
        first = self.templates[self.infos[0].subject] if self.infos else None
        self.n_vertices = int(first.shape[0]) if first is not None else 0

    # -- container protocol ------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.infos)

    def __iter__(self) -> Iterator[Sequence]:
        for i in range(len(self)):
            yield self[i]

    def __getitem__(self, i: int) -> Sequence:
        if not isinstance(i, (int, np.integer)):
            raise TypeError(f"dataset index must be an int, not {type(i).__name__}")
        n = len(self.infos)
        if not -n <= i < n:
            raise IndexError(f"index {i} out of range for {n} sequences")
        info = self.infos[int(i)]
        template = self.templates[info.subject]
        if self.kind == "synthetic":
            vertices = self._load_synthetic(info, template)
            phone_labels = self._phone_labels(info)
            style = self.style_of(int(i))
        else:
            vertices = self._load_faceformer(info, template)
            phone_labels, style = None, None
        return Sequence(id=info.id, subject=info.subject, sentence=info.sentence,
                        wav_path=info.wav_path, vertices=vertices, template=template.copy(),
                        fps=self.fps, phone_labels=phone_labels, style=style, text=info.text)

    def __repr__(self) -> str:
        return (f"TalkingFaceDataset(kind={self.kind!r}, split={self.split!r}, "
                f"root={str(self.root)!r}, sequences={len(self)}, subjects={len(self.subjects)}, "
                f"V={self.n_vertices}, fps={self.fps:g})")

    # -- lookups -----------------------------------------------------------------------------
    def info(self, i: int) -> SequenceInfo:
        """Metadata of item ``i`` without loading vertices."""
        return self.infos[i]

    def index_of(self, seq_id: str) -> int:
        """Position of the sequence called ``seq_id`` (KeyError if absent)."""
        return self._index[seq_id]

    def subject_of(self, i: int) -> str:
        return self.infos[i].subject

    def indices_by_subject(self) -> dict[str, list[int]]:
        """{subject: [item indices]} in dataset order."""
        out: dict[str, list[int]] = {s: [] for s in self.subjects}
        for i, info in enumerate(self.infos):
            out[info.subject].append(i)
        return out

    def speaker(self, subject: str) -> Mapping[str, Any] | None:
        """The synthetic corpus's speaker record (split, voice, identity, style) or ``None``."""
        if self.metadata is None:
            return None
        rec = self.metadata.get("speakers", {}).get(subject)
        return MappingProxyType(rec) if rec is not None else None

    def require_lip_indices(self) -> np.ndarray:
        """The lip vertex indices, or a DatasetError telling the user how to supply them."""
        if self.lip_indices is None:
            raise DatasetError(
                f"the {self.kind} dataset at {self.root} has no lip vertex indices; give its lip "
                "indices (a .npy/.txt of vertex indices, or FLAME_masks.pkl for VOCASET, whose "
                "'lips' region is used; eval --lip-indices, the run config's data.lip_indices)")
        return self.lip_indices

    def require_upper_face_indices(self) -> np.ndarray:
        """The upper-face vertex indices (FDD), or a DatasetError explaining how to supply them."""
        if self.upper_face_indices is None:
            raise DatasetError(
                f"the {self.kind} dataset at {self.root} has no upper-face vertex indices; "
                "give its upper-face indices (a .npy/.txt of vertex indices, or FLAME_masks.pkl "
                "for VOCASET, whose 'forehead' + 'eye_region' regions are used)")
        return self.upper_face_indices

    def alignment_report(self, tolerance_frames: float = ALIGNMENT_TOLERANCE_FRAMES
                         ) -> list[tuple[str, float]]:
        """``[(id, offset_frames)]`` of sequences whose wav duration x fps differs from the
        frame count by more than ``tolerance_frames`` (from headers read at open)."""
        out = []
        for info in self.infos:
            if info.audio_samples is None or not info.audio_sr:
                continue
            off = alignment_offset_frames(info.n_frames, info.audio_samples, info.audio_sr,
                                          self.fps)
            if abs(off) > tolerance_frames:
                out.append((info.id, off))
        return out

    # -- loading -----------------------------------------------------------------------------
    def _load_faceformer(self, info: SequenceInfo, template: np.ndarray) -> np.ndarray:
        path = info.data_path
        try:
            raw = np.load(path, allow_pickle=False)
        except Exception as exc:
            raise DatasetError(f"cannot read vertex file {path}: {exc}") from exc
        v = template.shape[0]
        if raw.ndim == 3 and raw.shape[1:] == (v, 3):
            raw = raw.reshape(raw.shape[0], 3 * v)
        if raw.ndim != 2 or raw.shape[1] != 3 * v:
            raise DatasetError(f"{path} has shape {raw.shape}; expected (frames, {3 * v}) for "
                               f"subject {info.subject}'s {v}-vertex template")
        verts = np.ascontiguousarray(raw[:: self.frame_step], dtype=np.float32)
        verts = verts.reshape(verts.shape[0], v, 3)
        if verts.shape[0] != info.n_frames:  # file changed since open
            raise DatasetError(f"{path} changed on disk: {verts.shape[0]} frames, "
                               f"{info.n_frames} when the dataset was opened")
        if not np.all(np.isfinite(verts)):
            raise DatasetError(f"{path} contains NaN/inf vertex coordinates")
        return verts

    @property
    def motion_basis(self) -> np.ndarray | None:
        """(K, V, 3) float32 basis of every ground-truth motion (synthetic: the face asset's
        blendshapes, so ``vertices = template + motion_coefficients(i) @ basis``), or None."""
        if self.kind != "synthetic" or self._asset is None:
            return None
        return self._asset.blendshapes

    @property
    def lip_gap_pairs(self) -> np.ndarray | None:
        """(P, 2) (upper, lower) lip vertex pairs of the face's lip gap (synthetic), or None."""
        if self.kind != "synthetic" or self._asset is None:
            return None
        return self._asset.lip_gap_pairs

    def motion_coefficients(self, i: int) -> np.ndarray:
        """(T, K) float32 coefficients of item ``i`` in :attr:`motion_basis` (the clamped ARKit
        weights), read without building vertices; DatasetError if the dataset has no basis."""
        if self.motion_basis is None:
            raise DatasetError(f"the {self.kind} dataset at {self.root} has no motion basis")
        info = self.infos[int(i)]
        return self._asset.clamp_weights(self._read_weights(info))

    def phone_labels(self, i: int) -> np.ndarray | None:
        """(T,) int64 phone index per frame of item ``i`` (synthetic corpus), else None."""
        return self._phone_labels(self.infos[int(i)])

    def style_of(self, i: int) -> Mapping[str, float] | None:
        """The true style parameters of item ``i``'s speaker (synthetic corpus), else None."""
        if self.kind != "synthetic" or not self.metadata:
            return None
        style = self.metadata["speakers"][self.infos[int(i)].subject].get("style")
        return MappingProxyType(dict(style)) if isinstance(style, Mapping) else None

    def _read_weights(self, info: SequenceInfo) -> np.ndarray:
        path = info.data_path
        try:
            weights = np.load(path, allow_pickle=False)
        except Exception as exc:
            raise DatasetError(f"cannot read ARKit weight file {path}: {exc}") from exc
        n_shapes = len(self._asset.blendshape_names)
        if weights.shape != (info.n_frames, n_shapes):
            raise DatasetError(f"{path} has shape {weights.shape}; expected "
                               f"({info.n_frames}, {n_shapes}) (metadata n_frames x blendshapes)")
        weights = np.asarray(weights, dtype=np.float32)
        if not np.all(np.isfinite(weights)):
            raise DatasetError(f"{path} contains NaN/inf weights")
        return weights

    def _load_synthetic(self, info: SequenceInfo, template: np.ndarray) -> np.ndarray:
        verts = self._asset.blend(self._read_weights(info), template)
        return np.ascontiguousarray(verts, dtype=np.float32)

    def _phone_labels(self, info: SequenceInfo) -> np.ndarray | None:
        if info.phones is None:
            return None

        labels = frame_phone_labels([list(p) for p in info.phones], info.n_frames, fps=self.fps)
        return np.asarray(labels, dtype=np.int64)


# --------------------------------------------------------------------------------------------
# opening


def _check_split(kind: str, split: str) -> None:
    valid = SPLITS_BY_KIND[kind]
    if split not in valid:
        raise DatasetError(f"unknown split {split!r} for a {kind} dataset; "
                           f"choose one of {', '.join(valid)}")


def _detect_kind(root: Path) -> str:
    meta = root / "metadata.json"
    if meta.is_file():
        try:
            fmt = json.loads(meta.read_text(encoding="utf-8")).get("format")
        except (OSError, ValueError, AttributeError) as exc:
            raise DatasetError(f"cannot read {meta}: {exc}") from exc
        if fmt == SYNTH_FORMAT:
            return "synthetic"
    have = {name: (root / name).exists() for name in ("vertices_npy", "wav", "templates.pkl")}
    if not all(have.values()):
        missing = [n for n, ok in have.items() if not ok]
        raise DatasetError(
            f"cannot tell what dataset {root} is: no metadata.json with format "
            f"{SYNTH_FORMAT!r} (synthetic corpus), and the FaceFormer layout (VOCASET/BIWI) "
            f"needs vertices_npy/, wav/ and templates.pkl; missing: {', '.join(missing)}")
    templates = read_templates(root / "templates.pkl")
    counts = sorted({int(t.shape[0]) for t in templates.values()})
    names = sorted(templates)
    if counts == [BIWI_N_VERTICES]:
        return "biwi"
    if counts == [VOCASET_N_VERTICES] or all(n.startswith("FaceTalk_") for n in names):
        return "vocaset"
    if all(n in BIWI_TRAIN_SUBJECTS + BIWI_UNSEEN_SUBJECTS for n in names):
        return "biwi"
    raise DatasetError(
        f"cannot tell whether {root} is VOCASET or BIWI: templates.pkl has vertex count(s) "
        f"{counts} (VOCASET/FLAME {VOCASET_N_VERTICES}, BIWI {BIWI_N_VERTICES}) and subjects "
        f"{names[:4]}{'...' if len(names) > 4 else ''}; give the dataset kind, vocaset or biwi "
        "(and its subjects, for non-standard subject names)")


def _select(split: str, split_table: Mapping[str, tuple[tuple[str, ...], range]] | None,
            subjects: Iterable[str] | None, sentences: Iterable[int] | None
            ) -> tuple[frozenset[str] | None, frozenset[int] | None]:
    """(allowed subjects or None = any, allowed sentences or None = any)."""
    subj: frozenset[str] | None = None
    sent: frozenset[int] | None = None
    if split != "all" and split_table is not None:
        s, r = split_table[split]
        subj, sent = frozenset(s), frozenset(r)
    if subjects is not None:
        subj = frozenset([subjects] if isinstance(subjects, str) else subjects)
    if sentences is not None:
        sent = frozenset(int(x) for x in sentences)
    return subj, sent


def _resolve_indices(lip_indices: Any, upper_face_indices: Any, n_vertices: int
                     ) -> tuple[np.ndarray | None, np.ndarray | None]:
    lips = load_vertex_indices(lip_indices, "lips", n_vertices)
    upper_spec = upper_face_indices
    # one FLAME_masks.pkl serves both sets
    if upper_spec is None and isinstance(lip_indices, (str, Path)) \
            and Path(lip_indices).suffix.lower() == ".pkl":
        upper_spec = lip_indices
    upper = load_vertex_indices(upper_spec, "upper_face", n_vertices)
    return lips, upper


def _warn_list(what: str, items: list[str]) -> None:
    if not items:
        return
    shown = ", ".join(items[:5]) + (f" and {len(items) - 5} more" if len(items) > 5 else "")
    log.warning("%s (%d skipped): %s", what, len(items), shown)


def _open_faceformer(root: Path, split: str, kind: str, *, lip_indices: Any,
                     upper_face_indices: Any, source_fps: float | None,
                     subjects: Iterable[str] | None, sentences: Iterable[int] | None,
                     check_audio: bool) -> TalkingFaceDataset:
    fps = VOCASET_FPS if kind == "vocaset" else BIWI_FPS
    src = float(source_fps) if source_fps is not None else (
        VOCASET_SOURCE_FPS if kind == "vocaset" else BIWI_FPS)
    ratio = src / fps
    if src <= 0 or ratio < 1 - 1e-6 or abs(ratio - round(ratio)) > 1e-6:
        raise DatasetError(f"source_fps={src:g} is not a whole multiple of the {kind} "
                           f"target rate {fps:g} fps")
    step = int(round(ratio))
    vdir, wdir, tpath = root / "vertices_npy", root / "wav", root / "templates.pkl"
    for p in (vdir, wdir):
        if not p.is_dir():
            raise DatasetError(f"{kind} dataset {root} has no folder {p.name}/ ({p})")
    templates = read_templates(tpath)
    table = VOCASET_SPLITS if kind == "vocaset" else BIWI_SPLITS
    allow_subj, allow_sent = _select(split, table, subjects, sentences)

    npys = {p.stem: p for p in vdir.iterdir() if p.suffix.lower() == ".npy"}
    wavs = {p.stem: p for p in wdir.iterdir() if p.suffix.lower() == ".wav"}
    unparsable: list[str] = []
    selected: dict[str, tuple[str, int]] = {}
    for stem in sorted(set(npys) | set(wavs)):
        try:
            subject, sentence = parse_sequence_name(stem)
        except ValueError:
            unparsable.append(str(npys.get(stem) or wavs.get(stem)))
            continue
        if allow_subj is not None and subject not in allow_subj:
            continue
        if allow_sent is not None and sentence not in allow_sent:
            continue
        selected[stem] = (subject, sentence)
    _warn_list("files not named <subject>_<sentenceNN>", unparsable)
    orphan_wavs = [str(wavs[s]) for s in selected if s not in npys]
    orphan_npys = [str(npys[s]) for s in selected if s not in wavs]
    _warn_list(f"audio without a vertex file in {vdir}", orphan_wavs)
    _warn_list(f"vertex files without audio in {wdir}", orphan_npys)

    infos: list[SequenceInfo] = []
    for stem, (subject, sentence) in selected.items():
        if stem not in npys or stem not in wavs:
            continue
        npy = npys[stem]
        if subject not in templates:
            raise DatasetError(f"subject {subject!r} of {npy} has no template in {tpath} "
                               f"(templates for: {', '.join(sorted(templates)[:6])}...)")
        v = templates[subject].shape[0]
        hdr: NpyHeader = read_npy_header(npy)
        shape = hdr.shape
        ok = (len(shape) == 2 and shape[1] == 3 * v) or (len(shape) == 3 and shape[1:] == (v, 3))
        if not ok:
            got_v = (f"{shape[1] / 3:g} vertices" if len(shape) == 2 else
                     f"{shape[1]} vertices" if len(shape) == 3 else "?")
            raise DatasetError(f"{npy} has shape {shape} ({got_v}) but subject {subject}'s "
                               f"template in {tpath} has {v} vertices: expected "
                               f"(frames, {3 * v})")
        if not np.issubdtype(hdr.dtype, np.number):
            raise DatasetError(f"{npy} has dtype {hdr.dtype}; expected float vertices")
        if shape[0] == 0:
            raise DatasetError(f"{npy} has no frames")
        n_frames = math.ceil(shape[0] / step)
        samples = sr = None
        if check_audio:
            samples, sr = _wav_header(wavs[stem])
        infos.append(SequenceInfo(id=stem, subject=subject, sentence=sentence,
                                  wav_path=wavs[stem], data_path=npy, n_frames=n_frames,
                                  audio_samples=samples, audio_sr=sr))
    if not infos:
        expect = ""
        if allow_subj is not None:
            expect = f" (subjects {sorted(allow_subj)[:4]}{'...' if len(allow_subj) > 4 else ''}"
            if allow_sent is not None:
                expect += f", sentences {min(allow_sent)}-{max(allow_sent)}"
            expect += ")"
        raise DatasetError(f"no {kind} sequences for split {split!r} in {root}{expect}; "
                           f"found {len(npys)} vertex files and {len(wavs)} wavs")
    if allow_subj is not None and split != "all":
        absent = sorted(allow_subj - {i.subject for i in infos})
        if absent:
            log.warning("%s split %r: no sequences for subject(s) %s in %s", kind, split,
                        ", ".join(absent), root)
    n_vertices = templates[infos[0].subject].shape[0]
    other_v = {i.subject for i in infos if templates[i.subject].shape[0] != n_vertices}
    if other_v:
        raise DatasetError(f"templates in {tpath} differ in vertex count: "
                           f"{infos[0].subject} has {n_vertices}, {sorted(other_v)[0]} has "
                           f"{templates[sorted(other_v)[0]].shape[0]}")
    lips, upper = _resolve_indices(lip_indices, upper_face_indices, n_vertices)
    ds = TalkingFaceDataset(kind=kind, root=root, split=split, fps=fps, source_fps=src,
                            infos=infos, templates={s: templates[s] for s in
                                                    {i.subject for i in infos}},
                            lip_indices=lips, upper_face_indices=upper)
    ds.skipped = tuple(f"{Path(p).name}: no vertex file" for p in orphan_wavs) + tuple(
        f"{Path(p).name}: audio missing" for p in orphan_npys)
    _warn_alignment(ds)
    return ds


def _warn_alignment(ds: TalkingFaceDataset) -> None:
    bad = ds.alignment_report()
    if bad:
        shown = ", ".join(f"{i} ({o:+.1f})" for i, o in bad[:5])
        log.warning("%d of %d sequences in %s differ from their wav duration by more than %g "
                    "frames (audio minus mesh): %s%s", len(bad), len(ds), ds.root,
                    ALIGNMENT_TOLERANCE_FRAMES, shown, " ..." if len(bad) > 5 else "")


def _open_synthetic(root: Path, split: str, *, lip_indices: Any, upper_face_indices: Any,
                    source_fps: float | None, subjects: Iterable[str] | None,
                    sentences: Iterable[int] | None, check_audio: bool,
                    face_asset: Any) -> TalkingFaceDataset:
    meta_path = check_input_file(root / "metadata.json", DatasetError, "metadata")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DatasetError(f"cannot read {meta_path}: {exc}") from exc
    if not isinstance(meta, dict) or meta.get("format") != SYNTH_FORMAT:
        raise DatasetError(f"{meta_path} is not a {SYNTH_FORMAT!r} metadata file")
    for key in ("fps", "speakers", "utterances"):
        if key not in meta:
            raise DatasetError(f"{meta_path} has no field {key!r}")
    fps = meta["fps"]
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise DatasetError(f"{meta_path}: 'fps' = {json.dumps(fps)}: expected a frame rate, a "
                           "number > 0 (the synthetic corpus: 30)")
    fps = float(fps)
    if not isinstance(meta["utterances"], list):
        raise DatasetError(f"{meta_path}: 'utterances' is a {type(meta['utterances']).__name__}, "
                           "expected a list")
    if source_fps is not None and abs(float(source_fps) - fps) > 1e-6:
        raise DatasetError(f"source_fps={source_fps:g} given, but the synthetic corpus "
                           f"{root} is at {fps:g} fps ({meta_path} 'fps')")
    speakers = meta["speakers"]
    if not isinstance(speakers, dict):
        raise DatasetError(f"{meta_path} field 'speakers' is not a mapping")

    # face asset + hash check

    asset_path: Path | None
    if face_asset is None or isinstance(face_asset, (str, Path)):
        asset_path = Path(face_asset) if face_asset is not None else default_face_asset()
        asset = face_mod.load_face_asset(asset_path)
    else:
        asset = face_asset
        asset_path = getattr(asset, "path", None)
    want = meta.get("face_asset_sha256")
    have = getattr(asset, "sha256", None) or None
    if have is None and asset_path is not None and Path(asset_path).is_file():
        have = sha256_file(Path(asset_path))
    if want is None:
        log.warning("%s has no face_asset_sha256; cannot check that the face asset matches",
                    meta_path)
    elif have is None:
        log.warning("cannot compute the face asset's sha256; not checking it against %s",
                    meta_path)
    elif want != have:
        raise DatasetError(f"{meta_path} was made with a face asset of sha256 {want[:12]}..., "
                           f"but the face asset {asset_path or ''} has sha256 {have[:12]}...: "
                           "regenerate the corpus or use the matching assets/face/head.npz")
    names = meta.get("blendshape_names")
    if names is not None and list(names) != list(asset.blendshape_names):
        raise DatasetError(f"{meta_path} blendshape_names differ from the face asset's "
                           "(order or names): the ARKit weights would be misapplied")

    tpath = root / "templates.pkl"
    templates = read_templates(tpath)
    n_vertices = int(asset.neutral.shape[0])

    allow_subj: frozenset[str] | None = None
    if split != "all":
        allow_subj = frozenset(s for s, rec in speakers.items()
                               if isinstance(rec, dict) and rec.get("split") == split)
    _, allow_sent = _select("all", None, None, sentences)
    if subjects is not None:
        allow_subj = frozenset([subjects] if isinstance(subjects, str) else subjects)

    infos: list[SequenceInfo] = []
    missing_audio: list[str] = []
    for k, utt in enumerate(meta["utterances"]):
        try:
            uid, spk, sentence = str(utt["id"]), str(utt["speaker"]), int(utt["sentence"])
            n_frames = int(utt["n_frames"])
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetError(f"{meta_path} utterance #{k} lacks id/speaker/sentence/n_frames "
                               f"({exc})") from exc
        if allow_subj is not None and spk not in allow_subj:
            continue
        if allow_sent is not None and sentence not in allow_sent:
            continue
        if spk not in speakers:
            raise DatasetError(f"utterance {uid} in {meta_path} names speaker {spk!r}, "
                               "who is not in 'speakers'")
        if spk not in templates:
            raise DatasetError(f"speaker {spk!r} of {uid} has no template in {tpath}")
        if templates[spk].shape[0] != n_vertices:
            raise DatasetError(f"template of {spk!r} in {tpath} has {templates[spk].shape[0]} "
                               f"vertices, the face asset has {n_vertices}")
        wav = root / "wav" / f"{uid}.wav"
        arkit = root / "arkit" / f"{uid}.npy"
        if not wav.is_file():     # one lost clip does not make the corpus unusable
            missing_audio.append(str(wav))
            continue
        if not arkit.is_file():
            raise DatasetError(f"ARKit weights of {uid} listed in {meta_path} are missing: "
                               f"{arkit}")
        hdr = read_npy_header(arkit)
        if hdr.shape != (n_frames, len(asset.blendshape_names)):
            raise DatasetError(f"{arkit} has shape {hdr.shape}; metadata says {n_frames} frames "
                               f"x {len(asset.blendshape_names)} blendshapes")
        samples = sr = None
        if check_audio:
            samples, sr = _wav_header(wav)
        phones = utt.get("phones")
        phones_t = None
        if phones is not None:
            try:
                phones_t = tuple((str(p), float(s), float(e)) for p, s, e in phones)
            except (TypeError, ValueError) as exc:
                raise DatasetError(f"phones of {uid} in {meta_path} are not "
                                   f"[phone, start_s, end_s] triples ({exc})") from exc
        infos.append(SequenceInfo(id=uid, subject=spk, sentence=sentence, wav_path=wav,
                                  data_path=arkit, n_frames=n_frames, audio_samples=samples,
                                  audio_sr=sr, phones=phones_t, text=utt.get("text")))
    _warn_list(f"utterances of {meta_path} whose audio is missing", missing_audio)
    if not infos:
        raise DatasetError(f"no utterances for split {split!r} in {meta_path}"
                           + (f" (speakers {sorted(allow_subj)})" if allow_subj is not None else ""))
    lips = load_vertex_indices(lip_indices, "lips", n_vertices)
    upper = load_vertex_indices(upper_face_indices, "upper_face", n_vertices)
    if lips is None:
        lips = np.asarray(asset.lip_indices, dtype=np.int64)
    if upper is None:
        upper = np.asarray(asset.upper_face_indices, dtype=np.int64)
    ds = TalkingFaceDataset(kind="synthetic", root=root, split=split, fps=fps, source_fps=fps,
                            infos=infos, templates={s: templates[s] for s in
                                                    {i.subject for i in infos}},
                            lip_indices=lips, upper_face_indices=upper,
                            triangles=np.asarray(asset.triangles), metadata=meta,
                            face_asset=asset)
    ds.skipped = tuple(f"{Path(w).name}: audio missing" for w in missing_audio)
    _warn_alignment(ds)
    return ds


def open_dataset(root: str | Path, split: str, kind: str = "auto", *,
                 lip_indices: Any = None, upper_face_indices: Any = None,
                 source_fps: float | None = None, subjects: Iterable[str] | None = None,
                 sentences: Iterable[int] | None = None, check_audio: bool = True,
                 face_asset: Any = None) -> TalkingFaceDataset:
    """Open a dataset folder and select one split.

    Args:
        root: dataset folder.
        split: ``"train"``, ``"val"``, ``"test"``, ``"all"`` (+ ``"test_unseen"`` for BIWI).
        kind: ``"auto"`` (detect), ``"synthetic"``, ``"vocaset"`` or ``"biwi"``. Detection:
            ``metadata.json`` with ``"format": "memorytalker-synth"`` -> synthetic; else
            ``vertices_npy/`` + ``wav/`` + ``templates.pkl`` -> BIWI if the templates have
            23,370 vertices (or BIWI subject names), VOCASET if 5,023 (or FaceTalk_ names),
            otherwise a DatasetError asking for ``kind=``.
        lip_indices / upper_face_indices: vertex index sets for LVE/L_lip and FDD: an array,
            a ``.npy``/``.txt`` file of indices, or ``FLAME_masks.pkl`` (lips = ``'lips'``,
            upper face = ``'forehead'`` + ``'eye_region'``; a pkl given as ``lip_indices`` also
            supplies the upper face). Synthetic: default to the face asset's; VOCASET/BIWI:
            ``None`` unless given (metrics then call ``require_lip_indices()``).
        source_fps: frame rate of the vertex files (VOCASET 60 -> every 2nd frame kept ->
            30 fps; BIWI 25). Must be a whole multiple of the target fps.
        subjects / sentences: replace the split's subject list / sentence numbers.
        check_audio: read every wav header at open (unreadable audio -> DatasetError; wav
            duration vs frame count off by more than 2 frames -> a warning).
        face_asset: synthetic only: a FaceAsset or the path of head.npz (default bundled).

    Returns: a :class:`TalkingFaceDataset`. Raises :class:`DatasetError`.
    """
    root = Path(root).expanduser()
    if not root.is_dir():
        raise DatasetError(f"dataset folder not found: {root}")
    if kind == "auto":
        kind = _detect_kind(root)
        log.info("detected a %s dataset in %s", kind, root)
    if kind not in KINDS:
        raise DatasetError(f"unknown dataset kind {kind!r}; choose auto, {', '.join(KINDS)}")
    _check_split(kind, split)
    if kind == "synthetic":
        return _open_synthetic(root, split, lip_indices=lip_indices,
                               upper_face_indices=upper_face_indices, source_fps=source_fps,
                               subjects=subjects, sentences=sentences, check_audio=check_audio,
                               face_asset=face_asset)
    return _open_faceformer(root, split, kind, lip_indices=lip_indices,
                            upper_face_indices=upper_face_indices, source_fps=source_fps,
                            subjects=subjects, sentences=sentences, check_audio=check_audio)
