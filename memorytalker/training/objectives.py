"""The training objectives as ``torch.nn.Module``s, so that DistributedDataParallel wraps one
forward: step 0 (phone head), stage 1 (memorizing) and stage 2 (animating).

Each ``forward(batch)`` takes a :class:`memorytalker.training.train.Batch` and returns
``(loss, {name: float})``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn

from memorytalker.config import TrainConfig
from memorytalker.training import losses

if TYPE_CHECKING:  # pragma: no cover
    from memorytalker.training.train import Batch

__all__ = ["PhoneHeadObjective", "Stage1Objective", "Stage2Objective", "index_tensor"]


def index_tensor(indices) -> torch.Tensor:
    """(K,) int64 tensor of vertex indices, copied: the face asset's arrays are read-only and
    ``torch.as_tensor`` on them warns "The given NumPy array is not writable" (every run)."""
    return torch.tensor(np.array(indices, dtype=np.int64))


def content_padding(batch: Batch, k: int) -> torch.Tensor | None:
    """(B, T*k) True = padded content frame, or None for a batch without padding."""
    if bool(batch.mask.all()):
        return None
    return (~batch.mask).repeat_interleave(k, dim=1)


class PhoneHeadObjective(nn.Module):
    """Step 0: frame cross-entropy of the content head on phone labels."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, batch: Batch):
        logits = self.model.content_head(batch.hidden)
        k = self.model.cfg.frames_per_content
        if k > 1:
            logits = logits.reshape(logits.shape[0], -1, k, logits.shape[-1]).mean(2)
        loss = torch.nn.functional.cross_entropy(logits.transpose(1, 2), batch.phones, ignore_index=-100)
        valid = batch.phones != -100
        acc = ((logits.argmax(-1) == batch.phones) & valid).sum().float() / valid.sum().clamp(min=1)
        return loss, {"phone_ce": float(loss.detach()), "phone_acc": float(acc)}


class Stage1Objective(nn.Module):
    def __init__(self, model, tc: TrainConfig):
        super().__init__()
        self.model = model
        self.tc = tc

    def forward(self, batch: Batch):
        m = self.model
        content = m.content(batch.hidden, content_padding(batch, m.cfg.frames_per_content))
        keep = None
        if m.cfg.text_dropout > 0:
            keep = (torch.rand(batch.hidden.shape[0], device=batch.hidden.device) >= m.cfg.text_dropout).float()
        out = m.decode(content, None, padding_mask=~batch.mask, text_keep=keep)
        pred, gt = out.offsets, batch.offsets
        weights = {"mse": self.tc.weight_mse, "vel": self.tc.weight_vel,
                   "mem": self.tc.weight_mem, "align": self.tc.weight_align}
        if m.cfg.no_memory:
            total = self.tc.weight_mse * losses.mse_loss(pred, gt, batch.mask) + \
                self.tc.weight_vel * losses.velocity_loss(pred, gt, batch.mask)
            return total, {"total": float(total)}
        f_m = m.encode_motion(gt)
        scores = m.memory.value_scores(f_m)
        value = torch.softmax(scores, dim=-1)
        f_val = m.memory.recall(value, m.memory.memory)
        teacher = None
        if m.cfg.teacher_forcing:
            teacher = m.decode(content, padding_mask=~batch.mask, recalled=f_m).offsets
        frames = m.mesh_rate(content)
        reduction = "mean"
        if self.tc.align == "release":
            # The release: KL(K_txt.detach() || V_m) with kl_div's "batchmean" (summed over
            # frames and slots, mean over the batch): only the memory learns from it.
            align = dict(value_address=frames.key_address, key_logits=scores)
            reduction = "batchmean"
        elif m.cfg.head == "phone":
            # The phone head is fixed (slot k = phone k): align the memory to it instead,
            # KL(K.detach() || V), so that slot k comes to hold the motion of phone k.
            align = dict(key_address=value, value_address=frames.key_address)
        else:  # this project's motion head: text keys learn to point where the motion points
            align = dict(value_address=value, key_logits=m.memory.key_kappa * frames.logits)
        total, parts = losses.total_stage1_loss(
            pred, gt, motion_features=f_m, recalled_value=f_val, teacher_pred=teacher,
            mask=batch.mask, weights=weights, align_reduction=reduction, **align)
        return total, parts


class Stage2Objective(nn.Module):
    def __init__(self, model, tc: TrainConfig, lip_indices):
        super().__init__()
        self.model = model
        self.tc = tc
        self.register_buffer("lips", index_tensor(lip_indices))

    def forward(self, batch: Batch, n_triplets: int):
        m = self.model
        style = m.style(batch.mel, batch.mel_lengths)
        w = m.style_weights(style)
        with torch.no_grad():
            content = m.content(batch.hidden, content_padding(batch, m.cfg.frames_per_content))
        pred = m.decode(content, w, padding_mask=~batch.mask).offsets
        proj = m.style_projection(style.features)
        a, p, n = proj[:n_triplets], proj[n_triplets:2 * n_triplets], proj[2 * n_triplets:3 * n_triplets]
        total, parts = losses.total_stage2_loss(
            pred, batch.offsets, lip_indices=self.lips, style_triplet=(a, p, n),
            margin=self.tc.triplet_margin, mask=batch.mask,
            weights={"mse": self.tc.weight_mse, "vel": self.tc.weight_vel,
                     "lip": self.tc.weight_lip, "style": self.tc.weight_style})
        parts["scale"] = float(style.scale.detach().mean())
        return total, parts
