"""Memory-slot inspector, Qt-free: what does memory slot ``k`` mean?

Everything here reads an :class:`~memorytalker.model.inference.InferenceResult` (and, for the
"slot alone" mesh, the engine's own network modules); the GUI only draws the answers.

Terms (shapes per clip; ``T`` mesh frames, ``n`` slots, ``c`` channels, ``V`` vertices):

* activation of slot ``k``: the key address ``K[:, k]`` (T,), how strongly each frame reads
  that slot (the key address rows sum to 1);
* top frames: the frames whose arg-max slot is ``k``; top segments: their contiguous runs as
  half-open ``[start, end)`` frame ranges (seconds: ``start / fps`` .. ``end / fps``);
* phones of a slot: the phones under its top frames (from a synthetic-corpus
  ``Sequence.phone_labels`` or an utterance's ``[(phone, start_s, end_s)]``, or, for any
  clip, the phones the bundled phone recogniser hears in it:
  :func:`memorytalker.model.recogniser.recognised_phones`);
* style weight: ``w_s[k]`` as predicted from the clip's audio and as used (after overrides);
* slot-alone mesh: what the decoder makes when every frame reads slot ``k`` only, see
  :func:`slot_alone_mesh`;
* lip-gap effect of a slot (mm, signed: + opens, - closes): the slot-alone mesh's lip gap
  minus the neutral face's, and the part of it that the memory row adds (the same decode
  with ``w_s[k] = 0`` as baseline); every slot's, with the face regions it moves, in
  :func:`slot_effects`, ranked by :func:`rank_slots` ("which slot closes the lips?"); in
  the clip itself, :func:`clip_lip_effect`: the lip gap at the slot's top frames with its
  weight as used and with ``w_s[k] = 0``.

Slot labels come from :attr:`Engine.slot_labels`: with the default ``"phone"`` content head
slot ``k`` stands for phone ``PHONES[k]``; with a motion-trained head the labels are the
phones that most activate the slot (stored in the checkpoint config); a release model's slots
have no phone meaning and are labelled by index ("slot 3").

A slot out of range raises :class:`SlotError` (a ``ValueError`` and a ``MemoryTalkerError``).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from memorytalker.data.alignment import alignment_beside, read_alignment
from memorytalker.data.datasets import open_dataset
from memorytalker.errors import MemoryTalkerError, SlotError
from memorytalker.media.face import bundled_face_for, face_regions
from memorytalker.model.inference import ClipFeatures, Engine, InferenceResult, Overrides
from memorytalker.model.vertex_track import vertex_frames
from memorytalker.phonetics.phones import PHONES, frame_phone_labels

if TYPE_CHECKING:  # pragma: no cover
    import torch

log = logging.getLogger(__name__)

__all__ = [
    "SlotError",
    "SlotMotion",
    "SlotSummary",
    "frame_key_address",
    "top_slots",
    "slot_activation",
    "top_slot_frames",
    "segments_from_mask",
    "top_slot_segments",
    "phones_for_slot",
    "phones_for_audio",
    "region_motion",
    "motion_arrows",
    "slot_style_weights",
    "slot_alone_mesh",
    "SlotEffect",
    "slot_effects",
    "rank_slots",
    "RANKINGS",
    "ClipLipEffect",
    "clip_lip_effect",
    "slot_summary",
]


def _ro(a: npt.ArrayLike) -> npt.NDArray[np.float32]:
    arr = np.array(a, dtype=np.float32, copy=True)
    arr.setflags(write=False)
    return arr


def _check_slot(slot: int, n_slots: int) -> int:
    if isinstance(slot, bool) or not isinstance(slot, (int, np.integer)):
        raise SlotError(f"slot must be an integer index, got {slot!r}")
    if not 0 <= int(slot) < n_slots:
        raise SlotError(f"slot {slot} out of range: the model has slots 0..{n_slots - 1}")
    return int(slot)


# --------------------------------------------------------------------------------------------
# activations


def frame_key_address(result: InferenceResult) -> npt.NDArray[np.float32]:
    """The key address per *mesh* frame, (T, n) float32.

    Normally ``result.key_address`` itself. When the content stream is ``k`` times denser
    than the mesh (``frames_per_content = k``, BIWI), rows ``k*t .. k*t+k-1`` are averaged so
    frame ``t`` gets one distribution.
    """
    key = np.asarray(result.key_address, dtype=np.float32)
    t = int(result.n_frames)
    rows = key.shape[0]
    if rows == t or t <= 0:
        return key
    if rows % t == 0:
        return np.asarray(key.reshape(t, rows // t, key.shape[1]).mean(axis=1), dtype=np.float32)
    raise SlotError(f"key address has {rows} rows, which does not divide into {t} mesh frames")


def top_slots(result: InferenceResult) -> npt.NDArray[np.int64]:
    """(T,) int64 arg-max slot of the key address at every mesh frame (first on ties)."""
    return np.asarray(np.argmax(frame_key_address(result), axis=1), dtype=np.int64)


def slot_activation(result: InferenceResult, slot: int) -> npt.NDArray[np.float32]:
    """(T,) float32 key address of ``slot`` over mesh frames (in [0, 1]; read-only)."""
    key = frame_key_address(result)
    slot = _check_slot(slot, key.shape[1])
    return _ro(key[:, slot])


def top_slot_frames(result: InferenceResult, slot: int) -> npt.NDArray[np.int64]:
    """(F,) int64 sorted frame indices whose arg-max slot is ``slot`` (F may be 0)."""
    key = frame_key_address(result)
    slot = _check_slot(slot, key.shape[1])
    return np.flatnonzero(np.argmax(key, axis=1) == slot).astype(np.int64)


def segments_from_mask(mask: Iterable[bool]) -> list[tuple[int, int]]:
    """Contiguous runs of True as half-open ``(start, end)`` index pairs.

    >>> segments_from_mask([0, 1, 1, 0, 1])
    [(1, 3), (4, 5)]
    """
    m = np.asarray(list(mask) if not isinstance(mask, np.ndarray) else mask, dtype=bool).reshape(-1)
    if m.size == 0:
        return []
    d = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    return [(int(s), int(e)) for s, e in zip(starts, ends, strict=True)]


def top_slot_segments(result: InferenceResult, slot: int) -> list[tuple[int, int]]:
    """Runs of frames where ``slot`` is the arg-max slot: ``[(start_frame, end_frame)]``,
    half-open (``end_frame`` is the first frame after the run), in time order."""
    key = frame_key_address(result)
    slot = _check_slot(slot, key.shape[1])
    return segments_from_mask(np.argmax(key, axis=1) == slot)


# --------------------------------------------------------------------------------------------
# phones


def _frame_phones(phones: Any, n_frames: int, fps: float) -> npt.NDArray[np.int64]:
    """(T,) int64 phone index per frame from intervals or per-frame labels."""
    if isinstance(phones, np.ndarray) and phones.ndim == 1 and np.issubdtype(phones.dtype, np.integer):
        labels = phones.astype(np.int64)
        if labels.size < n_frames:  # shorter label track: the tail is unknown -> silence
            labels = np.concatenate([labels, np.zeros(n_frames - labels.size, dtype=np.int64)])
        return labels[:n_frames]
    return frame_phone_labels([(p, float(s), float(e)) for p, s, e in phones], n_frames, fps)


def phones_for_slot(result: InferenceResult, slot: int, phones: Any = None) -> dict[str, int]:
    """Phone -> number of top frames of ``slot`` labelled with that phone.

    Args:
        result: an InferenceResult (its ``key_address`` and ``fps``).
        slot: slot index.
        phones: ``[(phone, start_s, end_s)]`` in inventory phones (a synthesized
            ``Utterance.phones``, ``SequenceInfo.phones``) or a (T,) int array of phone
            indices per frame (``Sequence.phone_labels``); ``None`` -> ``{}``. Frames past
            the end of a label track count as ``"sil"``.

    Returns:
        ``{phone: count}`` ordered by count (descending), then phone inventory order; the
        counts sum to ``len(top_slot_frames(result, slot))``.
    """
    frames = top_slot_frames(result, slot)
    if phones is None:
        return {}
    labels = _frame_phones(phones, int(result.n_frames), float(result.fps))
    counts = np.bincount(labels[frames], minlength=len(PHONES)) if frames.size else np.zeros(len(PHONES), int)
    order = sorted((i for i in range(counts.size) if counts[i] > 0), key=lambda i: (-counts[i], i))
    return {(PHONES[i] if i < len(PHONES) else f"#{i}"): int(counts[i]) for i in order}


def phones_for_audio(path: str | os.PathLike[str] | None) -> list[tuple[str, float, float]] | None:
    """Phone timings ``[(phone, start_s, end_s)]`` of a clip, else None.

    From an alignment file beside the clip (:func:`memorytalker.data.alignment.alignment_beside`), or,
    for a clip ``DIR/wav/<id>.wav`` of a corpus written by ``memorytalker data synth``, from
    the corpus (read by :func:`memorytalker.data.datasets.open_dataset`); any other clip, or
    a file that cannot be read, gives None (logged).
    """
    if path is None:
        return None
    p = Path(path)
    sidecar = alignment_beside(p)
    if sidecar is not None:
        try:
            return read_alignment(sidecar, require_phone=False)
        except MemoryTalkerError as err:
            log.warning("%s", err)
            return None
    root = p.parent.parent
    if p.parent.name != "wav" or not (root / "metadata.json").is_file():
        return None
    try:
        ds = open_dataset(root, "all", kind="synthetic", check_audio=False)
    except MemoryTalkerError as err:
        log.debug("no phones for %s: %s", p, err)
        return None
    for info in ds.infos:
        if info.id == p.stem and info.phones:
            return [(str(a), float(b), float(c)) for a, b, c in info.phones]
    return None


# --------------------------------------------------------------------------------------------
# style weights


def slot_style_weights(results: Mapping[str, InferenceResult], slot: int) -> dict[str, tuple[float, float]]:
    """``{clip name: (predicted w_s[slot], used w_s[slot])}`` across loaded clips.

    "Predicted" is ``sigmoid(f_s[slot]) * predicted scale`` from that clip's audio; "used" is
    what the decoder got (after overrides; 1.0 with the generic memory).
    """
    out: dict[str, tuple[float, float]] = {}
    for name, r in results.items():
        n = int(np.asarray(r.style_weights).shape[0])
        s = _check_slot(slot, n)
        out[str(name)] = (float(r.predicted_style_weights[s]), float(r.style_weights[s]))
    return out


# --------------------------------------------------------------------------------------------
# the mesh of one slot alone


@dataclass(frozen=True)
class SlotMotion:
    """What the decoder makes from one memory slot alone (arrays read-only float32).

    ``vertices`` (V, 3) m: the mean over the decoded frames (a representative frame);
    ``offsets`` (V, 3) m: ``vertices - baseline``; ``displacement_mm`` (V,) mm: per-vertex
    ``|offsets|`` for a heat map; ``max_mm``: its maximum; ``frames`` (N, V, 3) m: every decoded
    frame (they differ only through the periodic positional code with ``text="neutral"``);
    ``retrieved`` (c,): the memory feature every frame read (``w * M[slot]``); ``weight``: the
    style weight of the slot that was used; ``text``/``baseline``: the options used.
    """

    slot: int
    label: str
    weight: float
    vertices: npt.NDArray[np.float32]
    offsets: npt.NDArray[np.float32]
    displacement_mm: npt.NDArray[np.float32]
    max_mm: float
    frames: npt.NDArray[np.float32]
    retrieved: npt.NDArray[np.float32]
    text: str
    baseline: str


def _neutral_logits(clip: ClipFeatures, slot: int, n_slots: int) -> torch.Tensor:
    """(n,) logits vector of a typical frame where ``slot`` wins.

    ``slot`` gets the clip's mean top logit, every other slot the clip's mean non-top logit,
    so the text features have the clip's scale but carry only the identity of ``slot``.
    """
    import torch  # here: the studio's window imports this module; torch loads with the first model

    logits = clip.content.logits[0].float()          # (S, n)
    top = logits.max(dim=-1).values                  # (S,)
    hi = float(top.mean())
    lo = float(((logits.sum(dim=-1) - top) / max(1, n_slots - 1)).mean()) if n_slots > 1 else hi
    if hi <= lo:  # degenerate (e.g. constant logits): keep a visible margin
        hi = lo + 1.0
    row = torch.full((n_slots,), lo)
    row[slot] = hi
    return row


def _decode_slots(engine: Engine, clip: ClipFeatures, slots: Sequence[int], weights: Sequence[torch.Tensor],
                  rows: int, text: str) -> tuple[torch.Tensor, torch.Tensor]:
    """One batched pass of the model's own text projection + recall + fuse + PPE + decoder
    for entry ``b``: every one of ``rows`` content rows reads slot ``slots[b]`` alone (a
    one-hot key address) with style weights ``weights[b]`` ((n,) tensor; ones: the generic
    memory, which the decoder then reads unchanged); text features from the slot's
    :func:`_neutral_logits` (``text="neutral"``) or the clip's own logits (``"clip"``).
    Returns offsets (B, N, V, 3) m and the recalled features (B, N, c)."""
    import torch  # here: the studio's window imports this module; torch loads with the first model

    from memorytalker.model.memorytalker import ContentOutput  # imports torch too

    n = int(engine.config.n_slots)
    if text == "neutral":
        logits = torch.stack([_neutral_logits(clip, k, n).expand(rows, n) for k in slots])
    else:
        logits = clip.content.logits[:, :rows].float().expand(len(slots), rows, n)
    key = torch.zeros(len(slots), rows, n)
    key[torch.arange(len(slots)), :, torch.as_tensor(list(slots))] = 1.0
    model = engine.model
    content = ContentOutput(logits.contiguous(), key, model.text_proj(logits.contiguous()))
    out = model.decode(content, torch.stack(list(weights)))
    assert out.offsets is not None                    # decode(head=True) always has them
    return out.offsets, out.retrieved


def slot_alone_mesh(engine: Engine, clip: ClipFeatures, slot: int, *, weight: float | None = None,
                    n_frames: int | None = None, overrides: Overrides | None = None, text: str = "neutral",
                    baseline: str = "template", template: np.ndarray | None = None) -> SlotMotion:
    """The mesh that the decoder makes from memory slot ``slot`` alone.

    The key address is replaced by a one-hot on ``slot`` at every frame, so the recalled
    feature is the stylised memory row ``w[slot] * M[slot]`` (generic ``M[slot]`` with
    ``overrides.generic``); everything then runs through the model's own ``text_proj``,
    ``fuse``, ``ppe`` and ``decoder`` (``MemoryTalker.decode``), nothing is re-implemented.

    The decoder also reads the text features ``f_txt = text_proj(logits)``. Choice made here:

    * ``text="neutral"`` (default): every frame gets the logits of a typical frame where
      ``slot`` wins (the clip's mean top logit on ``slot``, its mean other logit elsewhere,
      see :func:`_neutral_logits`). The result depends on the slot (and the clip's style
      weight and logit scale) only, not on what is said in the clip. ``n_frames`` defaults to
      one positional-encoding period (``config.period``, 30): frames then differ only by the
      periodic code and their mean is the representative frame.
    * ``text="clip"``: the clip's own text features frame by frame (``n_frames`` defaults to
      the clip's length): "this clip, but the memory always recalls ``slot``".

    Args:
        engine: an :class:`~memorytalker.model.inference.Engine`.
        clip: the clip's :class:`~memorytalker.model.inference.ClipFeatures` (style and logits).
        slot: slot index.
        weight: the style weight of ``slot``; None: as :meth:`Engine.decode` would use it
            with ``overrides`` (the clip's predicted ``w_s[slot]`` when ``overrides`` is None).
        n_frames: frames to decode (>= 1).
        overrides: :class:`~memorytalker.model.inference.Overrides` of the current view, or None.
        baseline: ``"template"``: offsets from the neutral face; ``"no_memory"``: offsets from
            the same decode with the slot's weight 0 (the recalled feature zeroed), i.e. only
            what the memory row adds on top of the text features.
        template: (V, 3) neutral face; default ``engine.template``.

    Returns:
        :class:`SlotMotion` (metres; ``displacement_mm`` in millimetres).
    """
    import torch  # here: the studio's window imports this module; torch loads with the first model

    cfg = engine.config
    n = int(cfg.n_slots)
    slot = _check_slot(slot, n)
    if text not in ("neutral", "clip"):
        raise SlotError(f"text must be 'neutral' or 'clip', got {text!r}")
    if baseline not in ("template", "no_memory"):
        raise SlotError(f"baseline must be 'template' or 'no_memory', got {baseline!r}")
    k = int(getattr(cfg, "frames_per_content", 1) or 1)
    clip_rows = int(clip.content.logits.shape[1])
    if n_frames is None:
        n_frames = int(cfg.period) if text == "neutral" else clip_rows // k
    n_frames = int(n_frames)
    if n_frames < 1:
        raise SlotError(f"n_frames must be >= 1, got {n_frames}")
    if text == "clip" and n_frames * k > clip_rows:
        raise SlotError(f"n_frames={n_frames} exceeds the clip's {clip_rows // k} frames")
    neutral = engine.template if template is None else engine.check_template(template)

    with torch.inference_mode():
        weights, _ = engine.style_weights(clip, overrides)   # the rule Engine.decode uses
        weights = weights.clone()        # (generic memory: ones, read unchanged)
        if weight is not None:
            weights[slot] = float(weight)
        used = float(weights[slot])
        batch = [weights]
        if baseline == "no_memory":
            w0 = weights.clone()
            w0[slot] = 0.0
            batch.append(w0)
        offsets, recalled = _decode_slots(engine, clip, [slot] * len(batch), batch, n_frames * k, text)
        base = offsets[1] if baseline == "no_memory" else torch.zeros_like(offsets[0])
        offsets, recalled = offsets[0], recalled[0]
        frames = torch.tensor(neutral)[None] + offsets              # (N, V, 3)
        mean_frame = frames.mean(dim=0)
        rel = (offsets - base).mean(dim=0)
        retrieved = recalled.mean(dim=0)
    disp = np.linalg.norm(rel.numpy().astype(np.float64), axis=-1) * 1000.0
    if not np.all(np.isfinite(disp)):
        log.warning("slot %d: the decoder produced non-finite offsets", slot)
    labels = list(getattr(engine, "slot_labels", []) or [])
    return SlotMotion(
        slot=slot, label=labels[slot] if slot < len(labels) else f"slot {slot}", weight=used,
        vertices=_ro(mean_frame.numpy()), offsets=_ro(rel.numpy()), displacement_mm=_ro(disp),
        max_mm=float(disp.max()) if disp.size else 0.0, frames=_ro(frames.numpy()),
        retrieved=_ro(retrieved.numpy()), text=text, baseline=baseline)


def region_motion(motion: SlotMotion, template: np.ndarray, *, top: int = 4,
                  min_mm: float = 0.05) -> list[tuple[str, float, float]]:
    """Where a slot moves the face, in words: ``[(region, max_mm, mean_mm)]`` of the
    ``top`` face regions (:func:`memorytalker.media.face.face_regions`) with the largest
    displacement in ``motion`` (regions under ``min_mm`` left out), largest first."""
    regions = face_regions(template)
    disp = np.asarray(motion.displacement_mm, dtype=np.float64)
    rows = []
    for i, name in enumerate(regions.names):
        m = regions.labels == i
        if m.any():
            d = disp[m]
            if float(d.max()) >= min_mm:
                rows.append((name, float(d.max()), float(d.mean())))
    rows.sort(key=lambda r: -r[1])
    return rows[:top]


def motion_arrows(motion: SlotMotion, *, count: int = 60, min_fraction: float = 0.25
                  ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float32]]:
    """Which way a slot moves the face: ``(vertex indices (K,), offsets (K, 3) m)`` of up to
    ``count`` vertices spread over the part that moves at least ``min_fraction`` of the
    maximum (every ``step``-th of them by displacement, so arrows do not pile up)."""
    disp = np.asarray(motion.displacement_mm)
    if disp.size == 0 or float(disp.max()) <= 0:
        return np.zeros(0, np.int64), np.zeros((0, 3), np.float32)
    moving = np.flatnonzero(disp >= min_fraction * float(disp.max()))
    moving = moving[np.argsort(-disp[moving])]
    step = max(1, int(np.ceil(moving.size / max(1, count))))
    idx = moving[::step][:count]
    return idx.astype(np.int64), np.asarray(motion.offsets, np.float32)[idx]


# --------------------------------------------------------------------------------------------
# every slot's effect on the lips and the face regions: "which slot closes the lips?"


@dataclass(frozen=True)
class SlotEffect:
    """What slot ``slot`` does to the face, decoded alone (:func:`slot_alone_mesh`, text
    ``"neutral"``, the mean frame).

    ``lip_gap_mm``: the slot-alone mesh's lip gap minus the neutral face's (mm on the
    midline, :meth:`memorytalker.media.face.FaceAsset.lip_gap`; + opens, - closes);
    ``memory_lip_gap_mm``: the part of it the memory row adds (the same decode minus the
    decode with ``w_s[slot] = 0``); both None for a mesh without the bundled face's lip
    pairs. ``regions``: ``{region: max displacement mm}`` from the neutral face, every face
    region (:func:`memorytalker.media.face.face_regions`); ``max_mm`` the largest, in
    ``top_region``; ``weight`` the style weight used.
    """

    slot: int
    label: str
    weight: float
    lip_gap_mm: float | None
    memory_lip_gap_mm: float | None
    regions: Mapping[str, float]
    top_region: str
    max_mm: float

    def effect(self) -> str:
        """The lip-gap effect in words ("" without lip pairs), e.g. "closes the lips: lip gap
        -0.03 mm from the neutral face's, -0.38 mm of it from the memory row"."""
        if self.lip_gap_mm is None:
            return ""
        verb = "opens" if self.lip_gap_mm >= 0 else "closes"
        return (f"{verb} the lips: lip gap {self.lip_gap_mm:+.2f} mm from the neutral face's, "
                f"{self.memory_lip_gap_mm:+.2f} mm of it from the memory row")


def slot_effects(engine: Engine, clip: ClipFeatures, *, overrides: Overrides | None = None,
                 template: np.ndarray | None = None,
                 slots: Iterable[int] | None = None, chunk: int = 8) -> list[SlotEffect]:
    """:class:`SlotEffect` of every slot (or of ``slots``), in slot order.

    Each slot is decoded alone as :func:`slot_alone_mesh` does it (``text="neutral"``, one
    positional period, the style weights of ``overrides`` as :meth:`Engine.decode` uses
    them) and again with its weight 0 (the memory row's share), ``chunk`` slots x 2 per
    batched decoder pass. ``template`` (V, 3): the neutral face (default the engine's).
    """
    import torch  # here: the studio's window imports this module; torch loads with the first model

    cfg = engine.config
    n = int(cfg.n_slots)
    todo = list(range(n)) if slots is None else [_check_slot(k, n) for k in slots]
    neutral = np.asarray(engine.template if template is None else engine.check_template(template),
                         np.float32)
    face = bundled_face_for(neutral.shape[0])
    gap = face.lip_gap if face is not None and len(face.lip_gap_pairs) else None
    regions = face_regions(neutral)
    masks = [(name, regions.labels == i) for i, name in enumerate(regions.names)]
    masks = [(name, m) for name, m in masks if m.any()]
    labels = list(getattr(engine, "slot_labels", []) or [])
    rows = int(cfg.period) * int(getattr(cfg, "frames_per_content", 1) or 1)
    out: list[SlotEffect] = []
    with torch.inference_mode():
        weights, _ = engine.style_weights(clip, overrides)
        for i in range(0, len(todo), max(1, int(chunk))):
            part = todo[i:i + max(1, int(chunk))]
            batch = []
            for k in part:
                w0 = weights.clone()
                w0[k] = 0.0
                batch += [weights, w0]
            offsets, _ = _decode_slots(engine, clip, [k for k in part for _ in (0, 1)], batch, rows, "neutral")
            mean = offsets.mean(dim=1).numpy().astype(np.float64)      # (2B, V, 3)
            for j, k in enumerate(part):
                full, base = neutral + mean[2 * j], neutral + mean[2 * j + 1]
                disp = np.linalg.norm(mean[2 * j], axis=-1) * 1000.0
                per_region = {name: float(disp[m].max()) for name, m in masks}
                top = max(per_region, key=lambda name: per_region[name]) if per_region else ""
                lip = mem = None
                if gap is not None:
                    g_full = float(gap(full)[0])
                    lip = 1000.0 * (g_full - float(gap(neutral)[0]))
                    mem = 1000.0 * (g_full - float(gap(base)[0]))
                out.append(SlotEffect(
                    slot=k, label=labels[k] if k < len(labels) else f"slot {k}",
                    weight=float(weights[k]), lip_gap_mm=lip, memory_lip_gap_mm=mem,
                    regions=per_region, top_region=top, max_mm=float(disp.max()) if disp.size else 0.0))
    bad = [e.slot for e in out if not np.isfinite(e.max_mm)]
    if bad:
        log.warning("slots %s: the decoder produced non-finite offsets", bad)
    return out


RANKINGS = ("closes the lips most", "opens the lips most", "memory row closes most",
            "memory row opens most", "moves the face most", "slot order")
"""The orders :func:`rank_slots` knows, besides a face region's name ("moves REGION most")."""


def rank_slots(effects: Iterable[SlotEffect], by: str) -> list[SlotEffect]:
    """``effects`` ordered by one of :data:`RANKINGS` or by a face region name (largest
    displacement there first). Lip rankings put slots without a lip gap (another mesh) last;
    ties keep slot order. Unknown ``by``: SlotError."""
    effects = list(effects)

    def lip(e: SlotEffect, attr: str, sign: float) -> tuple[bool, float, int]:
        v = getattr(e, attr)
        return (v is None, 0.0 if v is None else sign * v, e.slot)

    keys = {
        "closes the lips most": lambda e: lip(e, "lip_gap_mm", 1.0),
        "opens the lips most": lambda e: lip(e, "lip_gap_mm", -1.0),
        "memory row closes most": lambda e: lip(e, "memory_lip_gap_mm", 1.0),
        "memory row opens most": lambda e: lip(e, "memory_lip_gap_mm", -1.0),
        "moves the face most": lambda e: (-e.max_mm, e.slot),
        "slot order": lambda e: (e.slot,),
    }
    if by in keys:
        return sorted(effects, key=keys[by])
    if effects and all(by in e.regions for e in effects):
        return sorted(effects, key=lambda e: (-e.regions[by], e.slot))
    raise SlotError(f"cannot rank slots by {by!r}: use one of {', '.join(RANKINGS)} or a face "
                    "region of this mesh")


@dataclass(frozen=True)
class ClipLipEffect:
    """Slot ``slot``'s weight and the lips in the clip itself, at its ``frames`` (the frames
    where it is the top slot): mean lip gap (mm) with the weights as used (``gap_mm``) and
    with ``w_s[slot] = 0`` (``without_mm``); ``change_mm = gap_mm - without_mm`` (negative:
    the slot's memory row closes the lips there). Gaps are NaN when ``frames`` is empty."""

    slot: int
    frames: npt.NDArray[np.int64]
    gap_mm: float
    without_mm: float

    @property
    def change_mm(self) -> float:
        return self.gap_mm - self.without_mm


def clip_lip_effect(engine: Engine, clip: ClipFeatures, result: InferenceResult, slot: int) -> ClipLipEffect | None:
    """:class:`ClipLipEffect` of ``slot`` in the clip of ``result`` (its overrides and
    template): one more decode of the clip with the slot's weight 0. None when the mesh has
    no lip pairs of the bundled face."""
    slot = _check_slot(slot, int(engine.config.n_slots))
    face = bundled_face_for(int(np.asarray(result.template).shape[0]))
    if face is None or not len(face.lip_gap_pairs):
        return None
    frames = top_slot_frames(result, slot)
    if frames.size == 0:
        return ClipLipEffect(slot, frames, float("nan"), float("nan"))
    overrides = result.overrides
    if overrides.generic:     # slot weights do not apply to the generic memory: its weights
        # are ones, given one by one
        overrides = Overrides(slot_weights=tuple((k, 1.0) for k in range(int(engine.config.n_slots))))
    without = engine.decode(clip, overrides.with_slot(slot, 0.0), template=result.template)
    used = np.asarray(vertex_frames(result))[frames]
    off = np.asarray(vertex_frames(without))[frames]
    return ClipLipEffect(slot, frames, 1000.0 * float(face.lip_gap(used).mean()),
                         1000.0 * float(face.lip_gap(off).mean()))


# --------------------------------------------------------------------------------------------
# bundle


@dataclass(frozen=True)
class SlotSummary:
    """Everything the inspector shows about one slot of one clip.

    ``activation`` (T,) key address; ``top_frames`` (F,) int64; ``segments`` half-open frame
    runs; ``phones`` {phone: top-frame count} (empty without phone labels);
    ``predicted_weight``/``used_weight`` ``w_s[slot]``; ``alone`` the slot-alone mesh;
    ``mean_activation`` mean of ``activation``; ``top_fraction`` F / T; ``fps`` of the clip.
    """

    slot: int
    label: str
    activation: npt.NDArray[np.float32]
    mean_activation: float
    top_frames: npt.NDArray[np.int64]
    top_fraction: float
    segments: list[tuple[int, int]]
    phones: dict[str, int]
    predicted_weight: float
    used_weight: float
    alone: SlotMotion
    fps: float
    extra: Mapping[str, Any] = field(default_factory=dict)

    def segments_s(self) -> list[tuple[float, float]]:
        """The segments in seconds, ``(start_frame / fps, end_frame / fps)``."""
        return [(s / self.fps, e / self.fps) for s, e in self.segments]


def slot_summary(engine: Engine, clip: ClipFeatures, result: InferenceResult, slot: int, phones: Any = None,
                 **alone_kwargs: Any) -> SlotSummary:
    """Bundle label, activation, top frames/segments, phones, style weights and the
    slot-alone mesh (``alone_kwargs`` go to :func:`slot_alone_mesh`; its ``overrides``
    default to ``result.overrides`` so the mesh matches the current view)."""
    act = slot_activation(result, slot)
    frames = top_slot_frames(result, slot)
    alone_kwargs.setdefault("overrides", result.overrides)
    alone = slot_alone_mesh(engine, clip, slot, **alone_kwargs)
    t = max(1, int(act.shape[0]))
    return SlotSummary(
        slot=int(slot), label=alone.label, activation=act,
        mean_activation=float(act.mean()) if act.size else 0.0, top_frames=frames,
        top_fraction=float(frames.size / t), segments=top_slot_segments(result, slot),
        phones=phones_for_slot(result, slot, phones),
        predicted_weight=float(result.predicted_style_weights[slot]),
        used_weight=float(result.style_weights[slot]), alone=alone, fps=float(result.fps))
