"""Vertex losses of the decoder's linear head: dense, or exactly and cheaply in a motion basis.

The decoder ends in a linear head, ``offsets = y @ W.T + b`` (``y`` (B, T, c), ``W`` (3V, c)).
Write ``A = [W.T; b]`` ((c+1, 3V)) and ``ŷ = [y, 1]``. When every ground-truth motion lies in a
known basis ``D`` ((K, 3V); the synthetic corpus: the face's 52 blendshapes, ``gt = w @ D``
with the clamped ARKit weights ``w`` (B, T, K)), the summed squared error of a frame is

    ||ŷ A - w D||^2 = ŷ (A A^T) ŷ^T - 2 ŷ (A D^T) w^T + w (D D^T) w^T,

so a training step needs three small Gram matrices instead of (B, T, V, 3) tensors: about
10x less arithmetic and memory than the dense losses, with the same value and gradients (float
rounding aside; ``tests/test_motion_space.py`` checks both paths agree). Velocity terms use
frame differences (the bias column drops out), the lip term the lip columns of ``A`` and ``D``,
the closure and gap terms the lip-gap direction ``a`` (3V,): ``gap(offsets) = offsets . a``.

:class:`MotionSpace` gives every vertex term of both stages in one unit (``"m"``: m^2 as the
paper, ``"mm"``: mm^2, 1e6 x larger, which puts them on the scale of the memory, alignment
and style terms):

- ``mse``: mean squared vertex error; ``vel``: the same on first temporal differences;
- ``lip``: mean squared error on the lip vertices;
- ``closure``: at frames where the ground truth's lips are together (their gap is at most
  ``SEALED_MM`` above the template's: bilabial seals and closed pauses), the squared amount
  by which the prediction's lips are further apart than the ground truth's (one-sided);
- ``gap``: over all frames, the squared error of the lip gap, prediction vs ground truth
  (two-sided: opening is defended as well as closure), a weighted frame mean in which sealed
  frames weigh ``sealed_weight`` and the others 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from memorytalker.training import losses

SEALED_MM = 0.5
UNITS = {"m": 1.0, "mm": 1e6}


@dataclass
class Grams:
    """Per-step products of the head ``A`` with itself and the basis."""

    aa: torch.Tensor       # (c+1, c+1)
    ad: torch.Tensor       # (c+1, K)
    aa_lip: torch.Tensor
    ad_lip: torch.Tensor
    a_gap: torch.Tensor | None   # (c+1,) head . gap direction


class MotionSpace:
    """The vertex terms of a batch, dense (``batch.offsets``) or in the basis (``batch.coeffs``).

    Args:
        n_vertices: V.
        lip_indices: (L,) lip vertex indices.
        basis: (K, V, 3) basis of the ground truth, or None (dense only).
        gap_pairs: (P, 2) (upper, lower) lip vertex pairs of :meth:`FaceAsset.lip_gap` (y axis);
            None: no closure term.
        unit: "m" or "mm" (see the module docstring).
        sealed_weight: frame weight of the sealed frames in the ``gap`` term (the others: 1).
    """

    def __init__(self, n_vertices: int, lip_indices, basis: np.ndarray | None = None,
                 gap_pairs: np.ndarray | None = None, unit: str = "m", device=None,
                 sealed_weight: float = 1.0) -> None:
        if unit not in UNITS:
            raise ValueError(f"unit must be one of {sorted(UNITS)}, not {unit!r}")
        if not sealed_weight > 0:
            raise ValueError(f"sealed_weight must be > 0, not {sealed_weight!r}")
        self.scale = UNITS[unit]
        self.sealed_weight = float(sealed_weight)
        self.n_coords = 3 * int(n_vertices)
        lips = np.asarray(lip_indices, dtype=np.int64)
        self.lip_vertices = torch.tensor(lips, device=device)
        self.lip_cols = torch.tensor((3 * lips[:, None] + np.arange(3)[None]).reshape(-1), device=device)
        self.gap: torch.Tensor | None = None
        if gap_pairs is not None:
            pairs = np.asarray(gap_pairs, dtype=np.int64)
            g = np.zeros(self.n_coords, dtype=np.float64)
            np.add.at(g, 3 * pairs[:, 0] + 1, 1.0 / len(pairs))
            np.add.at(g, 3 * pairs[:, 1] + 1, -1.0 / len(pairs))
            self.gap = torch.tensor(g, dtype=torch.float32, device=device)
        self.basis: torch.Tensor | None = None
        self.d_gap: torch.Tensor | None = None
        if basis is not None:
            d = torch.tensor(np.asarray(basis, dtype=np.float32).reshape(len(basis), -1), device=device)
            if d.shape[1] != self.n_coords:
                raise ValueError(f"basis has {d.shape[1]} coordinates, the model {self.n_coords}")
            self.basis = d
            self.dd = d @ d.T
            d_lip = d[:, self.lip_cols]
            self.dd_lip = d_lip @ d_lip.T
            self.d_lip = d_lip
            self.d_gap = d @ self.gap if self.gap is not None else None

    # ---------------------------------------------------------------------------- helpers
    @staticmethod
    def head_matrix(head: nn.Linear) -> torch.Tensor:
        """A = [W.T; b], (c+1, 3V)."""
        bias = head.bias if head.bias is not None else torch.zeros(head.out_features, device=head.weight.device)
        return torch.cat([head.weight.T, bias[None]], dim=0)

    def grams(self, head: nn.Linear) -> Grams:
        a = self.head_matrix(head)
        a_lip = a[:, self.lip_cols]
        assert self.basis is not None   # the Gram terms are of a space with a basis
        return Grams(aa=a @ a.T, ad=a @ self.basis.T, aa_lip=a_lip @ a_lip.T, ad_lip=a_lip @ self.d_lip.T,
                     a_gap=a @ self.gap if self.gap is not None else None)

    def motion_features(self, encoder: nn.Linear, coeffs: torch.Tensor) -> torch.Tensor:
        """E_m(gt) for gt = coeffs @ D without building gt: (B, T, K) -> (B, T, c)."""
        assert self.basis is not None   # coefficients are of a space with a basis
        out = coeffs @ (self.basis @ encoder.weight.T)
        return out + encoder.bias if encoder.bias is not None else out

    @staticmethod
    def _quad(yh: torch.Tensor, w: torch.Tensor, aa, ad, dd) -> torch.Tensor:
        """Per-frame ||ŷ A - w D||^2 from the Gram matrices, (B, T)."""
        return ((yh @ aa) * yh).sum(-1) - 2.0 * ((yh @ ad) * w).sum(-1) + ((w @ dd) * w).sum(-1)

    # ---------------------------------------------------------------------------- terms
    def terms(self, head: nn.Linear, y: torch.Tensor, batch, scale: torch.Tensor | None = None,
              grams: Grams | None = None, want: tuple[str, ...] = ("mse", "vel", "lip", "closure", "gap")
              ) -> dict[str, torch.Tensor]:
        """The vertex terms (scalar tensors, in this space's unit) of decoder features ``y``
        (B, T, c) against the batch's ground truth, optionally scaled per clip by ``scale``
        (B,) (the target is ``scale * gt``: scale-augmented training)."""
        mask = batch.mask
        if getattr(batch, "coeffs", None) is None:
            return self._dense_terms(head, y, batch, scale, want)
        g = grams or self.grams(head)
        w = batch.coeffs if scale is None else batch.coeffs * scale[:, None, None]
        yh = torch.cat([y, torch.ones_like(y[..., :1])], dim=-1)
        out: dict[str, torch.Tensor] = {}
        if "mse" in want:
            sq = self._quad(yh, w, g.aa, g.ad, self.dd).clamp(min=0.0)
            out["mse"] = self.scale * losses.masked_frame_mean(sq, mask) / self.n_coords
        if "vel" in want:
            dy = torch.diff(yh, dim=1)
            dy = torch.cat([dy[..., :-1], torch.zeros_like(dy[..., -1:])], dim=-1)
            dw = torch.diff(w, dim=1)
            sq = self._quad(dy, dw, g.aa, g.ad, self.dd).clamp(min=0.0)
            pair = mask[:, 1:] & mask[:, :-1]
            out["vel"] = self.scale * losses.masked_frame_mean(sq, pair) / self.n_coords
        if "lip" in want:
            sq = self._quad(yh, w, g.aa_lip, g.ad_lip, self.dd_lip).clamp(min=0.0)
            out["lip"] = self.scale * losses.masked_frame_mean(sq, mask) / len(self.lip_cols)
        if self.gap is not None and ("closure" in want or "gap" in want):
            assert g.a_gap is not None and self.d_gap is not None   # both made with the gap
            out.update(self._gap_terms(yh @ g.a_gap, w @ self.d_gap, mask, want))
        return out

    def _gap_terms(self, gap_pred: torch.Tensor, gap_gt: torch.Tensor, mask: torch.Tensor,
                   want: tuple[str, ...]) -> dict[str, torch.Tensor]:
        """The ``closure`` and ``gap`` terms (those in ``want``) of the lip gaps ``gap_pred``,
        ``gap_gt`` (B, T): offsets . a, m, relative to the template's own gap."""
        sealed = mask & (gap_gt <= SEALED_MM * 1e-3)
        out: dict[str, torch.Tensor] = {}
        if "closure" in want:
            excess = torch.relu(gap_pred - gap_gt)
            out["closure"] = self.scale * losses.masked_frame_mean(excess ** 2, sealed)
        if "gap" in want:
            weight = mask.to(gap_pred.dtype) + (self.sealed_weight - 1.0) * sealed.to(gap_pred.dtype)
            sq = (gap_pred - gap_gt) ** 2
            out["gap"] = self.scale * (sq * weight).sum() / weight.sum().clamp(min=1.0)
        return out

    def _dense_terms(self, head, y, batch, scale, want) -> dict[str, torch.Tensor]:
        b, t = y.shape[:2]
        pred = head(y).reshape(b, t, -1, 3)
        gt = batch.offsets if scale is None else batch.offsets * scale[:, None, None, None]
        out: dict[str, torch.Tensor] = {}
        if "mse" in want:
            out["mse"] = self.scale * losses.mse_loss(pred, gt, batch.mask)
        if "vel" in want:
            out["vel"] = self.scale * losses.velocity_loss(pred, gt, batch.mask)
        if "lip" in want:
            out["lip"] = self.scale * losses.lip_loss(pred, gt, self.lip_vertices, batch.mask)
        if self.gap is not None and ("closure" in want or "gap" in want):
            out.update(self._gap_terms(pred.reshape(b, t, -1) @ self.gap, gt.reshape(b, t, -1) @ self.gap,
                                       batch.mask, want))
        return out

    # ---------------------------------------------------------------------------- validation
    def errors(self, head: nn.Linear, y: torch.Tensor, batch) -> tuple[torch.Tensor, torch.Tensor]:
        """Per frame of one clip (batch of 1): (summed squared vertex error, m^2, (T,);
        squared error of each lip vertex, m^2, (T, L)) - what MSE and LVE are made of."""
        if getattr(batch, "coeffs", None) is None:
            pred = head(y).reshape(y.shape[0], y.shape[1], -1, 3)
            err = ((pred - batch.offsets) ** 2).sum(-1)[0]
            return err.sum(-1), err[:, self.lip_vertices]
        g = self.grams(head)
        yh = torch.cat([y, torch.ones_like(y[..., :1])], dim=-1)[0]
        w = batch.coeffs[0]
        sq = self._quad(yh, w, g.aa, g.ad, self.dd).clamp(min=0.0)
        a_lip = self.head_matrix(head)[:, self.lip_cols]
        lip = (yh @ a_lip - w @ self.d_lip).reshape(len(yh), -1, 3)
        return sq, (lip ** 2).sum(-1)
