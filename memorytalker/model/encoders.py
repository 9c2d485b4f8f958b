"""Motion encoder E_m (vertex offsets -> memory channels) and style encoder E_s (log-mel)."""

from __future__ import annotations

from typing import cast

import torch
import torch.nn.functional as F
from torch import nn

from memorytalker.config import StyleEncoderConfig


class MotionEncoder(nn.Module):
    """E_m: per-frame Linear(3V -> c) on (vertices - template), (B, T, V, 3) -> (B, T, c).

    No bias by default: E_m(a * x) = a * E_m(x), so a memory row scaled by a style weight looks
    to the decoder like proportionally larger (or smaller) motion, which is what stylisation
    means. The release's E_m has a bias (``bias=True``).
    """

    def __init__(self, n_vertices: int, channels: int, bias: bool = False) -> None:
        super().__init__()
        self.proj = nn.Linear(3 * n_vertices, channels, bias=bias)

    def forward(self, offsets: torch.Tensor) -> torch.Tensor:
        b, t = offsets.shape[:2]
        return self.proj(offsets.reshape(b, t, -1))


class _ConvBlock(nn.Module):
    def __init__(self, channels: int, stride: int, dropout: float) -> None:
        super().__init__()
        self.conv1 = nn.Conv1d(channels, channels, 3, padding=1)
        self.conv2 = nn.Conv1d(channels, channels, 3, padding=1, stride=stride)
        self.stride = stride
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv2(self.dropout(F.relu(self.conv1(F.relu(x)))))
        if self.stride > 1:
            x = F.avg_pool1d(x, self.stride, ceil_mode=True)
        return x[..., : y.shape[-1]] + y


class _DenseBlock(nn.Module):
    def __init__(self, channels: int, dropout: float) -> None:
        super().__init__()
        self.fc1 = nn.Linear(channels, channels)
        self.fc2 = nn.Linear(channels, channels)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.fc2(self.dropout(F.relu(self.fc1(F.relu(x)))))


ACTIVE_DB = 35.0
"""Active speech: mel frames within this many dB of the clip's loudest frame."""
LEVEL_REF_DB = -35.0
"""Typical active level of the log-mel (dB): the normalised input keeps the usual value range."""
N_STATISTICS = 3
TYPICAL_RATE = 13.0
"""Phones per second assumed when no content is given (a live stream's style window)."""


def mel_statistics(mel: torch.Tensor, lengths: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(level, tilt) of each clip's active speech, dB, (B,) each, from the log-mel (B, F, n_mels).

    Frame energy ``e_t = 10 log10(mean_bins 10^(mel/10))``; active frames are the valid ones
    within ``ACTIVE_DB`` of the loudest. ``level`` is the mean active ``e_t`` (the recording
    level, which the corpus ties to loudness); ``tilt`` the mean active difference between the
    upper (bins >= 5/8 of the range, ~2.5-8 kHz) and the lower (bins 1/16..5/16, ~0.2-1 kHz)
    bands (brighter = more vocal effort; it survives a change of recording level).
    """
    with torch.no_grad():
        b, f, n = mel.shape
        valid = torch.ones(b, f, dtype=torch.bool, device=mel.device)
        if lengths is not None:
            valid = torch.arange(f, device=mel.device)[None] < lengths[:, None]
        energy = 10.0 * torch.log10(torch.mean(10.0 ** (mel / 10.0), dim=-1) + 1e-12)  # (B, F)
        peak = torch.where(valid, energy, torch.full_like(energy, -1e9)).amax(1, keepdim=True)
        active = valid & (energy >= peak - ACTIVE_DB)
        count = active.sum(1).clamp(min=1)
        level = (energy * active).sum(1) / count
        hi = mel[..., (5 * n) // 8:].mean(-1)
        lo = mel[..., n // 16:(5 * n) // 16].mean(-1)
        tilt = ((hi - lo) * active).sum(1) / count
    return level, tilt


def phone_rate(logits: torch.Tensor, mask: torch.Tensor | None = None, fps: float = 30.0) -> torch.Tensor:
    """Phones per second of speech, (B,), from content logits (B, T, n) of a phone head (slot 0
    = silence): argmax segments that are not silence, per second of non-silent frames."""
    with torch.no_grad():
        lab = logits.argmax(-1)
        valid = torch.ones_like(lab, dtype=torch.bool) if mask is None else mask.bool()
        speech = valid & (lab != 0)
        starts = speech.clone()
        starts[:, 1:] &= (lab[:, 1:] != lab[:, :-1]) | ~speech[:, :-1]
        frames = speech.sum(1).clamp(min=1).float()
        return starts.sum(1).float() / (frames / fps)


class StyleEncoder(nn.Module):
    """AdaIN-VC-like speaker encoder: log-mel (B, F, n_mels) -> style features f_s (B, n).

    Conv bank (kernels 1..K) -> 1x1 conv -> residual conv blocks (stride 2 on alternate
    blocks) -> masked global average pool -> residual dense blocks -> Linear -> embedding ->
    Linear(embedding -> n).

    With ``cfg.statistics`` the network sees the mel with the clip's active level removed
    (spectral shape, whatever the recording gain) and three explicit statistics enter f_s
    through a linear map (zero-initialised): the level and effort tilt of
    :func:`mel_statistics` and the phone rate of :func:`phone_rate` (``TYPICAL_RATE`` when
    not given), so
    loudness and rate reach the style weights directly and robustly across microphones.
    """

    def __init__(self, cfg: StyleEncoderConfig, n_slots: int) -> None:
        super().__init__()
        self.cfg = cfg
        self.bank = nn.ModuleList(
            nn.Conv1d(cfg.n_mels, cfg.bank_channels, k) for k in range(1, cfg.bank_size + 1))
        self.mix = nn.Conv1d(cfg.n_mels + cfg.bank_size * cfg.bank_channels, cfg.channels, 1)
        self.blocks = nn.ModuleList(
            _ConvBlock(cfg.channels, 2 if i % 2 == 1 else 1, cfg.dropout)
            for i in range(cfg.n_conv_blocks))
        self.dense = nn.ModuleList(_DenseBlock(cfg.channels, cfg.dropout) for _ in range(cfg.n_dense_blocks))
        self.embed = nn.Linear(cfg.channels, cfg.embedding)
        self.to_slots = nn.Linear(cfg.embedding, n_slots)
        if cfg.statistics:
            self.stats = nn.Linear(N_STATISTICS, n_slots)
            nn.init.zeros_(self.stats.weight)
            nn.init.zeros_(self.stats.bias)

    def statistics(self, mel: torch.Tensor, lengths: torch.Tensor | None = None,
                   rate: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 3) normalised statistics: (level + 35) / 10, tilt / 10, rate / 10."""
        level, tilt = mel_statistics(mel, lengths)
        rate = torch.full_like(level, TYPICAL_RATE) if rate is None else rate.to(level.dtype)
        return torch.stack([(level - LEVEL_REF_DB) / 10.0, tilt / 10.0, rate / 10.0], dim=-1)

    def forward(self, mel: torch.Tensor, lengths: torch.Tensor | None = None,
                rate: torch.Tensor | None = None) -> torch.Tensor:
        """mel (B, F, n_mels) in dB, lengths (B,) valid mel frames, rate (B,) phones/s (used
        with ``cfg.statistics``) -> f_s (B, n)."""
        stats = None
        if self.cfg.statistics:
            stats = self.statistics(mel, lengths, rate)
            level = stats[:, 0] * 10.0 + LEVEL_REF_DB
            # floored 55 dB under the level: silence looks the same whatever the gain
            mel = torch.clamp(mel - (level - LEVEL_REF_DB)[:, None, None], min=LEVEL_REF_DB - 55.0)
        x = mel.transpose(1, 2)  # (B, n_mels, F)
        # A fixed dB offset, not per-utterance statistics: without cfg.statistics the absolute
        # level (loudness, a style cue) stays in the input.
        x = (x + 40.0) / 40.0
        feats = [x]
        for k, conv in enumerate(self.bank, start=1):
            left, right = (k - 1) // 2, k // 2
            feats.append(F.relu(conv(F.pad(x, (left, right), mode="replicate"))))
        h = self.mix(torch.cat(feats, dim=1))
        for block in self.blocks:
            h = block(h)
        if lengths is None:
            pooled = h.mean(dim=-1)
        else:
            scale = mel.shape[1] / h.shape[-1]
            valid = torch.clamp(torch.ceil(lengths.float() / scale), min=1)
            mask = torch.arange(h.shape[-1], device=h.device)[None, :] < valid[:, None]
            pooled = (h * mask[:, None, :]).sum(-1) / valid[:, None]
        for block in self.dense:
            pooled = block(pooled)
        f_s = self.to_slots(F.relu(self.embed(pooled)))
        return f_s if stats is None else f_s + self.stats(stats)


def _same_pad(x: torch.Tensor, conv: nn.Conv1d) -> torch.Tensor:
    """AdaIN-VC's "same" convolution: reflect-pad (k//2, k//2) (odd k) or (k//2, k//2 - 1) (even k)."""
    k = conv.kernel_size[0]
    return conv(F.pad(x, (k // 2, k // 2 - 1) if k % 2 == 0 else (k // 2, k // 2), mode="reflect"))


class SpeakerEncoder(nn.Module):
    """The release's style encoder: AdaIN-VC's speaker encoder + ``to_style_emb``, (B, F, n_mels) dB -> f_s (B, n).

    Conv bank (kernels 1..K, ReLU; outputs concatenated *before* the input) -> 1x1 conv + ReLU
    -> conv blocks ``y = ReLU(conv2(ReLU(conv1(out))))``, ``conv2`` striding 2 on alternate
    blocks, ``out = y + avg_pool(out)`` -> global average over time -> dense blocks
    ``out = out + ReLU(L2(ReLU(L1(out))))`` -> ``output_layer`` (-> embedding) ->
    ``to_slots`` (the release's ``to_style_emb``). Every convolution is reflect-padded
    "same" (:func:`_same_pad`); no input normalisation (the release feeds its dB mel as is).
    Parameter names follow the release's ``style_encoder.audio_encoder.*``.
    """

    def __init__(self, cfg: StyleEncoderConfig, n_slots: int) -> None:
        super().__init__()
        self.cfg = cfg
        h, k = cfg.channels, cfg.kernel
        self.conv_bank = nn.ModuleList(
            nn.Conv1d(cfg.n_mels, cfg.bank_channels, i) for i in range(1, cfg.bank_size + 1))
        self.in_conv_layer = nn.Conv1d(cfg.n_mels + cfg.bank_size * cfg.bank_channels, h, 1)
        self.strides = [2 if i % 2 == 1 else 1 for i in range(cfg.n_conv_blocks)]
        self.first_conv_layers = nn.ModuleList(nn.Conv1d(h, h, k) for _ in self.strides)
        self.second_conv_layers = nn.ModuleList(nn.Conv1d(h, h, k, stride=s) for s in self.strides)
        self.first_dense_layers = nn.ModuleList(nn.Linear(h, h) for _ in range(cfg.n_dense_blocks))
        self.second_dense_layers = nn.ModuleList(nn.Linear(h, h) for _ in range(cfg.n_dense_blocks))
        self.output_layer = nn.Linear(h, cfg.embedding)
        self.to_slots = nn.Linear(cfg.embedding, n_slots)
        self.dropout = nn.Dropout(cfg.dropout)

    def forward(self, mel: torch.Tensor, lengths: torch.Tensor | None = None) -> torch.Tensor:
        """mel (B, F, n_mels) dB, lengths (B,) valid mel frames (None: all) -> f_s (B, n)."""
        x = mel.transpose(1, 2)  # (B, n_mels, F)
        convs = cast("list[nn.Conv1d]", self.conv_bank)   # nn.ModuleList iterates as nn.Module
        firsts = cast("list[nn.Conv1d]", self.first_conv_layers)
        seconds = cast("list[nn.Conv1d]", self.second_conv_layers)
        out = torch.cat([F.relu(_same_pad(x, conv)) for conv in convs] + [x], dim=1)
        out = F.relu(_same_pad(out, self.in_conv_layer))
        for conv1, conv2, stride in zip(firsts, seconds, self.strides, strict=True):
            y = self.dropout(F.relu(_same_pad(out, conv1)))
            y = self.dropout(F.relu(_same_pad(y, conv2)))
            if stride > 1:
                out = F.avg_pool1d(out, stride, ceil_mode=True)
            out = y + out
        if lengths is None:
            pooled = out.mean(dim=-1)
        else:  # padded batches: average over each item's own frames
            scale = mel.shape[1] / out.shape[-1]
            valid = torch.clamp(torch.ceil(lengths.float() / scale), min=1)
            mask = torch.arange(out.shape[-1], device=out.device)[None, :] < valid[:, None]
            pooled = (out * mask[:, None, :]).sum(-1) / valid[:, None]
        for fc1, fc2 in zip(self.first_dense_layers, self.second_dense_layers, strict=True):
            pooled = pooled + self.dropout(F.relu(fc2(self.dropout(F.relu(fc1(pooled))))))
        return self.to_slots(self.output_layer(pooled))
