"""The training objectives as ``torch.nn.Module``s, so that DistributedDataParallel wraps one
forward: step 0 (phone head), stage 1 (memorizing) and stage 2 (animating).

Each ``forward(batch)`` takes a :class:`memorytalker.training.batch.Batch` and returns
``(loss, {name: float})``: one call signature, so that the training loop
(:func:`memorytalker.training.fit.fit`) runs either stage's the same way. Vertex terms come from a
:class:`~memorytalker.training.motion_space.MotionSpace` (dense, or in the corpus's motion
basis), weighted by :func:`memorytalker.training.losses.weighted_total`.
"""

from __future__ import annotations

import torch
from torch import nn

from memorytalker.config import TrainConfig
from memorytalker.training import losses
from memorytalker.training.batch import Batch
from memorytalker.training.motion_space import MotionSpace

__all__ = ["PhoneHeadObjective", "Stage1Objective", "Stage2Objective"]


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


def _weights(tc: TrainConfig) -> dict[str, float]:
    return {"mse": tc.weight_mse, "vel": tc.weight_vel, "mem": tc.weight_mem, "align": tc.weight_align,
            "lip": tc.weight_lip, "style": tc.weight_style, "closure": tc.weight_closure,
            "gap": tc.weight_gap}


def _lip_gap_terms(tc: TrainConfig) -> tuple[str, ...]:
    """The lip-gap terms a stage computes: those with a weight."""
    return tuple(k for k, w in (("closure", tc.weight_closure), ("gap", tc.weight_gap)) if w)


class Stage1Objective(nn.Module):
    """Stage 1: the decoder's vertex terms on the memory path (and the teacher-forced path),
    L_mem and L_align; with ``scale_augment`` each clip's memory recall and target are scaled
    by one factor ``exp(U(-x, x))``, so the decoder learns that the memory's scale is the
    motion's amplitude (what stage 2's style weights act through). ``last_terms`` keeps the
    weighted terms of the latest forward (for the gradient shares in the training log)."""

    def __init__(self, model, tc: TrainConfig, space: MotionSpace):
        super().__init__()
        self.model = model
        self.tc = tc
        self.space = space
        self.last_terms: dict[str, torch.Tensor] = {}

    def forward(self, batch: Batch):
        m, tc, space = self.model, self.tc, self.space
        head = m.decoder.head
        content = m.content(batch.hidden, content_padding(batch, m.cfg.frames_per_content))
        b = batch.mask.shape[0]
        keep = None
        if m.cfg.text_dropout > 0:
            keep = (torch.rand(b, device=batch.mask.device) >= m.cfg.text_dropout).float()
        scale = None
        if tc.scale_augment > 0 and not m.cfg.no_memory:
            scale = torch.exp((2 * torch.rand(b, device=batch.mask.device) - 1) * tc.scale_augment)
        slot_w = None if scale is None else scale[:, None].expand(b, m.cfg.n_slots)
        out = m.decode(content, slot_w, padding_mask=~batch.mask, text_keep=keep, head=False)
        grams = space.grams(head) if getattr(batch, "coeffs", None) is not None else None
        want = ("mse", "vel") + _lip_gap_terms(tc)
        terms = space.terms(head, out.features, batch, scale, grams, want)
        if m.cfg.no_memory:
            return self._total(terms)
        coeffs = getattr(batch, "coeffs", None)
        f_m = (space.motion_features(m.motion_encoder.proj, coeffs) if coeffs is not None
               else m.encode_motion(batch.offsets))
        scores = m.memory.value_scores(f_m)
        value = torch.softmax(scores, dim=-1)
        terms["mem"] = losses.memory_loss(f_m, m.memory.recall(value, m.memory.memory), batch.mask)
        if m.cfg.teacher_forcing:
            f_tf = f_m
            if scale is not None:  # E_m of the scaled target (exact also with a bias)
                f_tf = (space.motion_features(m.motion_encoder.proj, coeffs * scale[:, None, None])
                        if coeffs is not None else m.encode_motion(batch.offsets * scale[:, None, None, None]))
            tf = m.decode(content, padding_mask=~batch.mask, recalled=f_tf, head=False)
            tf_terms = space.terms(head, tf.features, batch, scale, grams, ("mse", "vel"))
            terms["mse_tf"], terms["vel_tf"] = tf_terms["mse"], tf_terms["vel"]
        frames = m.mesh_rate(content)
        reduction = "mean"
        if tc.align == "release":
            # The release: KL(K_txt.detach() || V_m) with kl_div's "batchmean" (summed over
            # frames and slots, mean over the batch): only the memory learns from it.
            align = dict(key_address=None, value_address=frames.key_address, key_logits=scores)
            reduction = "batchmean"
        elif m.cfg.head == "phone":
            # The phone head is fixed (slot k = phone k): align the memory to it instead,
            # KL(K.detach() || V), so that slot k comes to hold the motion of phone k.
            align = dict(key_address=value, value_address=frames.key_address)
        else:  # this project's motion head: text keys learn to point where the motion points
            align = dict(key_address=None, value_address=value, key_logits=m.memory.key_kappa * frames.logits)
        terms["align"] = losses.alignment_loss(mask=batch.mask, reduction=reduction, **align)
        return self._total(terms)

    def _total(self, terms: dict[str, torch.Tensor]):
        weights = _weights(self.tc)
        self.last_terms = {k: weights[k[:-3] if k.endswith("_tf") else k] * v for k, v in terms.items()}
        return losses.weighted_total(terms, weights)


class Stage2Objective(nn.Module):
    """Stage 2: only the style encoder trains; vertex terms of the stylised decode plus the
    triplet style loss over the batch's ``n_triplets`` (anchor, positive, negative) rows.
    ``last_terms`` as in :class:`Stage1Objective`."""

    def __init__(self, model, tc: TrainConfig, space: MotionSpace):
        super().__init__()
        self.model = model
        self.tc = tc
        self.space = space
        self.last_terms: dict[str, torch.Tensor] = {}

    def forward(self, batch: Batch):
        m, tc, n_triplets = self.model, self.tc, batch.n_triplets
        with torch.no_grad():
            content = m.content(batch.hidden, content_padding(batch, m.cfg.frames_per_content))
        style = m.style(batch.mel, batch.mel_lengths, content, batch.mask)
        w = m.style_weights(style)
        out = m.decode(content, w, padding_mask=~batch.mask, head=False)
        want = ("mse", "vel", "lip") + _lip_gap_terms(tc)
        terms = self.space.terms(m.decoder.head, out.features, batch, want=want)
        proj = m.style_projection(style.features)
        a, p, n = proj[:n_triplets], proj[n_triplets:2 * n_triplets], proj[2 * n_triplets:3 * n_triplets]
        if n_triplets:
            terms["style"] = losses.style_triplet_loss(a, p, n, margin=tc.triplet_margin)
        weights = _weights(tc)
        self.last_terms = {k: weights[k] * v for k, v in terms.items()}
        total, parts = losses.weighted_total(terms, weights)
        parts["scale"] = float(style.scale.detach().mean())
        return total, parts
