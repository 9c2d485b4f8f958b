"""What training reads, in memory: one clip's cached features and motion (:class:`Clip`) and a
padded batch of clips (:class:`Batch`, built by :func:`collate`).

:mod:`memorytalker.training.train` loads the clips; :mod:`memorytalker.training.plans` makes
the batches of each epoch; :mod:`memorytalker.training.objectives` computes the losses of a batch;
:mod:`memorytalker.evaluation.evaluate` builds batches to fit oracle style weights.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

__all__ = ["Clip", "Batch", "collate"]


@dataclass
class Clip:
    id: str
    subject: str
    hidden: Any          # (T*k, d) float32
    mel: Any             # (F, 80) float32
    offsets: Any         # (T, V, 3) float32 (gt - template); None when ``coeffs`` hold the motion
    coeffs: Any          # (T, K) float32 coefficients in the dataset's motion basis, or None
    phones: Any | None   # (T,) int64
    style: dict | None

    @property
    def n_frames(self) -> int:
        return int((self.coeffs if self.coeffs is not None else self.offsets).shape[0])


@dataclass
class Batch:
    hidden: Any      # (B, T*k, d)
    mel: Any         # (B, F, 80)
    mel_lengths: Any  # (B,)
    offsets: Any     # (B, T, V, 3) ground-truth offsets from the template (losses live here:
                     # template + a - (template + b) = a - b, without two big copies); None
                     # when ``coeffs`` hold the motion
    mask: Any        # (B, T) bool
    phones: Any      # (B, T) int64, -100 = ignore
    coeffs: Any = None  # (B, T, K) motion-basis coefficients (padded frames 0 = the template)
    n_triplets: int = 0  # stage 2: rows [0, n) anchors, [n, 2n) positives, [2n, 3n) negatives
                         # of the style triplet loss (0: no triplets)


def collate(clips: list[Clip], k: int, device, n_triplets: int = 0) -> Batch:
    """``clips`` padded to the longest and stacked on ``device``: hidden states to ``T*k``
    rows, mel frames with -100, motion with zeros (the template), phones with -100 (ignored);
    ``n_triplets``: the first ``3 * n_triplets`` clips are style triplets (``Batch.n_triplets``)."""
    b = len(clips)
    t = max(c.n_frames for c in clips)
    f = max(c.mel.shape[0] for c in clips)
    d = clips[0].hidden.shape[1]
    hidden = torch.zeros(b, t * k, d)
    mel = torch.full((b, f, clips[0].mel.shape[1]), -100.0)
    basis = clips[0].coeffs is not None
    if basis:
        gt = torch.zeros(b, t, clips[0].coeffs.shape[1])
    else:
        gt = torch.zeros(b, t, clips[0].offsets.shape[1], 3)  # padded frames stay at the template
    mask = torch.zeros(b, t, dtype=torch.bool)
    phones = torch.full((b, t), -100, dtype=torch.long)
    for i, c in enumerate(clips):
        n = c.n_frames
        hidden[i, : c.hidden.shape[0]] = c.hidden
        mel[i, : c.mel.shape[0]] = c.mel
        gt[i, :n] = c.coeffs if basis else c.offsets
        mask[i, :n] = True
        if c.phones is not None:
            phones[i, :n] = c.phones[:n]
    lengths = torch.tensor([c.mel.shape[0] for c in clips])
    gt = gt.to(device)
    return Batch(hidden.to(device), mel.to(device), lengths.to(device), None if basis else gt,
                 mask.to(device), phones.to(device), gt if basis else None, n_triplets)
