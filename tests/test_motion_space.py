"""The basis path of the vertex terms equals the dense one (values and gradients); the training
objectives equal the reference totals of memorytalker.training.losses on dense tensors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from memorytalker.config import TrainConfig
from memorytalker.training import losses as L
from memorytalker.training.batch import Batch
from memorytalker.training.motion_space import MotionSpace

V, K, C, B, T = 40, 6, 8, 3, 11


def _setup(seed=0):
    g = torch.Generator().manual_seed(seed)
    basis = torch.randn(K, V, 3, generator=g) * 1e-3
    coeffs = torch.rand(B, T, K, generator=g)
    mask = torch.ones(B, T, dtype=torch.bool)
    mask[1, 8:] = False
    mask[2, 5:] = False
    coeffs = coeffs * mask[..., None]
    offsets = (coeffs.reshape(B * T, K) @ basis.reshape(K, -1)).reshape(B, T, V, 3)
    head = torch.nn.Linear(C, 3 * V)
    with torch.no_grad():
        head.weight.normal_(0, 1e-3, generator=g)
        head.bias.normal_(0, 1e-4, generator=g)
    y = torch.randn(B, T, C, generator=g, requires_grad=True)
    pairs = np.array([[0, 1], [2, 3], [4, 5]])
    lips = np.arange(10)
    return basis, coeffs, offsets, mask, head, y, pairs, lips


def _batches(coeffs, offsets, mask):
    common = dict(hidden=None, mel=None, mel_lengths=None, mask=mask, phones=None)
    return Batch(offsets=None, coeffs=coeffs, **common), Batch(offsets=offsets, coeffs=None, **common)


@pytest.mark.parametrize("unit", ["m", "mm"])
def test_basis_terms_equal_dense_terms_and_gradients(unit):
    basis, coeffs, offsets, mask, head, y, pairs, lips = _setup()
    space = MotionSpace(V, lips, basis=basis.numpy(), gap_pairs=pairs, unit=unit, sealed_weight=4.0)
    b_basis, b_dense = _batches(coeffs, offsets, mask)
    scale = torch.tensor([1.0, 0.7, 1.3])
    # the closure and gap terms need sealed frames: random coefficients close a few
    for sc in (None, scale):
        tb = space.terms(head, y, b_basis, sc)
        td = space.terms(head, y, b_dense, sc)
        assert set(tb) == set(td) == {"mse", "vel", "lip", "closure", "gap"}
        for k in tb:
            assert float(tb[k].detach()) == pytest.approx(float(td[k].detach()), rel=2e-4, abs=1e-12), k
        gb = torch.autograd.grad(sum(tb.values()), [y, head.weight, head.bias])
        gd = torch.autograd.grad(sum(td.values()), [y, head.weight, head.bias])
        for a, b in zip(gb, gd, strict=True):
            torch.testing.assert_close(a, b, rtol=2e-3, atol=1e-9 * (1e6 if unit == "mm" else 1))
    # against the paper's definitions on dense tensors
    pred = head(y).reshape(B, T, V, 3)
    f = 1e6 if unit == "mm" else 1.0
    tb = space.terms(head, y, b_basis)
    assert float(tb["mse"].detach()) == pytest.approx(f * float(L.mse_loss(pred, offsets, mask).detach()), rel=2e-4)
    vel, lip = L.velocity_loss(pred, offsets, mask), L.lip_loss(pred, offsets, lips, mask)
    assert float(tb["vel"].detach()) == pytest.approx(f * float(vel.detach()), rel=2e-4)
    assert float(tb["lip"].detach()) == pytest.approx(f * float(lip.detach()), rel=2e-4)
    # validation errors: summed squared error per frame and per lip vertex
    sq_b, lip_b = space.errors(head, y[:1], _batches(coeffs[:1], offsets[:1], mask[:1])[0])
    err = ((pred[:1] - offsets[:1]) ** 2).sum(-1)[0]
    torch.testing.assert_close(sq_b, err.sum(-1), rtol=1e-3, atol=1e-12)
    torch.testing.assert_close(lip_b, err[:, lips], rtol=1e-3, atol=1e-12)


def _gaps(offsets, mask, head, y, pairs):
    """The lip-gap direction (3V,) written out from the pairs, the ground truth's and the
    prediction's gaps (B, T) and the sealed frames (gap at most 0.5 mm)."""
    gap = torch.zeros(3 * V)
    for u, low in pairs:
        gap[3 * u + 1] += 1 / 3
        gap[3 * low + 1] -= 1 / 3
    gt_gap = offsets.reshape(B, T, -1) @ gap
    pred_gap = head(y).reshape(B, T, -1) @ gap
    return gap, gt_gap, pred_gap, mask & (gt_gap <= 0.5e-3)


def test_closure_counts_only_sealed_frames_and_opening():
    basis, coeffs, offsets, mask, head, y, pairs, lips = _setup(1)
    space = MotionSpace(V, lips, basis=basis.numpy(), gap_pairs=pairs, unit="mm")
    _, gt_gap, pred_gap, sealed = _gaps(offsets, mask, head, y, pairs)
    assert 0 < int(sealed.sum()) < int(mask.sum())
    want = (torch.relu(pred_gap - gt_gap)[sealed] ** 2).mean() * 1e6
    got = space.terms(head, y, _batches(coeffs, offsets, mask)[0], want=("closure",))["closure"]
    assert float(got.detach()) == pytest.approx(float(want.detach()), rel=1e-3)


def test_gap_is_two_sided_over_all_frames_with_sealed_frames_weighted():
    basis, coeffs, offsets, mask, head, y, pairs, lips = _setup(1)
    gap, gt_gap, pred_gap, sealed = _gaps(offsets, mask, head, y, pairs)
    open_ = mask & ~sealed
    assert 0 < int(sealed.sum()) < int(mask.sum())
    # the prediction's gap on both sides of the ground truth's, so a one-sided term would differ
    diff = pred_gap - gt_gap
    assert bool((diff[mask] > 0).any()) and bool((diff[mask] < 0).any())
    sq = diff ** 2
    for sw in (1.0, 5.0):
        space = MotionSpace(V, lips, basis=basis.numpy(), gap_pairs=pairs, unit="mm", sealed_weight=sw)
        want = 1e6 * (sq[open_].sum() + sw * sq[sealed].sum()) / (int(open_.sum()) + sw * int(sealed.sum()))
        for batch in _batches(coeffs, offsets, mask):
            got = space.terms(head, y, batch, want=("gap",))
            assert set(got) == {"gap"}
            assert float(got["gap"].detach()) == pytest.approx(float(want.detach()), rel=1e-3)
    # a prediction equal to the ground truth has no gap error; padded frames never count
    exact = MotionSpace(V, lips, basis=basis.numpy(), gap_pairs=pairs, unit="mm")
    pad = offsets.clone()
    pad[~mask] = 1.0     # garbage in padded frames
    assert float(exact._gap_terms(gt_gap, gt_gap, mask, ("gap",))["gap"]) == 0.0
    noisy = pad.reshape(B, T, -1) @ gap
    assert float(exact._gap_terms(noisy, gt_gap, mask, ("gap",))["gap"]) == 0.0
    with pytest.raises(ValueError, match="sealed_weight"):
        MotionSpace(V, lips, gap_pairs=pairs, sealed_weight=0.0)


def test_stage1_objective_matches_the_reference_total():
    """Dense, unit m, no augmentation: the objective's total is losses.total_stage1_loss."""
    from memorytalker.media.face import load_face_asset
    from memorytalker.model import MemoryTalker
    from memorytalker.testing import tiny_model_config
    from memorytalker.training.objectives import Stage1Objective

    face = load_face_asset()
    torch.manual_seed(0)
    cfg = tiny_model_config(face.n_vertices, "unused")
    cfg.head = "motion"
    model = MemoryTalker(cfg).eval()
    with torch.no_grad():
        model.decoder.head.weight.normal_(0, 1e-3)
    w = torch.rand(2, 9, 52) * 0.3
    offsets = torch.from_numpy(np.stack([face.blend(x.numpy(), np.zeros_like(face.neutral)) for x in w]))
    mask = torch.ones(2, 9, dtype=torch.bool)
    hidden = torch.randn(2, 9, cfg.backbone.hidden_dim)
    tc = TrainConfig()
    dense = Batch(hidden, None, None, offsets, mask, None)
    basis = Batch(hidden, None, None, None, mask, None, torch.from_numpy(face.clamp_weights(w.numpy())))
    space = MotionSpace(face.n_vertices, face.lip_indices, basis=face.blendshapes)
    obj = Stage1Objective(model, tc, space)
    total, parts = obj(dense)
    total_b, parts_b = obj(basis)
    # the reference, on the same forward passes
    content = model.content(hidden)
    pred = model.decode(content, None).offsets
    f_m = model.encode_motion(offsets)
    scores = model.memory.value_scores(f_m)
    value = torch.softmax(scores, -1)
    ref, ref_parts = L.total_stage1_loss(
        pred, offsets, motion_features=f_m, recalled_value=model.memory.recall(value, model.memory.memory),
        value_address=value, key_logits=model.memory.key_kappa * model.mesh_rate(content).logits,
        teacher_pred=model.decode(content, recalled=f_m).offsets, mask=mask)
    assert float(total.detach()) == pytest.approx(float(ref.detach()), rel=1e-5)
    assert float(total_b.detach()) == pytest.approx(float(ref.detach()), rel=1e-3)
    for k in ("mse", "vel", "mem", "align", "mse_tf", "vel_tf"):
        assert parts[k] == pytest.approx(ref_parts[k], rel=1e-5), k
        assert parts_b[k] == pytest.approx(ref_parts[k], rel=2e-3), k
    assert set(obj.last_terms) == set(parts) - {"total"}
