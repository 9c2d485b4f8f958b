"""Training losses of MemoryTalker's two stages (PyTorch).

Shapes
------
Vertex tensors are ``(B, T, V, 3)`` or ``(T, V, 3)`` (metres); feature tensors are
``(B, T, c)`` or ``(T, c)``; address tensors (softmax distributions over the ``n`` memory
slots) are ``(B, T, n)`` or ``(T, n)``. Every per-frame loss accepts an optional ``mask`` of
valid frames, ``(B, T)`` (or ``(T,)`` for unbatched inputs), bool: padded frames (``False``)
contribute nothing and the mean is taken over the valid frames only. A mask that selects no
frame gives a loss of 0 (still attached to the graph), never NaN.

Losses (model.md, "Stage 1" / "Stage 2")
-----------------------------------------
- :func:`mse_loss`      L_mse   mean squared error on vertices.
- :func:`velocity_loss` L_vel   MSE of first temporal differences.
- :func:`lip_loss`      L_lip   MSE on the lip vertices only (stage 2).
- :func:`memory_loss`   L_mem   MSE(f_m.detach(), f_val): writes motion into the memory.
- :func:`alignment_loss` L_align KL(target.detach() || trained) between the text key address
  and the motion value address (the objective picks the direction; the release: K_txt is the
  target and the memory learns).
- :func:`style_triplet_loss` L_style triplet margin loss with L2 distance (stage 2).
- :func:`weighted_total`: the weighted sum of any terms (the training objectives build their
  vertex terms with :mod:`memorytalker.training.motion_space`).
- :func:`total_stage1_loss`, :func:`total_stage2_loss`: the two stages' objectives on dense
  vertex tensors (the reference the training objectives are tested against), returning
  ``(total, {name: float})`` for logging.

All reductions are means: a loss is invariant to the batch size and clip length.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import cast

import torch

logger = logging.getLogger(__name__)

__all__ = [
    "STAGE1_WEIGHTS",
    "STAGE2_WEIGHTS",
    "mse_loss",
    "velocity_loss",
    "lip_loss",
    "memory_loss",
    "alignment_loss",
    "style_triplet_loss",
    "total_stage1_loss",
    "total_stage2_loss",
    "weighted_total",
    "masked_frame_mean",
]

#: Default stage-1 weights: L_mse + L_vel + 0.01 (L_mem + L_align).
STAGE1_WEIGHTS: Mapping[str, float] = {"mse": 1.0, "vel": 1.0, "mem": 0.01, "align": 0.01}
#: Default stage-2 weights: L_mse + L_vel + 0.01 (L_lip + L_style).
STAGE2_WEIGHTS: Mapping[str, float] = {"mse": 1.0, "vel": 1.0, "lip": 0.01, "style": 0.01}


# --------------------------------------------------------------------------------------------
# helpers


def _check_same_shape(name: str, a: torch.Tensor, b: torch.Tensor) -> None:
    if a.shape != b.shape:
        raise ValueError(
            f"{name}: prediction and target must have the same shape, got "
            f"{tuple(a.shape)} and {tuple(b.shape)}"
        )


def _check_vertices(name: str, x: torch.Tensor) -> None:
    if x.dim() not in (3, 4) or x.shape[-1] != 3:
        raise ValueError(
            f"{name}: expected vertices of shape (B, T, V, 3) or (T, V, 3), got {tuple(x.shape)}"
        )


def _check_features(name: str, x: torch.Tensor, what: str = "c") -> None:
    if x.dim() not in (2, 3):
        raise ValueError(
            f"{name}: expected a tensor of shape (B, T, {what}) or (T, {what}), "
            f"got {tuple(x.shape)}"
        )


def _frame_mask(name: str, mask: torch.Tensor | None, frame_shape: torch.Size) -> torch.Tensor | None:
    """Validate ``mask`` against the leading (frame) dims ``frame_shape``; return it as bool."""
    if mask is None:
        return None
    if not isinstance(mask, torch.Tensor):
        mask = torch.as_tensor(mask)
    if mask.dtype.is_floating_point or mask.dtype.is_complex:
        raise ValueError(f"{name}: mask must be a bool (or integer 0/1) tensor, got {mask.dtype}")
    if tuple(mask.shape) != tuple(frame_shape):
        raise ValueError(
            f"{name}: mask must have the frame shape {tuple(frame_shape)} of the inputs "
            f"((B, T) for batched, (T,) for unbatched), got {tuple(mask.shape)}"
        )
    return mask.to(torch.bool)


def masked_frame_mean(per_frame: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of ``per_frame`` (frame-shaped) over the frames where ``mask`` is True."""
    if mask is None:
        return per_frame.mean()
    m = mask.to(per_frame.dtype)
    count = m.sum()
    return (per_frame * m).sum() / count.clamp(min=1.0)


# --------------------------------------------------------------------------------------------
# reconstruction losses


def mse_loss(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean squared error on vertices (L_mse).

    Args:
        pred, gt: ``(B, T, V, 3)`` or ``(T, V, 3)``, metres.
        mask: optional ``(B, T)`` / ``(T,)`` bool, True on valid frames.

    Returns:
        Scalar tensor, m^2: mean over valid frames, vertices and the 3 coordinates of
        ``(pred - gt) ** 2``.
    """
    _check_vertices("mse_loss", pred)
    _check_same_shape("mse_loss", pred, gt)
    m = _frame_mask("mse_loss", mask, pred.shape[:-2])
    per_frame = ((pred - gt) ** 2).mean(dim=(-2, -1))
    return masked_frame_mean(per_frame, m)


def velocity_loss(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """MSE of first temporal differences (L_vel).

    ``d_t = x_{t+1} - x_t``; the loss is the mean over valid differences, vertices and
    coordinates of ``(d_pred - d_gt) ** 2``. A difference is valid when both of its frames are
    valid in ``mask``. A clip of one frame has no difference: the loss is 0.

    Args:
        pred, gt: ``(B, T, V, 3)`` or ``(T, V, 3)``, metres.
        mask: optional ``(B, T)`` / ``(T,)`` bool.

    Returns:
        Scalar tensor, m^2 (per frame^2).
    """
    _check_vertices("velocity_loss", pred)
    _check_same_shape("velocity_loss", pred, gt)
    m = _frame_mask("velocity_loss", mask, pred.shape[:-2])
    t_dim = pred.dim() - 3  # 0 for (T,V,3), 1 for (B,T,V,3)
    if pred.shape[t_dim] < 2:
        return (pred - gt).sum() * 0.0
    dp = torch.diff(pred, dim=t_dim)
    dg = torch.diff(gt, dim=t_dim)
    per_diff = ((dp - dg) ** 2).mean(dim=(-2, -1))
    if m is not None:
        m = m.narrow(-1, 1, m.shape[-1] - 1) & m.narrow(-1, 0, m.shape[-1] - 1)
    return masked_frame_mean(per_diff, m)


def lip_loss(
    pred: torch.Tensor,
    gt: torch.Tensor,
    lip_indices: Sequence[int] | torch.Tensor,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """MSE on the lip vertices only (L_lip, stage 2).

    Args:
        pred, gt: ``(B, T, V, 3)`` or ``(T, V, 3)``, metres.
        lip_indices: ``(L,)`` vertex indices in ``[0, V)``, non-empty.
        mask: optional ``(B, T)`` / ``(T,)`` bool.

    Returns:
        Scalar tensor, m^2: :func:`mse_loss` restricted to the lip vertices.
    """
    _check_vertices("lip_loss", pred)
    _check_same_shape("lip_loss", pred, gt)
    idx = torch.as_tensor(lip_indices, dtype=torch.long, device=pred.device)
    if idx.dim() != 1 or idx.numel() == 0:
        raise ValueError(f"lip_loss: lip_indices must be a non-empty 1-D index list, got shape {tuple(idx.shape)}")
    n_vert = pred.shape[-2]
    if int(idx.min()) < 0 or int(idx.max()) >= n_vert:
        raise ValueError(
            f"lip_loss: lip_indices must lie in [0, {n_vert}), got range "
            f"[{int(idx.min())}, {int(idx.max())}]"
        )
    return mse_loss(pred.index_select(-2, idx), gt.index_select(-2, idx), mask)


# --------------------------------------------------------------------------------------------
# memory losses (stage 1)


def memory_loss(
    motion_features: torch.Tensor,
    recalled_value: torch.Tensor,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """L_mem = MSE(f_m.detach(), f_val): writes the motion features into the memory.

    The motion features ``f_m = E_m(gt - template)`` are the (detached) target, so this loss
    trains only what produced ``recalled_value = V_m @ M_m`` (the memory M_m).

    Args:
        motion_features: ``(B, T, c)`` or ``(T, c)`` f_m (detached here).
        recalled_value: same shape, f_val.
        mask: optional ``(B, T)`` / ``(T,)`` bool.

    Returns:
        Scalar tensor: mean over valid frames and channels of ``(f_val - f_m) ** 2``.
    """
    _check_features("memory_loss", recalled_value)
    _check_same_shape("memory_loss", recalled_value, motion_features)
    m = _frame_mask("memory_loss", mask, recalled_value.shape[:-1])
    per_frame = ((recalled_value - motion_features.detach()) ** 2).mean(dim=-1)
    return masked_frame_mean(per_frame, m)


def alignment_loss(
    key_address: torch.Tensor | None,
    value_address: torch.Tensor,
    mask: torch.Tensor | None = None,
    *,
    key_logits: torch.Tensor | None = None,
    eps: float = 1e-8,
    reduction: str = "mean",
) -> torch.Tensor:
    """L_align: KL divergence ``KL(target.detach() || trained)`` between two slot addresses.

    Per frame ``KL(v || k) = sum_s v_s * (log v_s - log k_s)`` over the ``n`` slots, with
    ``v = value_address.detach()`` the target and ``k`` (``key_address`` / ``key_logits``) the
    side that receives gradients; averaged over the valid frames (or see ``reduction``). The
    argument names are historical: which address is the target is the caller's choice
    (:mod:`memorytalker.training.objectives`). The release computes
    ``KL(K_txt.detach() || V_m)``: the text key address is the target and the memory learns
    (pass ``value_address=K_txt``, ``key_logits=kappa * cos``).

    Numerics: ``0 * log 0`` is taken as 0 on the value side (``xlogy``). On the key side give
    either ``key_address`` (probabilities; ``log`` is taken of ``clamp(k, eps)``) or, for exact
    and stable log-probabilities, ``key_logits`` = the pre-softmax scores *already scaled by
    kappa*, so that ``K_txt == softmax(key_logits, -1)``; then ``log k = log_softmax(key_logits)``.
    Exactly one of the two must be given.

    Args:
        key_address: ``(B, T, n)`` or ``(T, n)`` K_txt (rows sum to 1), or None.
        value_address: same shape, V_m (rows sum to 1).
        mask: optional ``(B, T)`` / ``(T,)`` bool.
        key_logits: same shape, ``kappa * logits``; alternative to ``key_address``.
        eps: clamp for ``log(key_address)``.
        reduction: ``"mean"`` over the valid frames (this project's default), or
            ``"batchmean"``: summed over the valid frames of each clip, mean over the batch
            (``torch.nn.functional.kl_div(..., reduction="batchmean")`` on (B, T, n), as the
            release computes its L_align; with batch 1 the sum over all frames).

    Returns:
        Scalar tensor (nats), >= 0, 0 iff the addresses agree on every valid frame.
    """
    if (key_address is None) == (key_logits is None):
        raise ValueError("alignment_loss: give exactly one of key_address and key_logits")
    key = key_address if key_address is not None else key_logits
    assert key is not None
    _check_features("alignment_loss", value_address, "n")
    _check_same_shape("alignment_loss", key, value_address)
    m = _frame_mask("alignment_loss", mask, value_address.shape[:-1])
    if key_logits is not None:
        log_k = torch.log_softmax(key_logits, dim=-1)
    else:
        log_k = torch.log(key.clamp(min=eps))
    v = value_address.detach()
    per_frame = (torch.special.xlogy(v, v) - v * log_k).sum(dim=-1)
    if reduction == "batchmean":
        if m is not None:
            per_frame = per_frame * m.to(per_frame.dtype)
        batch = per_frame.shape[0] if per_frame.dim() == 2 else 1
        return per_frame.sum() / batch
    if reduction != "mean":
        raise ValueError(f"alignment_loss: reduction must be 'mean' or 'batchmean', got {reduction!r}")
    return masked_frame_mean(per_frame, m)


# --------------------------------------------------------------------------------------------
# style loss (stage 2)


def style_triplet_loss(
    anchor: torch.Tensor,
    positive: torch.Tensor,
    negative: torch.Tensor,
    margin: float = 1.0,
) -> torch.Tensor:
    """Triplet margin loss with Euclidean distance (L_style).

    ``mean_b max(0, ||a_b - p_b||_2 - ||a_b - n_b||_2 + margin)``. Anchor and positive are
    projections of two utterances of one speaker, negative of another speaker. Margin 1.0 is
    the release's code default (its README says 5.0).

    Args:
        anchor, positive, negative: ``(B, D)`` or ``(D,)`` style projections.
        margin: >= 0.

    Returns:
        Scalar tensor. Unlike ``torch.nn.functional.triplet_margin_loss`` no eps is added to
        the differences, so hand-computed values match exactly; the gradient at a zero
        distance is finite (0).
    """
    if anchor.dim() not in (1, 2):
        raise ValueError(f"style_triplet_loss: expected (B, D) or (D,) tensors, got {tuple(anchor.shape)}")
    if positive.shape != anchor.shape or negative.shape != anchor.shape:
        raise ValueError(
            "style_triplet_loss: anchor, positive and negative must have the same shape, got "
            f"{tuple(anchor.shape)}, {tuple(positive.shape)}, {tuple(negative.shape)}"
        )
    if margin < 0:
        raise ValueError(f"style_triplet_loss: margin must be >= 0, got {margin}")
    d_pos = torch.linalg.vector_norm(anchor - positive, ord=2, dim=-1)
    d_neg = torch.linalg.vector_norm(anchor - negative, ord=2, dim=-1)
    return torch.clamp(d_pos - d_neg + margin, min=0.0).mean()


# --------------------------------------------------------------------------------------------
# totals


def _merge_weights(defaults: Mapping[str, float], weights: Mapping[str, float] | None, stage: str) -> dict[str, float]:
    merged = dict(defaults)
    if weights:
        unknown = sorted(set(weights) - set(defaults))
        if unknown:
            raise ValueError(
                f"total_{stage}_loss: unknown loss weight(s) {unknown}; known: {sorted(defaults)}"
            )
        merged.update({k: float(v) for k, v in weights.items()})
    return merged


def weighted_total(terms: Mapping[str, torch.Tensor], weights: Mapping[str, float]
                   ) -> tuple[torch.Tensor, dict[str, float]]:
    """``sum_k w[k] * terms[k]``, the one place where loss terms are weighted.

    A term ``name_tf`` (the teacher-forced pass's) takes the weight of ``name``; a term with
    weight 0 still shows in the parts. Returns ``(total, parts)``: the tensor to back-propagate
    and the unweighted terms plus ``total`` as floats.
    """
    total: torch.Tensor | None = None
    for name, value in terms.items():
        w = float(weights[name[:-3] if name.endswith("_tf") else name])
        if w:
            total = w * value if total is None else total + w * value
    if total is None:
        total = cast(torch.Tensor, sum(v * 0.0 for v in terms.values()))   # terms are tensors
    parts = {k: float(v.detach()) for k, v in terms.items()}
    parts["total"] = float(total.detach())
    return total, parts


def total_stage1_loss(
    pred: torch.Tensor,
    gt: torch.Tensor,
    *,
    motion_features: torch.Tensor,
    recalled_value: torch.Tensor,
    value_address: torch.Tensor,
    key_address: torch.Tensor | None = None,
    key_logits: torch.Tensor | None = None,
    teacher_pred: torch.Tensor | None = None,
    mask: torch.Tensor | None = None,
    weights: Mapping[str, float] | None = None,
    align_reduction: str = "mean",
) -> tuple[torch.Tensor, dict[str, float]]:
    """Stage-1 objective: ``w_mse L_mse + w_vel L_vel + w_mem L_mem + w_align L_align``.

    Defaults :data:`STAGE1_WEIGHTS` (1, 1, 0.01, 0.01); ``weights`` overrides any subset.
    With ``teacher_pred`` (the release's teacher-forced second decoder pass that uses E_m(gt)
    in place of the recalled key), its MSE and velocity losses are added to L_mse and L_vel
    with the same weights.

    Args:
        pred, gt: vertices ``(B, T, V, 3)`` / ``(T, V, 3)``.
        motion_features, recalled_value: f_m and f_val, ``(B, T, c)`` / ``(T, c)``.
        value_address: V_m, ``(B, T, n)`` / ``(T, n)``.
        key_address / key_logits: K_txt or ``kappa * logits`` (see :func:`alignment_loss`).
        teacher_pred: optional vertices of the teacher-forced pass, shape of ``pred``.
        mask: optional ``(B, T)`` / ``(T,)`` bool.
        weights: optional ``{"mse", "vel", "mem", "align"}`` subset.
        align_reduction: :func:`alignment_loss`'s ``reduction``.

    Returns:
        ``(total, parts)``: the scalar tensor to back-propagate and a dict of floats with keys
        ``mse``, ``vel``, ``mem``, ``align`` (unweighted), ``mse_tf``, ``vel_tf`` (when
        ``teacher_pred`` is given) and ``total``.
    """
    w = _merge_weights(STAGE1_WEIGHTS, weights, "stage1")
    parts_t: dict[str, torch.Tensor] = {
        "mse": mse_loss(pred, gt, mask),
        "vel": velocity_loss(pred, gt, mask),
        "mem": memory_loss(motion_features, recalled_value, mask),
        "align": alignment_loss(key_address, value_address, mask, key_logits=key_logits,
                                reduction=align_reduction),
    }
    if teacher_pred is not None:
        parts_t["mse_tf"] = mse_loss(teacher_pred, gt, mask)
        parts_t["vel_tf"] = velocity_loss(teacher_pred, gt, mask)
    return weighted_total(parts_t, w)


def total_stage2_loss(
    pred: torch.Tensor,
    gt: torch.Tensor,
    *,
    lip_indices: Sequence[int] | torch.Tensor,
    style_triplet: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
    margin: float = 1.0,
    mask: torch.Tensor | None = None,
    weights: Mapping[str, float] | None = None,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Stage-2 objective: ``w_mse L_mse + w_vel L_vel + w_lip L_lip + w_style L_style``.

    Defaults :data:`STAGE2_WEIGHTS` (1, 1, 0.01, 0.01); ``weights`` overrides any subset.

    Args:
        pred, gt: vertices ``(B, T, V, 3)`` / ``(T, V, 3)``.
        lip_indices: ``(L,)`` lip vertex indices.
        style_triplet: optional ``(anchor, positive, negative)`` style projections, each
            ``(B, D)`` / ``(D,)``; None (e.g. no triplet in this batch) leaves L_style out.
        margin: triplet margin.
        mask: optional ``(B, T)`` / ``(T,)`` bool.
        weights: optional ``{"mse", "vel", "lip", "style"}`` subset.

    Returns:
        ``(total, parts)`` with float parts ``mse``, ``vel``, ``lip``, ``style`` (only with a
        triplet) and ``total``.
    """
    w = _merge_weights(STAGE2_WEIGHTS, weights, "stage2")
    parts_t: dict[str, torch.Tensor] = {
        "mse": mse_loss(pred, gt, mask),
        "vel": velocity_loss(pred, gt, mask),
        "lip": lip_loss(pred, gt, lip_indices, mask),
    }
    if style_triplet is not None:
        if len(style_triplet) != 3:
            raise ValueError("total_stage2_loss: style_triplet must be (anchor, positive, negative)")
        parts_t["style"] = style_triplet_loss(*style_triplet, margin=margin)
    return weighted_total(parts_t, w)
