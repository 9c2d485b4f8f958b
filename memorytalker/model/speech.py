"""The release variant's speech encoder: transformers' HuBERT inside the model, run the release's way.

The release (``E_aud``, a copy of transformers' ``HubertForCTC`` with one change) runs

    normalised wav (1, N) --CNN--> (T50, C) at 50 Hz      (frozen in training)
        --frame rule--> (T*k, C)                          (VOCASET: linear interpolation,
                                                            align_corners=True, to T; BIWI:
                                                            last frame dropped if T50 is odd)
        --feature projection, SpecAugment (training), encoder--> (T*k, d)
        --dropout, lm_head--> CTC logits (T*k, n)          (the model's ``content_head``)

This module holds the pieces around transformers' real ``HubertModel``: building it from a
config dict, the exact CNN features of a clip of any length (:func:`cnn_features`), the frame
rule (:func:`frame_rule`, :func:`release_frame_count`), the transformer part
(:func:`transformer`, windowed for long clips) and :class:`HubertFrontEnd`, which gives the
engine and the feature cache the model's own CNN as a content backbone.
"""

from __future__ import annotations

import hashlib
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import torch
import torch.nn.functional as F

from memorytalker.backbones.base import ContentBackbone, run_chunked
from memorytalker.backbones.hubert import cnn_frames, cnn_receptive_field, group_norm_stats
from memorytalker.errors import AudioError

if TYPE_CHECKING:  # pragma: no cover
    from transformers import HubertModel
    from transformers.models.hubert.modeling_hubert import HubertFeatureEncoder

# transformers is imported in build_hubert only: a whisper-backbone model never loads it.

#: Keys of a HubertConfig dict that say nothing about the network (dropped when stored).
_NOISE_KEYS = ("_name_or_path", "transformers_version", "architectures", "id2label", "label2id",
               "dtype", "torch_dtype", "_attn_implementation_autoset")

#: Transformer window of long clips, seconds (a single pass up to this length: the release's
#: own limit is 21 s at 30 fps, where its PPE table ends).
WINDOW_SECONDS = 20.0
OVERLAP_SECONDS = 4.0
#: CNN block for long clips, 50 Hz frames (its first layer's activations are 160x larger).
CNN_BLOCK_FRAMES = 1500


def clean_hubert_config(cfg: dict[str, Any]) -> dict[str, Any]:
    """A HubertConfig dict without the bookkeeping keys (what a checkpoint stores)."""
    return {k: v for k, v in cfg.items() if k not in _NOISE_KEYS}


def build_hubert(cfg: dict[str, Any]) -> HubertModel:
    """A randomly initialised transformers ``HubertModel`` of the config dict ``cfg``."""
    from transformers import HubertConfig, HubertModel

    return HubertModel(HubertConfig(**cfg))


def receptive_field(hubert: HubertModel) -> int:
    """Samples one CNN frame sees (400 for HuBERT's 50 Hz CNN)."""
    return cnn_receptive_field(hubert.config.conv_kernel, hubert.config.conv_stride)


def conv_frames(hubert: HubertModel, num_samples: int) -> int:
    """T50: CNN output frames for ``num_samples`` samples (``n -> (n - k) // s + 1`` per layer)."""
    return cnn_frames(hubert.config.conv_kernel, hubert.config.conv_stride, num_samples)


def release_frame_count(t50: int, fps: float) -> int:
    """Mesh frames the release makes from T50 CNN frames: ``int(T50 / 50 * fps)``.

    VOCASET (30 fps): 3 s -> 89, 10 s -> 299. BIWI (25 fps): ``T50 // 2``, i.e. the CNN
    frames rounded down to even, halved.
    """
    return int(t50 / 50.0 * fps)


def frame_rule(cnn: torch.Tensor, n_frames: int, frames_per_content: int) -> torch.Tensor:
    """(B, T50, C) CNN features -> (B, n_frames * k, C), the input of the feature projection.

    k = 1 (VOCASET): linear interpolation to ``n_frames`` (``F.interpolate``, align_corners=True,
    as the release). k = 2 (BIWI): the last frame dropped when T50 is odd, then cut to
    ``2 * n_frames`` (training: the ground truth's length); a clip whose audio is shorter than
    that repeats its last CNN frame (the release would fail on the length mismatch).
    """
    if frames_per_content == 1:
        if cnn.shape[1] == n_frames:
            return cnn
        return F.interpolate(cnn.transpose(1, 2), size=n_frames, mode="linear",
                             align_corners=True).transpose(1, 2)
    if cnn.shape[1] % 2:
        cnn = cnn[:, :-1]
    want = n_frames * frames_per_content
    if cnn.shape[1] < want:
        cnn = torch.cat([cnn, cnn[:, -1:].expand(-1, want - cnn.shape[1], -1)], dim=1)
    return cnn[:, :want]


def cnn_features(hubert: HubertModel, wav: torch.Tensor, block_frames: int = CNN_BLOCK_FRAMES) -> torch.Tensor:
    """(N,) waveform (already normalised) -> (T50, C) CNN features of the whole clip.

    One plain call of transformers' feature encoder when the clip fits ``block_frames``
    (bit for bit the release's numbers). Longer clips run in blocks of output frames; the CNN
    has no padding, so every block's frames are exactly the one-pass frames, provided the
    first layer's GroupNorm (which normalises over the whole clip in time) gets the whole
    clip's statistics: they are computed first, block by block, in float64.
    """
    fe: Any = hubert.feature_extractor   # its layers' submodules: torch types them Tensor | Module
    total = conv_frames(hubert, wav.shape[-1])
    if torch.is_autocast_enabled(wav.device.type) and _gemm_ok(fe):
        return cnn_gemm(hubert, wav, block_frames, torch.get_autocast_dtype(wav.device.type))
    if total <= block_frames:
        return fe(wav[None]).transpose(1, 2)[0]
    stride = int(np.prod(hubert.config.conv_stride))
    receptive = receptive_field(hubert)
    layer0 = fe.conv_layers[0]
    norm = getattr(layer0, "layer_norm", None)
    fixed = None
    if isinstance(norm, torch.nn.GroupNorm):
        mean, var = group_norm_stats(layer0.conv, norm, wav, block_frames * stride // layer0.conv.stride[0])
        scale = (var + norm.eps).rsqrt()
        fixed = (mean.view(1, -1, 1), scale.view(1, -1, 1))
    out = []
    for a in range(0, total, block_frames):
        b = min(a + block_frames, total)
        x = wav[None, a * stride:(b - 1) * stride + receptive]
        if fixed is None:
            out.append(fe(x).transpose(1, 2)[0])
            continue
        h = layer0.conv(x[:, None])
        h = (h - fixed[0]) * fixed[1]
        if norm is not None and norm.affine:   # fixed is only set for a GroupNorm
            h = h * norm.weight.view(1, -1, 1) + norm.bias.view(1, -1, 1)
        h = layer0.activation(h)
        for layer in fe.conv_layers[1:]:
            h = layer(h)
        out.append(h.transpose(1, 2)[0])
    return torch.cat(out, 0)


def _gemm_ok(fe: HubertFeatureEncoder) -> bool:
    """The GEMM form knows HuBERT's layouts: per-channel GroupNorm on layer 0, or LayerNorm."""
    norm = getattr(fe.conv_layers[0], "layer_norm", None)
    return norm is None or isinstance(norm, torch.nn.LayerNorm) or (
        isinstance(norm, torch.nn.GroupNorm) and norm.num_groups == norm.num_channels)


def cnn_gemm(hubert: HubertModel, wav: torch.Tensor, block_frames: int = CNN_BLOCK_FRAMES,
             dtype: torch.dtype = torch.bfloat16) -> torch.Tensor:
    """The CNN as time-major matrix products in ``dtype``, (N,) -> (T50, C) float32; what
    :func:`cnn_features` runs under ``torch.autocast`` (reduced precision).

    Each conv layer is ``unfold`` (L, C*k) @ weight (C*k, O): one large GEMM that AMX/tensor
    cores run in bfloat16 (oneDNN's bf16 convolutions of these shapes are ~1.5x faster than
    float32, the GEMMs ~4x). Numbers differ from the float32 path by bfloat16 rounding only;
    the first layer's GroupNorm statistics are the whole clip's (float32), as in one pass.
    """
    fe: Any = hubert.feature_extractor   # its layers' submodules: torch types them Tensor | Module
    stride = int(np.prod(hubert.config.conv_stride))
    receptive = receptive_field(hubert)
    total = conv_frames(hubert, wav.shape[-1])
    layer0 = fe.conv_layers[0]
    norm0 = getattr(layer0, "layer_norm", None)
    stats = None
    if isinstance(norm0, torch.nn.GroupNorm) and total > block_frames:  # one block: its own statistics
        mean, var = group_norm_stats(layer0.conv, norm0, wav.float(), block_frames * stride // layer0.conv.stride[0])
        stats = (mean, (var + norm0.eps).rsqrt())
    out = []
    for a in range(0, total, block_frames):
        b = min(a + block_frames, total)
        # one block: every sample (the first GroupNorm's statistics include the samples past
        # the last whole frame, as in one call of the feature encoder)
        end = wav.shape[0] if total <= block_frames else (b - 1) * stride + receptive
        h = wav[a * stride:end, None].to(dtype)  # (n, 1) time-major
        for layer in fe.conv_layers:
            conv = layer.conv
            k, st = conv.kernel_size[0], conv.stride[0]
            n_out = (h.shape[0] - k) // st + 1
            cols = h.unfold(0, k, st).reshape(n_out, -1)                 # (L, C*k), channel-major
            w = conv.weight.reshape(conv.out_channels, -1).to(dtype)
            h = F.linear(cols, w, None if conv.bias is None else conv.bias.to(dtype))  # (L, O)
            norm = getattr(layer, "layer_norm", None)
            if isinstance(norm, torch.nn.GroupNorm):                      # per channel over time
                hf = h.float()
                if stats is None:  # row sums (fast on the time-major layout), float32
                    mean = hf.mean(0)
                    inv = ((hf * hf).mean(0) - mean * mean).clamp_(min=0.0).add_(norm.eps).rsqrt_()
                else:
                    mean, inv = stats
                h = torch.addcmul(norm.bias - mean * inv * norm.weight, hf, inv * norm.weight).to(dtype)
            elif norm is not None:                                        # LayerNorm over channels
                h = norm(h)
            h = layer.activation(h)
        out.append(h.float())
    return torch.cat(out, 0)


def transformer(hubert: HubertModel, feats: torch.Tensor, padding_mask: torch.Tensor | None = None,
                window: int | None = None) -> torch.Tensor:
    """(B, Th, C) frame-ruled CNN features -> (B, Th, d) HuBERT encoder output.

    Feature projection, SpecAugment time masking (training mode only, as transformers and the
    release do it), positional conv embedding, encoder. ``padding_mask`` (B, Th) True = pad
    becomes transformers' attention mask. Inference of a clip longer than ``window`` frames
    (batch 1, no padding) runs overlapping windows cross-faded over the overlaps (the
    release would crash on such a clip); up to ``window`` it is one pass.
    """
    attention = None if padding_mask is None else cast("torch.LongTensor", (~padding_mask).long())
    hidden = hubert.feature_projection(feats)
    if hidden.shape[1] >= hubert.config.mask_time_length:  # transformers refuses shorter clips
        hidden = hubert._mask_hidden_states(hidden, attention_mask=attention)
    th = hidden.shape[1]
    if window is None or th <= window or hubert.training or padding_mask is not None or hidden.shape[0] != 1:
        return hubert.encoder(hidden, attention_mask=attention).last_hidden_state
    overlap = max(1, window // 5)
    return run_chunked(th, window, overlap,
                       lambda s, e: hubert.encoder(hidden[:, s:e]).last_hidden_state[0])[None]


class HubertFrontEnd(ContentBackbone):
    """The release model's own CNN as a content backbone: what the engine and the feature
    cache read from a clip. ``hidden_states`` gives (T50, C) CNN features of a waveform that
    is normalised first (:func:`memorytalker.media.audio.normalise_waveform`, done by the
    caller, see ``memorytalker.model.frontend``); the transformer runs in the model.
    """

    name = "hubert-cnn"
    rate = 50.0

    def __init__(self, hubert: HubertModel) -> None:
        self.module = hubert.feature_extractor
        self.hubert = hubert
        self.hidden_dim = int(hubert.config.conv_dim[-1])
        h = hashlib.sha256()
        for k, v in sorted(self.module.state_dict().items()):
            h.update(k.encode())
            h.update(v.detach().cpu().contiguous().numpy().tobytes())
        self.sha256 = h.hexdigest()
        self.min_samples = receptive_field(hubert)

    def _hidden_states(self, wav: np.ndarray) -> torch.Tensor:
        if wav.shape[0] < self.min_samples:
            raise AudioError(f"audio of {wav.shape[0]} samples is shorter than the "
                             f"{self.min_samples} samples HuBERT's CNN needs for one frame")
        device = self.hubert.feature_projection.projection.weight.device
        return cnn_features(self.hubert, torch.from_numpy(wav).to(device))

    def num_frames(self, num_samples: int) -> int:
        return conv_frames(self.hubert, num_samples)

    def describe(self) -> dict[str, Any]:
        d = super().describe()
        d["mode"] = "release-cnn"
        return d

