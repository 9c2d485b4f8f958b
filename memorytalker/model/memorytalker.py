"""The MemoryTalker network, split so that each part can be cached or re-run on its own.

    content(hidden)            -> ContentOutput  (logits, key address, text features)
    mesh_rate(content)         -> ContentOutput  at the mesh frame rate (BIWI: 2 -> 1)
    style(mel)                 -> StyleOutput    (f_s, predicted scale)
    style_weights(style, ...)  -> w_s (B, n) with overrides
    decode(content, weights)   -> vertices offsets + retrieved features
        = decoder_inputs (per frame) -> decoder_states (windows of long clips) -> head_input -> decoder.head

``cfg.variant`` picks the parts that differ between this project's compact model and the
authors' release (``memorytalker.config.VARIANTS``): with "release" the HuBERT runs inside the
model (``self.hubert``, transformers' ``HubertModel``; ``content`` then reads its frame-ruled
CNN features, see ``memorytalker.model.speech``), the content head is the release's CTC
``lm_head`` (with its dropout), BIWI's 50 Hz content is linearly interpolated to the mesh
rate instead of averaged, and the style encoder is the release's AdaIN-VC speaker encoder.
Everything else is the same code for both, the remaining differences are config values.

Training losses are computed in ``memorytalker.training.objectives`` from these parts; inference uses them
through ``memorytalker.model.inference.Engine``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import nn

from memorytalker.config import ModelConfig
from memorytalker.errors import CheckpointError
from memorytalker.model.decoder import (
    MotionDecoder,
    PeriodicPositionalEncoding,
    alignment_mask,
    window_plan,
    window_weights,
)
from memorytalker.model.encoders import MotionEncoder, SpeakerEncoder, StyleEncoder, phone_rate
from memorytalker.model.memory import MotionMemory
from memorytalker.model.speech import WINDOW_SECONDS, build_hubert, transformer

if TYPE_CHECKING:
    from transformers import HubertModel

LOG_GAIN_BOUND = math.log(4.0)  # scale_gain "log": the predicted scale stays within [1/4, 4]


@dataclass
class ContentOutput:
    logits: torch.Tensor        # (B, T*k, n) content logits ("text representation")
    key_address: torch.Tensor   # (B, T*k, n)
    text_features: torch.Tensor  # (B, T*k, c) f_txt = Linear(n -> c)(logits)

    def at_mesh_rate(self, k: int) -> ContentOutput:
        """Average each group of ``k`` content frames into one mesh frame, (B, T, ...)."""
        if k == 1:
            return self

        def pool(x: torch.Tensor) -> torch.Tensor:
            b, tk, d = x.shape
            return x.reshape(b, tk // k, k, d).mean(2)

        return ContentOutput(pool(self.logits), pool(self.key_address), pool(self.text_features))


@dataclass
class StyleOutput:
    features: torch.Tensor      # (B, n) f_s
    scale: torch.Tensor         # (B,) predicted scalar scale(f_s)


@dataclass
class DecoderInputs:
    """What the decoder reads, per frame; :meth:`MemoryTalker.queries` fuses a span of it."""

    frame_text: torch.Tensor    # (B, T, c) text features at the mesh rate (fused with the recall)
    text: torch.Tensor          # (B, T*k, c) text features: what the cross-attention reads
    recalled: torch.Tensor      # (B, T, c) recalled memory features
    first_frame: int = 0        # clip frame of row 0 (the PPE's count)


@dataclass
class DecodeOutput:
    offsets: torch.Tensor | None  # (B, T, V, 3) metres, added to the template (None: head=False)
    retrieved: torch.Tensor     # (B, T, c) recalled memory features fed to the decoder
    features: torch.Tensor | None = None  # (B, T, c) what the linear vertex head reads (head=False)


class MemoryTalker(nn.Module):
    """Content head + motion memory + motion/style encoders + decoder."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        n, c = cfg.n_slots, cfg.channels
        release = cfg.variant == "release"
        self.hubert: HubertModel | None = None
        self.content_dropout: nn.Dropout | None = None
        hidden_dim = cfg.backbone.hidden_dim
        if release:
            if not cfg.backbone.hubert:
                raise CheckpointError("model.variant 'release' needs backbone.hubert (the HuBERT config)")
            hubert = build_hubert(cfg.backbone.hubert)
            self.hubert = hubert
            self.content_dropout = nn.Dropout(hubert.config.final_dropout)
            hidden_dim = hubert.config.hidden_size
        self.content_head = nn.Linear(hidden_dim, n)
        self.text_proj = nn.Linear(n, c)
        self.memory = MotionMemory(n, c, cfg.kappa, cfg.key_kappa)
        self.motion_encoder = MotionEncoder(cfg.n_vertices, c, bias=cfg.motion_bias)
        self.style_encoder = (SpeakerEncoder if release else StyleEncoder)(cfg.style, n)
        self.scale_head = nn.Linear(n, 1, bias=False)
        p = cfg.style.projection
        self.style_projection = nn.Sequential(nn.Linear(n, p), nn.ReLU(), nn.Linear(p, p))
        self.fuse = nn.Linear(2 * c, c)
        self.ppe = PeriodicPositionalEncoding(c, cfg.period, cfg.ppe_dropout)
        self.decoder = MotionDecoder(c, cfg.heads, cfg.ffn, cfg.layers, cfg.dropout, cfg.n_vertices)
        # cfg.memory_skip: the recalled memory, projected, added to the states the head reads
        self.memory_skip = nn.Linear(c, c, bias=False) if cfg.memory_skip else None
        if release:  # the release's initialisation (only matters when training from scratch)
            nn.init.xavier_normal_(self.memory.memory)
            nn.init.xavier_uniform_(self.motion_encoder.proj.weight)

    @property
    def input_dim(self) -> int:
        """Width of the features ``content`` reads: the backbone's hidden size, or for the
        release variant the HuBERT CNN's channels."""
        if self.hubert is not None:
            return int(self.hubert.config.conv_dim[-1])
        return int(self.content_head.in_features)

    # -- content -------------------------------------------------------------------------
    def content(self, hidden: torch.Tensor, padding_mask: torch.Tensor | None = None) -> ContentOutput:
        """hidden (B, T*k, d) backbone features at k x the mesh fps -> ContentOutput (B, T*k, ...).

        Release variant: ``hidden`` are HuBERT CNN features after the release's frame rule
        (B, T*k, C); the HuBERT transformer and the CTC head run here (so that fine-tuning
        trains them). ``padding_mask`` (B, T*k) True = padding, for HuBERT's attention.
        """
        if self.hubert is not None and self.content_dropout is not None:   # the release variant has both

            rate = self.cfg.fps * self.cfg.frames_per_content
            hidden = transformer(self.hubert, hidden, padding_mask, window=int(WINDOW_SECONDS * rate))
            hidden = self.content_dropout(hidden)
            with torch.autocast(hidden.device.type, enabled=False):  # keys in float32 (softmax(16 x))
                logits = self.content_head(hidden.float())
                return ContentOutput(logits, self.memory.key_address(logits), self.text_proj(logits))
        logits = self.content_head(hidden)
        return ContentOutput(logits, self.memory.key_address(logits), self.text_proj(logits))

    def mesh_rate(self, content: ContentOutput) -> ContentOutput:
        """The content at the mesh frame rate, (B, T, ...) from (B, T*k, ...).

        k = 1: ``content`` itself. Compact variant: each group of k frames averaged. Release
        variant: logits and text features linearly interpolated (align_corners=True) to T
        frames, the key address recomputed from the interpolated logits (the release's BIWI
        path).
        """
        k = self.cfg.frames_per_content
        if k == 1:
            return content
        if self.hubert is None:
            return content.at_mesh_rate(k)
        t = content.logits.shape[1] // k

        def interp(x: torch.Tensor) -> torch.Tensor:
            return torch.nn.functional.interpolate(x.transpose(1, 2), size=t, mode="linear",
                                                   align_corners=True).transpose(1, 2)

        logits = interp(content.logits)
        return ContentOutput(logits, self.memory.key_address(logits), interp(content.text_features))

    # -- style ---------------------------------------------------------------------------
    def style(self, mel: torch.Tensor, lengths: torch.Tensor | None = None,
              content: ContentOutput | None = None, frame_mask: torch.Tensor | None = None) -> StyleOutput:
        """mel (B, F, 80) dB -> f_s (B, n) and the predicted scale (B,). With
        ``cfg.style.statistics`` the clip's ``content`` (and its (B, T) valid-frame mask)
        gives the style encoder the phone rate."""
        if getattr(self.cfg.style, "statistics", False) and self.cfg.variant != "release":
            rate = None if content is None else phone_rate(self.mesh_rate(content).logits, frame_mask, self.cfg.fps)
            f_s = self.style_encoder(mel, lengths, rate)
        else:
            f_s = self.style_encoder(mel, lengths)
        return StyleOutput(f_s, self.scale_of(f_s))

    def scale_of(self, f_s: torch.Tensor) -> torch.Tensor:
        """The predicted scalar scale (B,) of style features f_s (B, n): ``scale_head(f_s)``
        (``cfg.scale_gain`` "linear", the paper's), or "log": ``exp(B tanh(scale_head(f_s) / B))``
        with B = log 4, a gain centred on 1 (scale_head 0 -> 1) and kept within [1/4, 4]."""
        h = self.scale_head(f_s).squeeze(-1)
        if self.cfg.scale_gain == "log":
            return torch.exp(LOG_GAIN_BOUND * torch.tanh(h / LOG_GAIN_BOUND))
        return h

    @staticmethod
    def style_weights(style: StyleOutput, scale: torch.Tensor | float | None = None) -> torch.Tensor:
        """w_s = sigmoid(f_s) * scale, (B, n); ``scale`` overrides the predicted scalar."""
        s = style.scale if scale is None else torch.as_tensor(scale, dtype=style.features.dtype)
        if s.dim() == 0:
            s = s.expand(style.features.shape[0])
        return torch.sigmoid(style.features) * s.unsqueeze(-1)

    # -- decode --------------------------------------------------------------------------
    def decode(self, content: ContentOutput, weights: torch.Tensor | None = None,
               padding_mask: torch.Tensor | None = None,
               recalled: torch.Tensor | None = None,
               text_keep: torch.Tensor | None = None,
               first_frame: int = 0, rows: slice | None = None, head: bool = True) -> DecodeOutput:
        """Stylise the memory with ``weights`` (B, n) (None = generic stage-1 memory), recall
        with the key address and decode. ``recalled`` (B, T, c) replaces the recall (the
        teacher-forced branch passes E_m(gt) here). The memory is detached: it is trained
        only by the memory and alignment losses.

        A live stream decodes a window of a longer clip: ``first_frame`` is the clip frame
        of its first row (for the periodic positional code) and ``rows`` the frames whose
        offsets it needs (``offsets`` is then (B, len(rows), V, 3); ``retrieved`` stays
        (B, T, c)). ``head=False`` stops before the linear vertex head and returns its input
        features (training evaluates the head's losses in a motion basis without building
        (B, T, V, 3) tensors: ``memorytalker.training.motion_space``)."""
        inputs = self.decoder_inputs(content, weights, recalled, text_keep, first_frame)
        b, t = inputs.recalled.shape[:2]
        states = self.decoder_states(inputs, padding_mask)
        span = slice(0, t) if rows is None else rows
        states = self.head_input(states if rows is None else states[:, rows], inputs, span)
        if not head:
            return DecodeOutput(None, inputs.recalled, states)
        out = self.decoder.head(states)
        return DecodeOutput(out.reshape(b, out.shape[1], -1, 3), inputs.recalled)

    def head_input(self, states: torch.Tensor, inputs: DecoderInputs, frames: slice) -> torch.Tensor:
        """What the linear vertex head reads for the decoder ``states`` (B, F, c) of the clip
        frames ``frames`` (a slice of F frames), (B, F, c): the states themselves, or with
        ``cfg.memory_skip`` states + P recalled (P = ``memory_skip``, Linear(c -> c)): the
        recalled (stylised) memory of those frames past the decoder's LayerNorms, so that
        this part of the offsets is linear in the style weights. (The head's output lives in
        the face's few motion dimensions, so one Linear(c -> 3V) serves both parts: no second
        5 MB head.)"""
        if self.memory_skip is None:
            return states
        return states + self.memory_skip(inputs.recalled[:, frames])

    def decoder_inputs(self, content: ContentOutput, weights: torch.Tensor | None = None,
                       recalled: torch.Tensor | None = None,
                       text_keep: torch.Tensor | None = None,
                       first_frame: int = 0) -> DecoderInputs:
        """Everything before the transformer (per frame, cheap): stylise + recall; the fusion
        with the text features and the PPE run per decoder window (:meth:`queries`). See
        :meth:`decode` for the arguments."""
        frames = self.mesh_rate(content)  # decoder queries at T
        if recalled is None:
            if self.cfg.no_memory:
                recalled = torch.zeros_like(frames.text_features)
            else:
                memory = self.memory.memory.detach()
                if weights is not None:
                    memory = MotionMemory.stylise(memory, weights)
                recalled = MotionMemory.recall(frames.key_address, memory)
        text, text_full = frames.text_features, content.text_features
        if text_keep is not None:  # (B,) 0/1: training-time text dropout (config.text_dropout)
            text = text * text_keep[:, None, None]
            text_full = text_full * text_keep[:, None, None]
        return DecoderInputs(text, text_full, recalled, int(first_frame))

    def queries(self, inputs: DecoderInputs, start: int, end: int) -> torch.Tensor:
        """The decoder's queries (B, end - start, c) of frames ``start..end-1``: text + recalled
        memory, fused, plus the PPE of their clip frames."""
        x = torch.cat([inputs.frame_text[:, start:end], inputs.recalled[:, start:end]], dim=-1)
        return self.ppe(self.fuse(x), inputs.first_frame + start)

    def decoder_states(self, inputs: DecoderInputs, padding_mask: torch.Tensor | None = None,
                       frames: tuple[int, int] | None = None,
                       cache: dict[int, torch.Tensor] | None = None) -> torch.Tensor:
        """Decoder states (B, b - a, c) of frames ``frames = (a, b)`` (default: all T).

        Up to ``cfg.max_frames`` frames (or with a padding mask) the clip is one pass. Longer
        clips run in overlapping windows (:func:`~memorytalker.model.decoder.window_plan`:
        starts on multiples of the PPE period, so every window sees the same positional code)
        whose states are linearly cross-faded; self-attention costs O(window^2) per window
        instead of O(T^2). Only the windows overlapping ``frames`` run (their queries too), and
        every frame is blended with the same arithmetic whatever ``frames`` is, so a part is bit
        for bit the same as that part of the whole. ``cache`` (a dict) keeps window states
        between calls.
        """
        text = inputs.text
        t = inputs.recalled.shape[1]
        device = text.device
        a, b = (0, t) if frames is None else (int(frames[0]), int(frames[1]))
        if not 0 <= a < b <= t:
            raise ValueError(f"frames {frames} outside the clip's {t} frames")
        k = self.cfg.frames_per_content
        plan, overlap = window_plan(t, self.cfg.max_frames, self.cfg.period)
        if padding_mask is not None:
            plan = [(0, t)]
        out: torch.Tensor | None = None
        norm: torch.Tensor | None = None
        for i, (s, e) in enumerate(plan):
            if e <= a or s >= b:
                continue
            y = None if cache is None else cache.get(i)
            if y is None:
                span = slice(s * k, e * k)
                mask = alignment_mask(e - s, (e - s) * k, k, device=device)
                pad = None if padding_mask is None else padding_mask[:, s:e]
                y = self.decoder.states(self.queries(inputs, s, e), text[:, span], mask, pad)
                if cache is not None:
                    cache[i] = y
            if len(plan) == 1:
                return y if (a, b) == (0, t) else y[:, a:b]
            if out is None or norm is None:
                out = torch.zeros(y.shape[0], b - a, y.shape[-1], device=device, dtype=y.dtype)
                norm = torch.zeros(b - a, device=device)
            w = window_weights(plan, i, overlap, t, device=device)
            lo, hi = max(s, a), min(e, b)
            out[:, lo - a:hi - a] += y[:, lo - s:hi - s] * w[lo - s:hi - s, None]
            norm[lo - a:hi - a] += w[lo - s:hi - s]
        assert out is not None and norm is not None  # the plan's windows cover frames a..b
        return out / norm[None, :, None]

    def set_identity_style(self) -> None:
        """Style weights exactly 1 for every clip: the generic memory, as a release stage-1 model
        (which has no style encoder) computes it. f_s = 32 for every slot (``to_slots`` weights 0,
        bias 32; sigmoid(32) is 1.0 in float32) and scale = sum_j f_s / (32 n) = 1 (scale_gain "log":
        scale_head 0, exp(0) = 1)."""
        n = self.cfg.n_slots
        with torch.no_grad():
            self.style_encoder.to_slots.weight.zero_()
            self.style_encoder.to_slots.bias.fill_(32.0)
            self.scale_head.weight.fill_(0.0 if self.cfg.scale_gain == "log" else 1.0 / (32.0 * n))

    def reset_style(self) -> None:
        """Fresh PyTorch-default initialisation of the style encoder, scale head and projection."""
        for part in (self.style_encoder, self.scale_head, self.style_projection):
            for module in part.modules():
                if hasattr(module, "reset_parameters"):
                    module.reset_parameters()  # type: ignore[operator]  # nn.Module.__getattr__ types it Tensor

    def encode_motion(self, offsets: torch.Tensor) -> torch.Tensor:
        """E_m: (B, T, V, 3) ground-truth offsets -> (B, T, c)."""
        return self.motion_encoder(offsets)

    def parameter_counts(self) -> dict[str, int]:
        """Parameters per component (for the benchmark and the model card)."""
        parts: dict[str, list[nn.Module]] = {
            **({"hubert": [self.hubert]} if self.hubert is not None else {}),
            "content_head": [self.content_head, self.text_proj],
            "memory": [self.memory],
            "motion_encoder": [self.motion_encoder],
            "style_encoder": [self.style_encoder, self.scale_head, self.style_projection],
            "decoder": [self.fuse, self.decoder] + ([self.memory_skip] if self.memory_skip is not None else []),
        }
        return {k: sum(p.numel() for m in mods for p in m.parameters()) for k, mods in parts.items()}
