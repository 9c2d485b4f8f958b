"""Losses against hand-computed values on tiny tensors (numbers worked out in the comments)."""

from __future__ import annotations

import math

import pytest
import torch

from memorytalker.training import losses as L
from tests.helpers import approx

LN2 = 0.6931471805599453
LN4_3 = 0.28768207245178085  # ln(4/3)


def t(x) -> torch.Tensor:
    return torch.tensor(x, dtype=torch.float64)


# ------------------------------------------------------------------------------ mse / velocity


def _mse_pred() -> torch.Tensor:
    # T=2, V=3: frame 0 vertex 0 = (1,0,0); frame 1 vertex 2 = (0,2,0); rest zero.
    p = torch.zeros(2, 3, 3, dtype=torch.float64)
    p[0, 0, 0] = 1.0
    p[1, 2, 1] = 2.0
    return p


def test_mse_unbatched_hand():
    # squared errors 1 and 4 over 2*3*3 = 18 elements
    assert L.mse_loss(_mse_pred(), torch.zeros(2, 3, 3, dtype=torch.float64)).item() == approx(5 / 18)


def test_mse_mask_unbatched():
    m = torch.tensor([True, False])
    # only frame 0: 1 / 9
    assert L.mse_loss(_mse_pred(), torch.zeros(2, 3, 3, dtype=torch.float64), m).item() == approx(1 / 9)


def test_mse_mask_batched():
    p = torch.zeros(2, 2, 3, 3, dtype=torch.float64)
    p[0] = _mse_pred()  # frame sums 1, 4
    p[1, 0] = 1.0  # frame sum 9
    p[1, 1, 0, 0] = 100.0  # padded frame: must be ignored
    m = torch.tensor([[True, True], [True, False]])
    # (1 + 4 + 9) / (3 frames * 9 elements) = 14 / 27
    assert L.mse_loss(p, torch.zeros_like(p), m).item() == approx(14 / 27)


def test_mse_all_masked_is_zero_not_nan():
    p = _mse_pred().requires_grad_()
    out = L.mse_loss(p, torch.zeros(2, 3, 3, dtype=torch.float64), torch.tensor([False, False]))
    assert out.item() == 0.0
    out.backward()
    assert torch.all(p.grad == 0)


def test_velocity_hand():
    # T=3, V=1, x = [0, 1, 3], gt 0: diffs 1, 2 -> per-diff means 1/3, 4/3 -> 5/6
    p = torch.zeros(3, 1, 3, dtype=torch.float64)
    p[:, 0, 0] = t([0.0, 1.0, 3.0])
    g = torch.zeros_like(p)
    assert L.velocity_loss(p, g).item() == approx(5 / 6)
    # frames 0,1 valid: only the first difference -> 1/3
    assert L.velocity_loss(p, g, torch.tensor([True, True, False])).item() == approx(1 / 3)
    # frame 1 invalid: no difference has both frames valid -> 0
    assert L.velocity_loss(p, g, torch.tensor([True, False, True])).item() == 0.0
    # batched with a padded second clip
    pb = torch.stack([p, p * 10])
    mb = torch.tensor([[True, True, True], [False, False, False]])
    assert L.velocity_loss(pb, torch.zeros_like(pb), mb).item() == approx(5 / 6)


def test_velocity_ignores_constant_offset_and_single_frame():
    g = torch.randn(4, 5, 3, dtype=torch.float64)
    assert L.velocity_loss(g + 0.3, g).item() == approx(0.0, abs=1e-12)
    assert L.velocity_loss(g[:1] + 1.0, g[:1]).item() == 0.0


def test_lip_loss_hand():
    g = torch.zeros(2, 3, 3, dtype=torch.float64)
    g[0, 0, 0] = 1.0
    g[0, 1, 0] = 10.0  # not a lip vertex: ignored
    g[1, 2, 2] = 2.0
    # (1 + 4) / (2 frames * 2 lips * 3) = 5/12
    assert L.lip_loss(torch.zeros_like(g), g, [0, 2]).item() == approx(5 / 12)
    # frame 0 only: 1 / 6
    assert L.lip_loss(torch.zeros_like(g), g, [0, 2], torch.tensor([True, False])).item() == approx(1 / 6)
    with pytest.raises(ValueError, match="lip_indices"):
        L.lip_loss(g, g, [0, 3])
    with pytest.raises(ValueError, match="lip_indices"):
        L.lip_loss(g, g, [])


# ------------------------------------------------------------------------------ memory losses


def test_memory_loss_hand_and_gradient_side():
    f_m = t([[1.0, 2.0], [3.0, 4.0]]).requires_grad_()
    f_val = t([[0.0, 0.0], [3.0, 2.0]]).requires_grad_()
    out = L.memory_loss(f_m, f_val)
    assert out.item() == approx(9 / 4)  # (1 + 4 + 0 + 4) / 4
    out.backward()
    assert f_m.grad is None  # target side is detached
    # d/df_val = 2 (f_val - f_m) / 4
    assert torch.allclose(f_val.grad, t([[-0.5, -1.0], [0.0, -1.0]]))


def test_memory_loss_mask():
    f_m = t([[1.0, 2.0], [3.0, 4.0]])
    f_val = t([[0.0, 0.0], [3.0, 2.0]])
    assert L.memory_loss(f_m, f_val, torch.tensor([False, True])).item() == approx(2.0)  # (0 + 4)/2


V_ADDR = [[0.5, 0.5], [1.0, 0.0]]
K_ADDR = [[0.25, 0.75], [0.5, 0.5]]
# frame 0: 0.5 ln(0.5/0.25) + 0.5 ln(0.5/0.75) = 0.5 ln(4/3); frame 1: 1 ln(1/0.5) = ln 2
ALIGN_EXPECTED = (0.5 * LN4_3 + LN2) / 2  # 0.41849...


def test_alignment_loss_hand_from_probabilities():
    assert L.alignment_loss(t(K_ADDR), t(V_ADDR)).item() == approx(ALIGN_EXPECTED, rel=1e-7)
    assert ALIGN_EXPECTED == approx(0.4184941, rel=1e-6)
    # mask frame 1 out: 0.5 ln(4/3) = 0.143841
    m = torch.tensor([True, False])
    assert L.alignment_loss(t(K_ADDR), t(V_ADDR), m).item() == approx(0.5 * LN4_3, rel=1e-7)


def test_alignment_loss_hand_from_logits_and_gradients():
    # softmax([0, ln 3]) = [1/4, 3/4]; softmax([0, 0]) = [1/2, 1/2]
    logits = t([[0.0, math.log(3.0)], [0.0, 0.0]]).requires_grad_()
    v = t(V_ADDR).requires_grad_()
    out = L.alignment_loss(None, v, key_logits=logits)
    assert out.item() == approx(ALIGN_EXPECTED, rel=1e-12)
    out.backward()
    assert v.grad is None  # value (motion) side gets no gradient
    # d KL / d logits = (softmax(logits) - v) / T
    expected = t([[-0.125, 0.125], [-0.25, 0.25]])
    assert torch.allclose(logits.grad, expected, atol=1e-12)


def test_alignment_loss_key_probabilities_get_gradient():
    k = t(K_ADDR).requires_grad_()
    v = t(V_ADDR).requires_grad_()
    L.alignment_loss(k, v).backward()
    assert v.grad is None
    # d/dk_s of -v_s log k_s / T = -v_s / (k_s T): [[-1, -1/3], [-1, 0]]
    assert torch.allclose(k.grad, t([[-1.0, -1.0 / 3.0], [-1.0, 0.0]]))


def test_alignment_loss_zero_probabilities_and_identity():
    # 0 log 0 = 0 on the value side; a zero key probability is clamped, never NaN
    v = t([[1.0, 0.0]])
    assert L.alignment_loss(t([[1.0, 0.0]]), v).item() == approx(0.0, abs=1e-12)
    val = L.alignment_loss(t([[0.0, 1.0]]), v).item()
    assert math.isfinite(val) and val == approx(-math.log(1e-8), rel=1e-9)  # ln(1e8) = 18.42


def test_alignment_loss_argument_errors():
    with pytest.raises(ValueError, match="exactly one"):
        L.alignment_loss(None, t(V_ADDR))
    with pytest.raises(ValueError, match="exactly one"):
        L.alignment_loss(t(K_ADDR), t(V_ADDR), key_logits=t(K_ADDR))
    with pytest.raises(ValueError, match="same shape"):
        L.alignment_loss(t([[0.5, 0.5]]), t(V_ADDR))


# ------------------------------------------------------------------------------ triplet


def test_triplet_hand():
    a = t([[0.0, 0.0], [0.0, 0.0]])
    p = t([[3.0, 4.0], [1.0, 0.0]])  # d_pos = 5, 1
    n = t([[0.0, 1.0], [10.0, 0.0]])  # d_neg = 1, 10
    # sample 0: 5 - 1 + 1 = 5; sample 1: max(0, 1 - 10 + 1) = 0 -> mean 2.5
    assert L.style_triplet_loss(a, p, n, margin=1.0).item() == approx(2.5)
    # margin 5: 9 and 0 -> 4.5
    assert L.style_triplet_loss(a, p, n, margin=5.0).item() == approx(4.5)
    # unbatched
    assert L.style_triplet_loss(a[0], p[0], n[0]).item() == approx(5.0)


def test_triplet_zero_when_negative_far_and_finite_grad():
    a = t([[1.0, 1.0]]).requires_grad_()
    out = L.style_triplet_loss(a, t([[1.0, 1.0]]), t([[100.0, 100.0]]))
    assert out.item() == 0.0
    # anchor == positive, negative close: loss = 0 - 1 + 1.5 > 0, gradient finite
    a2 = t([[0.0, 0.0]]).requires_grad_()
    out2 = L.style_triplet_loss(a2, t([[0.0, 0.0]]), t([[1.0, 0.0]]), margin=1.5)
    assert out2.item() == approx(0.5)
    out2.backward()
    assert torch.all(torch.isfinite(a2.grad))
    # d/da of -||a - n|| at a=(0,0), n=(1,0): +(n - a)/||n - a|| = (1, 0)
    assert torch.allclose(a2.grad, t([[1.0, 0.0]]))


def test_triplet_shape_errors():
    with pytest.raises(ValueError, match="same shape"):
        L.style_triplet_loss(torch.zeros(2, 3), torch.zeros(2, 3), torch.zeros(2, 4))
    with pytest.raises(ValueError, match="margin"):
        L.style_triplet_loss(torch.zeros(3), torch.zeros(3), torch.zeros(3), margin=-1.0)


# ------------------------------------------------------------------------------ shapes


def test_shape_errors_are_clear():
    with pytest.raises(ValueError, match="same shape"):
        L.mse_loss(torch.zeros(2, 3, 3), torch.zeros(2, 4, 3))
    with pytest.raises(ValueError, match=r"\(B, T, V, 3\)"):
        L.mse_loss(torch.zeros(2, 3), torch.zeros(2, 3))
    with pytest.raises(ValueError, match="mask"):
        L.mse_loss(torch.zeros(2, 3, 3), torch.zeros(2, 3, 3), torch.ones(3, dtype=torch.bool))
    with pytest.raises(ValueError, match="mask"):
        L.velocity_loss(torch.zeros(1, 2, 3, 3), torch.zeros(1, 2, 3, 3), torch.ones(2, dtype=torch.bool))
    with pytest.raises(ValueError, match="bool"):
        L.mse_loss(torch.zeros(2, 3, 3), torch.zeros(2, 3, 3), torch.ones(2))
    with pytest.raises(ValueError, match="same shape"):
        L.memory_loss(torch.zeros(2, 4), torch.zeros(2, 5))


# ------------------------------------------------------------------------------ totals


def _stage1_inputs():
    p = torch.zeros(3, 1, 3, dtype=torch.float64)
    p[:, 0, 0] = t([0.0, 1.0, 3.0])  # mse (0+1+9)/9 = 10/9, vel 5/6 against zeros
    return dict(
        pred=p,
        gt=torch.zeros_like(p),
        motion_features=t([[1.0, 2.0], [3.0, 4.0]]),
        recalled_value=t([[0.0, 0.0], [3.0, 2.0]]),  # mem 9/4
        value_address=t(V_ADDR),
        key_address=t(K_ADDR),  # align 0.4184941
    )


def test_total_stage1_hand():
    total, parts = L.total_stage1_loss(**_stage1_inputs())
    expected = 10 / 9 + 5 / 6 + 0.01 * (9 / 4 + ALIGN_EXPECTED)  # 1.9711294
    assert total.item() == approx(expected, rel=1e-7)
    assert expected == approx(1.9711294, rel=1e-7)
    assert parts["mse"] == approx(10 / 9) and parts["vel"] == approx(5 / 6)
    assert parts["mem"] == approx(2.25) and parts["align"] == approx(ALIGN_EXPECTED, rel=1e-7)
    assert parts["total"] == approx(expected, rel=1e-7)
    assert "mse_tf" not in parts


def test_total_stage1_teacher_and_weights():
    kw = _stage1_inputs()
    total, parts = L.total_stage1_loss(**kw, teacher_pred=kw["pred"].clone())
    base = 10 / 9 + 5 / 6 + 0.01 * (9 / 4 + ALIGN_EXPECTED)
    assert total.item() == approx(base + 10 / 9 + 5 / 6, rel=1e-7)
    assert parts["mse_tf"] == approx(10 / 9) and parts["vel_tf"] == approx(5 / 6)
    total2, _ = L.total_stage1_loss(**kw, weights={"align": 1.0, "vel": 0.0})
    assert total2.item() == approx(10 / 9 + 0.0225 + ALIGN_EXPECTED, rel=1e-7)
    with pytest.raises(ValueError, match="unknown loss weight"):
        L.total_stage1_loss(**kw, weights={"lip": 1.0})


def test_total_stage2_hand():
    g = torch.zeros(2, 3, 3, dtype=torch.float64)
    g[0, 0, 0] = 1.0
    g[0, 1, 0] = 10.0
    g[1, 2, 2] = 2.0
    p = torch.zeros_like(g, requires_grad=True)
    trip = (t([[0.0, 0.0], [0.0, 0.0]]), t([[3.0, 4.0], [1.0, 0.0]]), t([[0.0, 1.0], [10.0, 0.0]]))
    total, parts = L.total_stage2_loss(p, g, lip_indices=[0, 2], style_triplet=trip)
    # mse 105/18, vel 105/9 (gt diffs (-1,0,0), (-10,0,0), (0,0,2)), lip 5/12, style 2.5
    expected = 105 / 18 + 105 / 9 + 0.01 * (5 / 12 + 2.5)  # 17.5291667
    assert total.item() == approx(expected)
    assert expected == approx(17.5291667, rel=1e-7)
    assert parts["lip"] == approx(5 / 12) and parts["style"] == approx(2.5)
    total.backward()
    assert p.grad is not None and torch.all(torch.isfinite(p.grad))
    total_ns, parts_ns = L.total_stage2_loss(p, g, lip_indices=[0, 2])
    assert "style" not in parts_ns
    assert total_ns.item() == approx(105 / 18 + 105 / 9 + 0.01 * 5 / 12)
