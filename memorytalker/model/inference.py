"""Inference: audio -> an immutable per-clip result with every internal the debugger shows.

The work is split in two so that overrides are cheap:

* :meth:`Engine.encode` runs the backbone, the content head and the style encoder once per
  clip and returns :class:`ClipFeatures` (cached by the session);
* :meth:`Engine.decode` stylises the memory (with :class:`Overrides`) and runs the decoder:
  every field of the :class:`InferenceResult` comes from that very pass.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from memorytalker.backbones import load_backbone
from memorytalker.errors import CheckpointError, InferenceError, OverrideError, SlotError, TemplateError
from memorytalker.media.audio import SAMPLE_RATE, validate_waveform
from memorytalker.media.face import face_regions
from memorytalker.model.checkpoint import build_model, checkpoint_facts, load_checkpoint
from memorytalker.model.closure import CLOSURE_MODES, Closure, LipRig
from memorytalker.model.frontend import autocast, clip_inputs, clip_inputs_progressive
from memorytalker.model.vertex_track import VertexTrack
from memorytalker.paths import default_checkpoint
from memorytalker.utils.device import SMALL_OP_THREADS, resolve_device, torch_threads

if TYPE_CHECKING:  # pragma: no cover
    import torch

    from memorytalker.backbones.base import ContentBackbone
    from memorytalker.model.checkpoint import Checkpoint
    from memorytalker.model.memorytalker import ContentOutput, MemoryTalker, StyleOutput

# torch and memorytalker.model.speech (torch, HuBERT) are imported in the Engine methods that
# run the model: Overrides, InferenceResult and implausible_motion are imported at the top by
# the CLI parser (memorytalker.model.decode_options), the studio and the exporters, which
# need no torch until a checkpoint is loaded.

log = logging.getLogger(__name__)


#: Largest magnitude of an overridden style scale or slot weight (the predicted weights are
#: about 0..3); beyond it the decoder's output is meaningless.
OVERRIDE_LIMIT = 100.0


def _override_value(value: object, what: str) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        v = float("nan")
    if isinstance(value, bool) or not (np.isfinite(v) and abs(v) <= OVERRIDE_LIMIT):
        raise OverrideError(f"{what} {value!r}: must be a finite number in "
                            f"[-{OVERRIDE_LIMIT:g}, {OVERRIDE_LIMIT:g}]")
    return v


@dataclass(frozen=True)
class Overrides:
    """User overrides applied at decode time. Validated on construction (OverrideError for a
    non-finite or out-of-range value, a negative slot, a duplicated slot, an unknown closure
    mode): no NaN ever reaches the decoder. Slot indices above the model's count are refused
    at decode time (SlotError) or dropped by :meth:`fitted` when a checkpoint with fewer
    slots is opened. ``closure``: the bilabial closure step (:mod:`memorytalker.model.closure`),
    "auto" (on where the checkpoint has it) or "off"."""

    style_scale: float | None = None                    # replaces the predicted scalar
    slot_weights: tuple[tuple[int, float], ...] = ()    # (slot, weight) replaces w_s[slot]
    generic: bool = False                               # stage-1 memory, no stylisation
    closure: str = "auto"                               # "auto" | "off"

    def __post_init__(self) -> None:
        if self.style_scale is not None:
            object.__setattr__(self, "style_scale", _override_value(self.style_scale, "style scale"))
        pairs = []
        for item in self.slot_weights:
            try:
                slot, weight = item
            except (TypeError, ValueError):
                raise OverrideError(f"slot override {item!r}: expected a (slot, weight) pair") from None
            if isinstance(slot, bool) or not isinstance(slot, (int, np.integer)) or slot < 0:
                raise OverrideError(f"slot override {item!r}: the slot must be an index >= 0")
            pairs.append((int(slot), _override_value(weight, f"slot {slot} weight")))
        if len({s for s, _ in pairs}) != len(pairs):
            raise OverrideError(f"slot overrides {pairs}: a slot is given twice")
        object.__setattr__(self, "slot_weights", tuple(sorted(pairs)))
        object.__setattr__(self, "generic", bool(self.generic))
        if self.closure not in CLOSURE_MODES:
            raise OverrideError(f"closure {self.closure!r}: expected one of {', '.join(CLOSURE_MODES)}")

    def fitted(self, n_slots: int) -> tuple[Overrides, tuple[int, ...]]:
        """``(overrides, dropped)``: these overrides without the slot overrides a model of
        ``n_slots`` slots does not have, and the slots that were dropped."""
        kept = tuple((s, w) for s, w in self.slot_weights if s < n_slots)
        dropped = tuple(s for s, _ in self.slot_weights if s >= n_slots)
        return (self if not dropped else replace(self, slot_weights=kept)), dropped

    def with_slot(self, slot: int, weight: float | None) -> Overrides:
        """A copy with slot ``slot`` set to ``weight`` (None removes that override)."""
        kept = tuple((s, w) for s, w in self.slot_weights if s != slot)
        if weight is not None:
            kept = kept + ((slot, weight),)       # checked (and sorted) by __post_init__
        return replace(self, slot_weights=kept)

    def applied(self) -> Overrides:
        """The overrides a decode applies: with ``generic`` only that (the unstylised memory
        has no style scale or slot weights to replace); what outputs record."""
        return Overrides(generic=True) if self.generic else self

    def to_dict(self) -> dict[str, Any]:
        return {"style_scale": self.style_scale,
                "slot_weights": {str(s): w for s, w in self.slot_weights},
                "generic": self.generic, "closure": self.closure}


@dataclass(frozen=True)
class ClipFeatures:
    """The expensive, override-independent part of one clip (torch tensors, batch 1).

    From :meth:`Engine.encode_progressive` also the first frames of a clip still being
    encoded: ``n_frames`` < ``total_frames``; ``style_preview`` True while the style comes
    from the audio so far rather than the whole clip."""

    hidden: torch.Tensor    # (T, d) backbone features at fps
    mel: torch.Tensor       # (F, 80) log-mel
    content: ContentOutput  # with (1, T, ...) tensors
    style: StyleOutput      # with (1, ...) tensors
    n_frames: int
    duration_s: float
    timings: Mapping[str, float] = field(default_factory=dict)
    total_frames: int | None = None     # the whole clip's frames (None: these are all of them)
    style_preview: bool = False

    @property
    def complete(self) -> bool:
        """True when these are the features of the whole clip."""
        return self.total_frames is None or self.total_frames == self.n_frames


def _ro(a: torch.Tensor | np.ndarray, copy: bool = False) -> np.ndarray:
    """A read-only float32 array; fresh tensors are wrapped without a copy."""
    if hasattr(a, "detach"):
        a = a.detach().cpu().numpy()
    arr = np.array(a, dtype=np.float32, copy=True) if copy else np.asarray(a, dtype=np.float32)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class InferenceResult:
    """One clip's animation and internals; arrays are read-only numpy float32.

    ``vertices`` is a :class:`~memorytalker.model.vertex_track.VertexTrack`: index it by frame
    (``vertices[t]`` (V, 3), ``vertices[a:b]``), stream it (``vertices.iter_chunks()``), or
    ``np.asarray`` it when the whole (T, V, 3) array is really needed (T * V * 12 bytes)."""

    vertices: Any                      # (T, V, 3) float32 metres: a VertexTrack (array-like)
    template: np.ndarray               # (V, 3)
    fps: float
    content_logits: np.ndarray         # (T, n)
    key_address: np.ndarray            # (T, n)
    style_features: np.ndarray         # (n,) f_s
    predicted_style_weights: np.ndarray  # (n,) sigmoid(f_s) * predicted scale
    style_weights: np.ndarray          # (n,) used (after overrides; ones if generic)
    predicted_style_scale: float
    style_scale: float
    stylised_memory: np.ndarray        # (n, c)
    generic_memory: np.ndarray         # (n, c)
    retrieved: np.ndarray              # (T, c) fed to the decoder
    generic_retrieved: np.ndarray      # (T, c) key_address @ generic memory
    value_address: np.ndarray | None   # (T, n) when ground truth was given
    overrides: Overrides
    timings: Mapping[str, float]
    closure: np.ndarray | None = None  # (T,) bilabial closure weights in [0, 1] (None: step off)

    @property
    def n_frames(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.fps

    @property
    def offsets(self) -> np.ndarray:
        """(T, V, 3) displacement from the template (the whole array)."""
        return np.asarray(self.vertices) - self.template[None]


PLAUSIBLE_MOTION_MM = 50.0
"""No vertex of a talking face moves further than this from its neutral position (mm): a
wide-open jaw moves the chin ~25-35 mm; more means an untrained or mismatched model."""
PLAUSIBLE_SKULL_MM = 10.0
"""The forehead and the sides and back of the head stay within this (mm) of their neutral
position while talking (the default model: 1.3 mm on the sample clip; a one-minute smoke
model: 32 mm, the whole head deformed)."""


def _frames_near(vertices: Any, max_frames: int, at_frame: int = 0) -> np.ndarray:
    """(N, V, 3) float32: the first ``max_frames`` frames; of a lazy
    :class:`~memorytalker.model.vertex_track.VertexTrack`, those within the chunk of
    ``at_frame`` (the one the studio decoded first anyway, so long clips stay cheap)."""
    a, n = 0, max(1, int(max_frames))
    if hasattr(vertices, "chunk_bounds"):
        a, b = vertices.chunk_bounds(vertices.chunk_of(int(at_frame)))
        n = min(n, b - a)
    return np.asarray(vertices[a:a + n], dtype=np.float32)


def _displacements_mm(vertices: Any, template: np.ndarray, max_frames: int, at_frame: int) -> np.ndarray:
    """(N, V) float32: per-vertex distance (mm) from ``template`` of the frames
    :func:`_frames_near` picks."""
    v = _frames_near(vertices, max_frames, at_frame)
    return np.linalg.norm(v - np.asarray(template, np.float32)[None], axis=-1) * 1000.0


def _top_mm(d: np.ndarray) -> float:
    top = float(d.max()) if d.size else 0.0
    return top if np.isfinite(top) else float("inf")


def max_displacement_mm(vertices: Any, template: np.ndarray, *, max_frames: int = 300,
                        where: np.ndarray | None = None, at_frame: int = 0) -> float:
    """The largest per-vertex distance (mm) of ``vertices`` (T, V, 3) m (an array or a lazy
    vertex track) from ``template`` (V, 3) m over its first ``max_frames`` frames (of a lazy
    track: within the chunk of ``at_frame``, so long clips stay cheap); only the vertices
    ``where`` ((V,) bool) when given; ``inf`` when a coordinate is not finite."""
    if len(getattr(vertices, "shape", ())) != 3 or vertices.shape[0] == 0:
        return 0.0
    d = _displacements_mm(vertices, template, max_frames, at_frame)
    return _top_mm(d if where is None else d[:, where])


def implausible_motion(result: InferenceResult, limit_mm: float = PLAUSIBLE_MOTION_MM,
                       skull_limit_mm: float = PLAUSIBLE_SKULL_MM, *, at_frame: int = 0) -> str | None:
    """A one-line warning when ``result`` moves some vertex more than ``limit_mm`` from its
    template, moves the forehead or the sides and back of the head more than
    ``skull_limit_mm`` (:func:`memorytalker.media.face.face_regions`), or produces
    non-finite vertices; else None (checked where :func:`max_displacement_mm` looks, around
    ``at_frame``: the distances are computed once for both limits). The studio shows it in
    the status bar and the checkpoint info; ``infer`` and ``export`` log it."""
    vertices = result.vertices
    if len(getattr(vertices, "shape", ())) != 3 or vertices.shape[0] == 0:
        return None
    d = _displacements_mm(vertices, result.template, 300, at_frame)
    top = _top_mm(d)
    if not np.isfinite(top):
        return "the model produced non-finite vertices on this clip: the checkpoint is broken"
    if top > limit_mm:
        return (f"implausible motion: a vertex moves {top:.0f} mm from the neutral face (a "
                f"talking face stays under {limit_mm:.0f} mm); the checkpoint is probably "
                f"undertrained or does not fit this mesh")
    regions = face_regions(result.template)
    skull = np.isin(regions.labels, [regions.names.index(n) for n in
                                     ("forehead", "sides and back of the head")])
    moved = _top_mm(d[:, skull]) if skull.any() else 0.0
    if moved > skull_limit_mm:
        return (f"implausible motion: the forehead and the back of the head move {moved:.0f} mm "
                f"(a talking face keeps them within {skull_limit_mm:.0f} mm); the checkpoint is "
                f"probably undertrained or does not fit this mesh")
    return None


class Engine:
    """A loaded model + backbone + template, ready to animate audio."""

    _lip_rig: LipRig | None   # made on first use by memorytalker.model.closure.Closure

    def __init__(self, model: MemoryTalker, checkpoint: Checkpoint, backbone: ContentBackbone | None = None,
                 device: str | None = None, precision: str = "float32") -> None:
        self.device = resolve_device("cpu" if device is None else device)
        autocast(self.device.type, precision)  # checks the name
        self.precision = precision
        self.model = model.to(self.device)
        self.checkpoint = checkpoint
        self.config = checkpoint.config
        self.checkpoint_path: Path | None = checkpoint.path
        self.checkpoint_sha256: str | None = checkpoint.sha256
        self.template: np.ndarray = np.asarray(checkpoint.template, dtype=np.float32)
        self.triangles: np.ndarray | None = checkpoint.triangles
        n = self.config.n_slots
        labels = self.config.slot_labels or []
        self.slot_labels: list[str] = [labels[i] if i < len(labels) else f"slot {i}" for i in range(n)]
        self._backbone = backbone

    @classmethod
    def from_checkpoint(cls, path: str | Path | None = None, *, backbone: ContentBackbone | None = None,
                        device: str | None = None,
                        precision: str = "float32") -> Engine:
        """Load a checkpoint (None: the bundled default) onto ``device`` ("cpu", the default, or
        "cuda"; an external content backbone stays on the CPU and its features are moved).

        ``precision="bfloat16"`` runs the content path (the release variant's HuBERT: CNN and
        transformer) under bfloat16 autocast, fast on CPUs with AMX; style encoder, decoder and
        every returned array stay float32. ``bench/inference.py --release`` measures its
        deviation (0.29 mm max on a random full-size release model, above the 0.1 mm target:
        float32 is the default).
        Raises CheckpointError (MemoryTalkerError for an unusable device or precision)."""
        if path is None:
            path = default_checkpoint()
            if not Path(path).exists():
                raise CheckpointError(
                    f"the bundled default checkpoint {path} is missing; give a checkpoint")
        ckpt = load_checkpoint(path)
        return cls(build_model(ckpt), ckpt, backbone, device, precision)

    # -- backbone --------------------------------------------------------------------------
    @property
    def backbone(self) -> ContentBackbone:
        """The content backbone, loaded on first use and checked against the checkpoint.

        Release variant: the model's own HuBERT CNN (:class:`~memorytalker.model.speech.HubertFrontEnd`).
        """
        if self._backbone is None:
            if self.model.hubert is not None:
                from memorytalker.model.speech import HubertFrontEnd

                self._backbone = HubertFrontEnd(self.model.hubert)
            else:
                self._backbone = load_backbone(self.config.backbone)
        bb = self._backbone
        expected = self.model.input_dim
        if bb.hidden_dim != expected:
            raise CheckpointError(
                f"{self.checkpoint_path}: the model expects {expected}-d "
                f"features from backbone {self.config.backbone.name!r}, but the loaded backbone "
                f"{bb.name!r} gives {bb.hidden_dim}-d")
        return bb

    def describe(self) -> list[tuple[str, str]]:
        """``[(fact, value)]`` about the loaded checkpoint (variant, stage, epochs, validation
        LVE, training data, ...): :func:`memorytalker.model.checkpoint.checkpoint_facts`."""
        return checkpoint_facts(self.checkpoint)

    def check_template(self, template: np.ndarray, name: str = "template") -> np.ndarray:
        """``template`` as (V, 3) float32 if it fits the model; TemplateError otherwise.

        The engine never changes its own template (several panes decode on one engine):
        pass another neutral face to :meth:`decode` / :meth:`infer` as ``template``."""
        t = np.asarray(template, dtype=np.float32)
        if t.shape != (self.config.n_vertices, 3):
            raise TemplateError(
                f"{name}: template has shape {t.shape}, but the model animates "
                f"({self.config.n_vertices}, 3) vertices")
        if not np.all(np.isfinite(t)):
            raise TemplateError(f"{name}: template has NaN or infinite coordinates")
        return t

    def check_overrides(self, overrides: Overrides) -> Overrides:
        """``overrides`` if every overridden slot exists in this model; SlotError otherwise
        (call it before the expensive encode: a bad ``--slot`` fails at once)."""
        n = self.config.n_slots
        for slot, _ in overrides.slot_weights:
            if not 0 <= int(slot) < n:
                raise SlotError(f"slot {slot} out of range: the model has slots 0..{n - 1}")
        return overrides

    def style_weights(self, clip: ClipFeatures | StyleOutput,
                      overrides: Overrides | None = None) -> tuple[torch.Tensor, float]:
        """The style-weight rule: ``(weights, scale)`` that :meth:`decode` uses.

        ``clip``: ClipFeatures, or the StyleOutput (batch 1) itself (a live stream's).

        ``weights`` (n,) float32 torch tensor, ``scale`` float. With ``overrides.generic``: ones
        and 1.0 (the decoder then reads the unstylised memory); else ``w_s = sigmoid(f_s) *
        scale`` with ``scale`` = ``overrides.style_scale`` or the predicted scale, and each
        ``overrides.slot_weights`` entry replacing one slot. None means no overrides.
        Raises SlotError for a slot the model does not have.
        """
        import torch

        overrides = Overrides() if overrides is None else overrides
        style = cast("StyleOutput", getattr(clip, "style", clip))
        n = self.config.n_slots
        with torch.inference_mode():
            if overrides.generic:
                return torch.ones(n, device=self.device), 1.0
            pred_scale = float(style.scale[0])
            scale = pred_scale if overrides.style_scale is None else float(overrides.style_scale)
            weights = self.model.style_weights(style, scale)[0].clone().float()
            for slot, w in self.check_overrides(overrides).slot_weights:
                weights[int(slot)] = float(w)
        return weights, float(scale)

    # -- bilabial closure ------------------------------------------------------------------
    def closure(self, mode: str = "auto") -> Closure | None:
        """The :class:`~memorytalker.model.closure.Closure` step for ``mode`` ("auto" | "off"),
        or None where it does not apply (off, a content head that is not a phone recogniser,
        a mesh other than the bundled face's)."""
        return Closure.for_engine(self, mode)

    # -- inference -------------------------------------------------------------------------
    def encode(self, wav: np.ndarray, sr: int = SAMPLE_RATE, *, n_frames: int | None = None) -> ClipFeatures:
        """Backbone + content head + style encoder for one clip (the cached part).

        ``n_frames`` forces the mesh frame count (e.g. a ground-truth sequence's length);
        by default it follows the variant's rule (``memorytalker.model.frontend``).
        """
        wav = validate_waveform(wav, sr)
        t0 = time.perf_counter()
        inputs = clip_inputs(self.config, self.backbone, wav, n_frames, self.precision)
        return self.features_from(inputs.hidden, inputs.mel, wav.size / SAMPLE_RATE,
                                  {"backbone": time.perf_counter() - t0})

    def content_of(self, hidden: torch.Tensor) -> ContentOutput:
        """ContentOutput (batch 1, float32, on the engine's device) of content features
        (T*k, d), run at the engine's precision."""
        import torch

        with torch.inference_mode():
            with autocast(self.device.type, self.precision):
                content = self.model.content(hidden.float().unsqueeze(0).to(self.device))
            return type(content)(*(x.float() for x in (content.logits, content.key_address,
                                                       content.text_features)))

    def style_of(self, mel: torch.Tensor, content: ContentOutput | None = None) -> StyleOutput:
        """StyleOutput (batch 1) of a log-mel (F, 80) (small ops: one intra-op thread);
        ``content`` (this clip's ContentOutput) gives a statistics style encoder the clip's
        phone rate (else a typical rate)."""
        import torch

        with torch.inference_mode(), torch_threads(SMALL_OP_THREADS):
            return self.model.style(mel.float().unsqueeze(0).to(self.device), content=content)

    def features_from(self, hidden: torch.Tensor, mel: torch.Tensor, duration_s: float,
                      timings: Mapping[str, float] | None = None, *, style: StyleOutput | None = None,
                      total_frames: int | None = None,
                      style_preview: bool = False) -> ClipFeatures:
        """ClipFeatures from backbone features (T*k, d) at fps and a log-mel (F, 80); ``style``
        (a StyleOutput of this mel) skips the style encoder."""
        timings = dict(timings or {})
        t1 = time.perf_counter()
        content = self.content_of(hidden)
        t2 = time.perf_counter()
        if style is None:
            style = self.style_of(mel, content)
        t3 = time.perf_counter()
        timings.update({"content": t2 - t1, "style": t3 - t2})
        n_frames = hidden.shape[0] // self.config.frames_per_content
        return ClipFeatures(hidden, mel, content, style, n_frames, duration_s, MappingProxyType(timings),
                            total_frames, style_preview)

    def encode_progressive(self, wav: np.ndarray, sr: int = SAMPLE_RATE, *,
                           n_frames: int | None = None) -> Iterator[ClipFeatures]:
        """:meth:`encode` in steps: first the ClipFeatures of the clip's first ~25 s (one
        backbone window; the style from those seconds, ``style_preview``), then of ever more
        frames with the whole clip's style, last exactly ``encode(wav)``'s. Every step's
        content features are those of the whole clip's first frames. Variants or backbones
        that cannot split the work yield only the last one."""
        wav = validate_waveform(wav, sr)
        duration = wav.size / SAMPLE_RATE
        t0 = time.perf_counter()
        style = None
        for inputs in clip_inputs_progressive(self.config, self.backbone, wav, n_frames, self.precision):
            timings = {"backbone": time.perf_counter() - t0}
            if inputs.total_frames is None:
                yield self.features_from(inputs.hidden, inputs.mel, duration, timings, style=style)
                return
            preview = not inputs.mel_complete
            feats = self.features_from(inputs.hidden, inputs.mel, inputs.n_frames / self.config.fps,
                                       timings, style=None if preview else style,
                                       total_frames=inputs.total_frames, style_preview=preview)
            if not preview:
                style = feats.style
            yield feats

    def decode(self, clip: ClipFeatures, overrides: Overrides = Overrides(), *,
               template: np.ndarray | None = None,
               gt_vertices: np.ndarray | None = None, at_frame: int | None = 0,
               storage: str = "float32") -> InferenceResult:
        """Stylise + decode on cached features; every field comes from this one pass.

        ``template`` (V, 3) replaces the engine's neutral face for this call (e.g. a dataset
        speaker's template); ``gt_vertices`` (T, V, 3) adds the value address.

        The per-frame parts (style weights, recall, key address, retrieved features) are
        computed here; the vertices are a :class:`~memorytalker.model.vertex_track.VertexTrack`
        whose chunks run the transformer windows and the vertex head when first read. The
        chunk of ``at_frame`` (None: none) is computed now, in this thread, so that a worker
        hands over a result whose playhead frame is ready. ``storage`` "float16" keeps cached
        chunks as float16 offsets (half the memory, see ``vertex_track``). Its small ops (and
        the chunks') run with one intra-op thread (``SMALL_OP_THREADS``).

        The bilabial closure (:mod:`memorytalker.model.closure`, ``overrides.closure``) seals
        each chunk's lips after the vertex head; ``closure`` holds its per-frame weights.
        """
        import torch

        model = self.model
        t0 = time.perf_counter()
        closure = self.closure(overrides.closure)
        with torch.inference_mode(), torch_threads(SMALL_OP_THREADS):
            predicted = model.style_weights(clip.style)[0]
            pred_scale = float(clip.style.scale[0])
            weights, scale = self.style_weights(clip, overrides)
            memory = model.memory.memory
            stylised = memory * weights[:, None]
            inputs = model.decoder_inputs(clip.content, None if overrides.generic else weights.unsqueeze(0))
            frames = model.mesh_rate(clip.content)
            key = frames.key_address[0]
            generic_retrieved = key @ memory
            neutral = self.template if template is None else self.check_template(template)
            seal = None if closure is None else closure.weights(clip.content)[:clip.n_frames]
            value = None
            if gt_vertices is not None:
                tpl = torch.tensor(neutral, device=self.device)
                gt = torch.as_tensor(np.asarray(gt_vertices, dtype=np.float32), device=self.device)
                t = min(gt.shape[0], clip.n_frames)
                motion = model.encode_motion((gt[:t] - tpl[None]).unsqueeze(0))
                value = model.memory.value_address(motion)[0]
        states: dict[int, torch.Tensor] = {}   # decoder states per window (decoder_states)

        def offsets(a: int, b: int) -> np.ndarray:
            with torch.inference_mode(), torch_threads(SMALL_OP_THREADS):
                y = model.decoder.head(model.head_input(model.decoder_states(inputs, frames=(a, b), cache=states),
                                                        inputs, slice(a, b)))
            y = y[0].reshape(b - a, -1, 3).cpu().numpy()
            if closure is not None and seal is not None:      # seal: closure's weights
                y = closure.apply(y, seal[a:b], neutral)
            if not np.isfinite(y.sum()):              # a sum: no (n, V, 3) bool copy
                raise InferenceError(
                    f"the model produced {int((~np.isfinite(y)).sum())} NaN/inf vertex coordinates "
                    f"in frames {a}..{b - 1}"
                    + (f" with the overrides {overrides.to_dict()}" if overrides != Overrides() else ""))
            return y

        n_frames = int(key.shape[0])
        vertices = VertexTrack(neutral, n_frames, offsets, fps=float(self.config.fps), storage=storage)
        if at_frame is not None:
            vertices.prefetch(at_frame, ahead=0)
        timings = dict(clip.timings)
        timings["decode"] = time.perf_counter() - t0
        return InferenceResult(
            vertices=vertices, template=vertices.template, fps=float(self.config.fps),
            content_logits=_ro(frames.logits[0], copy=True), key_address=_ro(key, copy=True),
            style_features=_ro(clip.style.features[0], copy=True), predicted_style_weights=_ro(predicted),
            style_weights=_ro(weights), predicted_style_scale=pred_scale, style_scale=float(scale),
            stylised_memory=_ro(stylised), generic_memory=_ro(memory, copy=True),
            retrieved=_ro(inputs.recalled[0]), generic_retrieved=_ro(generic_retrieved),
            value_address=None if value is None else _ro(value),
            overrides=overrides, timings=MappingProxyType(timings),
            closure=None if seal is None else _ro(seal))

    def infer(self, wav: np.ndarray, overrides: Overrides = Overrides(), sr: int = SAMPLE_RATE,
              *, template: np.ndarray | None = None,
              gt_vertices: np.ndarray | None = None) -> InferenceResult:
        """encode + decode in one call (``template`` as in :meth:`decode`)."""
        return self.decode(self.encode(wav, sr), overrides, template=template,
                           gt_vertices=gt_vertices)
