"""Key-value motion memory: n slots x c channels of generic facial motion.

Addresses are distributions over slots, (B, T, n); recalls are address @ memory, (B, T, c).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class MotionMemory(nn.Module):
    """The memory M (n, c) with its two read paths.

    * key address (text side):   K = softmax(key_kappa * content_logits)  (key_kappa = kappa
      unless set: a head trained as a phone recogniser already gives calibrated logits)
    * value address (motion side): V = softmax(kappa * cos(query, M)), query detached
    """

    def __init__(self, n_slots: int, channels: int, kappa: float, key_kappa: float | None = None) -> None:
        super().__init__()
        self.kappa = float(kappa)
        self.key_kappa = float(kappa if key_kappa is None else key_kappa)
        self.memory = nn.Parameter(torch.randn(n_slots, channels) * 0.5)

    def key_address(self, logits: torch.Tensor) -> torch.Tensor:
        """(B, T, n) content logits -> (B, T, n) key address."""
        return torch.softmax(self.key_kappa * logits, dim=-1)

    def value_scores(self, motion_features: torch.Tensor) -> torch.Tensor:
        """(B, T, c) motion-encoder features -> (B, T, n) ``kappa * cos(query, M)`` (query detached)."""
        query = F.normalize(motion_features.detach(), dim=-1)
        keys = F.normalize(self.memory, dim=-1)
        return self.kappa * query @ keys.t()

    def value_address(self, motion_features: torch.Tensor) -> torch.Tensor:
        """(B, T, c) motion-encoder features -> (B, T, n) value address softmax(value_scores)."""
        return torch.softmax(self.value_scores(motion_features), dim=-1)

    @staticmethod
    def recall(address: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        """(B, T, n) address @ (n, c) or (B, n, c) memory -> (B, T, c)."""
        if memory.dim() == 2:
            return address @ memory
        return torch.bmm(address, memory)

    @staticmethod
    def stylise(memory: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        """diag(w) M: (n, c) memory, (B, n) per-slot weights -> (B, n, c)."""
        return weights.unsqueeze(-1) * memory.unsqueeze(0)
