"""Metrics against hand-computed values on tiny arrays (worked numbers in the comments)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from memorytalker.errors import MemoryTalkerError
from memorytalker.evaluation import metrics as M
from tests.helpers import approx

SQRT2 = 1.4142135623730951


def tiny_pred() -> np.ndarray:
    """2 frames x 3 vertices; GT is all zeros.

    frame 0: v0=(1,0,0) v1=(0,2,0) v2=0        -> squared errors [1, 4, 0]
    frame 1: v0=0       v1=(1,1,0) v2=(0,0,3)  -> squared errors [0, 2, 9]
    """
    p = np.zeros((2, 3, 3))
    p[0, 0] = [1, 0, 0]
    p[0, 1] = [0, 2, 0]
    p[1, 1] = [1, 1, 0]
    p[1, 2] = [0, 0, 3]
    return p


GT0 = np.zeros((2, 3, 3))
LIPS = [0, 1]


def test_lve_hand():
    # per-frame max over lips: max(1,4)=4, max(0,2)=2 -> mean 3
    assert M.lve(tiny_pred(), GT0, LIPS) == approx(3.0)
    # symmetric in pred/gt
    assert M.lve(GT0, tiny_pred(), LIPS) == approx(3.0)


def test_lip_max_l2_hand():
    # sqrt of per-frame max: 2, sqrt 2 -> (2 + 1.41421)/2 = 1.7071068
    assert M.lip_max_l2(tiny_pred(), GT0, LIPS) == approx((2 + SQRT2) / 2)
    assert M.lip_max_l2(tiny_pred(), GT0, LIPS) == approx(1.7071068, rel=1e-7)


def test_mean_lip_error_hand():
    # lip L2 errors 1, 2, 0, sqrt 2 -> 1.1035534
    assert M.mean_lip_error(tiny_pred(), GT0, LIPS) == approx((3 + SQRT2) / 4)
    assert M.mean_lip_error(tiny_pred(), GT0, LIPS) == approx(1.1035534, rel=1e-7)


def test_fve_hand():
    # frame means 5/3 and 11/3 -> 8/3
    assert M.fve(tiny_pred(), GT0) == approx(8 / 3)


def fdd_case():
    """3 frames x 2 vertices, template v0=(1,0,0), v1=0 (CodeTalker's squared motion norms).

    GT:   v0 x = 1, 0, 3  -> squared motion norms 0, 1, 4 -> std sqrt(26)/3 = 1.6996732
          v1 y = 1, 1, 1  -> 1, 1, 1                      -> std 0
    pred: v0 = template   -> std 0
          v1 y = 0, -2, 0 -> 0, 4, 0                      -> std sqrt(32)/3 = 1.8856181
    S_gt = 0.8498366, S_pred = 0.9428090, FDD = S_gt - S_pred = -0.0929724
    """
    tpl = np.array([[1.0, 0, 0], [0, 0, 0]])
    gt = np.zeros((3, 2, 3))
    gt[:, 0, 0] = [1, 0, 3]
    gt[:, 1, 1] = [1, 1, 1]
    pred = np.zeros((3, 2, 3))
    pred[:, 0] = tpl[0]
    pred[:, 1, 1] = [0, -2, 0]
    return pred, gt, tpl


FDD_EXPECTED = (math.sqrt(26) - math.sqrt(32)) / 6


def test_fdd_hand_signed_and_abs():
    pred, gt, tpl = fdd_case()
    assert FDD_EXPECTED == approx(-0.0929724, rel=1e-6)
    assert M.fdd(pred, gt, tpl, [0, 1]) == approx(FDD_EXPECTED)
    assert M.fdd(pred, gt, tpl, [0, 1], absolute=True) == approx(-FDD_EXPECTED)
    # upper face = vertex 0 only: sqrt(26)/3 - 0
    assert M.fdd(pred, gt, tpl, [0]) == approx(math.sqrt(26) / 3)
    # units m^2: scaling every motion by 10 scales FDD by 100
    assert M.fdd(tpl + 10 * (pred - tpl), tpl + 10 * (gt - tpl), tpl, [0, 1]) == approx(100 * FDD_EXPECTED)
    with pytest.raises(ValueError, match="template"):
        M.fdd(pred, gt, tpl[:1], [0])


def test_dtw_three_frame_hand():
    # 1-D features p = [0, 0, 1], g = [0, 1, 2]; cost |p_i - g_j|:
    #   [[0,1,2],[0,1,2],[1,0,1]]; accumulated D: D[2,2] = 1 via (0,0),(1,0),(2,1),(2,2)
    total, length = M.dtw(np.array([[0.0], [0.0], [1.0]]), np.array([[0.0], [1.0], [2.0]]))
    assert total == approx(1.0)
    assert length == 4


def test_ldtw_three_frame_hand_lips():
    # the same trajectories on lip vertex 0 (x axis); vertex 1 is not a lip and differs wildly
    pred = np.zeros((3, 2, 3))
    gt = np.zeros((3, 2, 3))
    pred[:, 0, 0] = [0, 0, 1]
    gt[:, 0, 0] = [0, 1, 2]
    gt[:, 1, :] = 50.0
    # total 1 over 4 path cells -> 0.25; frame-wise mean distance = (0 + 1 + 1)/3 = 0.667
    assert M.ldtw(pred, gt, [0]) == approx(0.25)
    # two identical lip vertices: feature distance scales by sqrt 2
    pred2 = np.repeat(pred[:, :1], 2, axis=1)
    gt2 = np.repeat(gt[:, :1], 2, axis=1)
    assert M.ldtw(pred2, gt2, [0, 1]) == approx(0.25 * SQRT2)


def test_ldtw_identity_shift_and_lengths():
    rng = np.random.default_rng(0)
    t = np.arange(40)
    gt = np.zeros((40, 4, 3))
    gt[:, :, 1] = np.sin(t / 3.0)[:, None] * np.array([1.0, 0.8, 0.5, 0.2]) * 0.01
    gt[:, 3] += rng.normal(0, 1e-4, size=(40, 3))
    assert M.ldtw(gt, gt, [0, 1, 2]) == 0.0
    shifted = np.concatenate([gt[:1], gt[:-1]])  # one-frame delay
    framewise = float(np.mean(np.linalg.norm((shifted - gt)[:, :3].reshape(40, -1), axis=1)))
    d = M.ldtw(shifted, gt, [0, 1, 2])
    assert 0.0 <= d < 0.25 * framewise
    # different lengths are allowed
    assert M.ldtw(gt[:30], gt, [0, 1]) >= 0.0


def test_mouth_opening_amplitude_hand():
    # upper lip y = 1; lower lip y = 1, .5, 0, .5, 1 -> gap 0, .5, 1, .5, 0
    # sorted [0,0,.5,.5,1]: p95 at rank 3.8 = .5 + .8 * .5 = .9; p5 at rank .2 = 0 -> .9
    v = np.zeros((5, 4, 3))
    v[:, 0, 1] = 1.0
    v[:, 1, 1] = [1, 0.5, 0, 0.5, 1]
    assert M.mouth_opening_amplitude(v, [[0, 1]]) == approx(0.9)
    assert M.mouth_opening_amplitude(v, [[0, 1]], low=0, high=100) == approx(1.0)
    # a second, constant pair (gap .2) halves the amplitude: .45
    v[:, 2, 1] = 0.2
    assert M.mouth_opening_amplitude(v, [[0, 1], [2, 3]]) == approx(0.45)
    # swapping upper/lower does not change it
    assert M.mouth_opening_amplitude(v, [[1, 0]]) == approx(0.9)
    with pytest.raises(ValueError, match=r"\(P, 2\)"):
        M.mouth_opening_amplitude(v, [0, 1])


def test_pearson_hand():
    # x=[1,2,3], y=[2,4,7]: sum dxdy = 5, sum dx^2 = 2, sum dy^2 = 114/9 -> r = 5 / sqrt(228/9)
    r = M.pearson_r([1, 2, 3], [2, 4, 7])
    assert r == approx(5 / math.sqrt(228 / 9))
    assert r == approx(0.9933993, rel=1e-6)
    assert M.pearson_r([1, 2, 3], [3, 2, 1]) == approx(-1.0)
    assert math.isnan(M.pearson_r([1, 1, 1], [1, 2, 3]))
    with pytest.raises(ValueError, match="at least 2"):
        M.pearson_r([1], [1])
    with pytest.raises(ValueError, match="same length"):
        M.pearson_r([1, 2], [1, 2, 3])


def test_shape_errors_raise_valueerror_and_memorytalkererror():
    with pytest.raises(ValueError, match="same shape"):
        M.lve(np.zeros((2, 3, 3)), np.zeros((3, 3, 3)), LIPS)
    with pytest.raises(MemoryTalkerError, match=r"\(T, V, 3\)"):
        M.fve(np.zeros((2, 9)), np.zeros((2, 9)))
    with pytest.raises(ValueError, match="lip_indices"):
        M.lve(GT0, GT0, [0, 3])
    with pytest.raises(ValueError, match="NaN"):
        M.fve(np.full((1, 1, 3), np.nan), np.zeros((1, 1, 3)))
    with pytest.raises(ValueError, match="cell limit"):
        M.dtw(np.zeros((10, 1)), np.zeros((10, 1)), max_cells=50)


def test_accumulator_corpus_level_over_all_frames():
    acc = M.MetricAccumulator(lip_indices=LIPS, upper_face_indices=[0, 1], lip_gap_pairs=[[0, 1]])
    # sequence A: the 2-frame case (per-frame LVE 4, 2; FVE 5/3, 11/3; lip L2 1, 2, 0, sqrt2)
    acc.add(tiny_pred(), GT0, np.zeros((3, 3)), seq_id="A")
    # sequence B: 1 frame, lip v0 error (3,1,0) -> squared 10, v1 exact; v2 error 2 -> sq 4
    pb = np.zeros((1, 3, 3))
    pb[0, 0] = [3, 1, 0]
    pb[0, 2] = [0, 2, 0]
    acc.add(pb, np.zeros((1, 3, 3)), np.zeros((3, 3)), seq_id="B")
    res = acc.results()
    # all 3 frames: (4 + 2 + 10)/3 = 16/3 (a mean of per-sequence means would be 6.5)
    assert res["lve"] == approx(16 / 3)
    assert res["lip_max_l2"] == approx((2 + SQRT2 + math.sqrt(10)) / 3)
    assert res["mean_lip_error"] == approx((1 + 2 + 0 + SQRT2 + math.sqrt(10) + 0) / 6)
    # FVE frames: 5/3, 11/3, (10 + 0 + 4)/3 -> (30/3)/3 = 10/3
    assert res["fve"] == approx(10 / 3)
    assert res["n_frames"] == 3 and res["n_sequences"] == 2
    assert acc.per_sequence[0]["id"] == "A" and acc.per_sequence[1]["lve"] == approx(10.0)
    assert "ldtw" in res and "fdd" in res and "mouth_amplitude_r" in res
    assert len(acc) == 2


def test_accumulator_fdd_mean_over_sequences_and_amplitude_r():
    pred, gt, tpl = fdd_case()
    acc = M.MetricAccumulator(lip_indices=[0], upper_face_indices=[0, 1], compute_ldtw=False)
    acc.add(pred, gt, tpl)  # FDD -0.0929724
    acc.add(gt, gt, tpl)  # FDD 0
    res = acc.results()
    assert res["fdd"] == approx(FDD_EXPECTED / 2)
    assert "ldtw" not in res and "mouth_amplitude_r" not in res

    # amplitudes: GT openings 1, 2, 3 (gap = a * [0, 1, 0, ...]), predictions 1, 2.5, 2.9
    acc2 = M.MetricAccumulator(lip_indices=[0, 1], lip_gap_pairs=[[0, 1]], compute_ldtw=False)
    for a_gt, a_pr in [(1.0, 1.0), (2.0, 2.5), (3.0, 2.9)]:
        g = np.zeros((3, 2, 3))
        g[:, 1, 1] = [0, -a_gt, 0]
        p = np.zeros((3, 2, 3))
        p[:, 1, 1] = [0, -a_pr, 0]
        acc2.add(p, g)
    # gap = upper y - lower y = 0, a, 0; sorted [0, 0, a]: p95 at rank 1.9 = 0.9 a, p5 at
    # rank 0.1 = 0 -> amplitude 0.9 a (GT 0.9, 1.8, 2.7), a linear map of a, so
    # r = pearson([1, 2.5, 2.9], [1, 2, 3]): dx = [-1.1333, .3667, .7667], dy = [-1, 0, 1],
    # sum dx dy = 1.9, sum dx^2 = 2.00667, sum dy^2 = 2 -> r = 1.9 / sqrt(4.01333) = 0.948421
    assert acc2.per_sequence[1]["amp_gt"] == approx(1.8)
    assert acc2.results()["mouth_amplitude_r"] == approx(0.948421, rel=1e-6)

    with pytest.raises(ValueError, match="no sequence"):
        M.MetricAccumulator(lip_indices=[0]).results()


def test_format_table_units_and_scales():
    res = {"lve": 3.0e-5, "fdd": 2.0e-7, "ldtw": 0.0015, "mouth_amplitude_r": 0.5, "n_sequences": 4.0}
    table = M.format_table(res)
    lines = table.splitlines()
    assert len(lines) == 3
    assert "LVE (×1e-5 m²)" in lines[0]
    assert "FDD (×1e-7 m²)" in lines[0]
    assert "LDTW (mm)" in lines[0]
    assert lines[1].startswith("|---|")
    # 3e-5 / 1e-5 = 3.000; 2e-7 / 1e-7 = 2.000; 1.5 mm; r unscaled; count as an integer
    assert lines[2] == "| model | 3.000 | 2.000 | 1.500 | 0.500 | 4 |"
    rows = {"no memory": {"lve": 5e-5}, "+ stage 2": {"lve": 2.5e-5, "fve": 1e-5}}
    t2 = M.format_table(rows, dataset="vocaset").splitlines()
    assert t2[2] == "| no memory | 5.000 | - |"
    assert t2[3] == "| + stage 2 | 2.500 | 10.000 |"  # VOCASET FVE is printed x1e-6
    assert "FVE (×1e-6 m²)" in t2[0]
    biwi = M.format_table({"lve": 4.9e-4}, dataset="biwi")
    assert "LVE (×1e-4 mm²)" in biwi and "| 4.900 |" in biwi
    with pytest.raises(ValueError, match="unknown dataset"):
        M.format_table(res, dataset="nope")
    assert M.SCALES["synthetic"]["lve"] == 1e-5 and M.SCALES["biwi"]["fdd"] == 1e-5


def test_eval_help_names_the_definitions(capsys):
    from memorytalker.cli import main

    with pytest.raises(SystemExit):
        main(["eval", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "squared motion norm" in text and "x1e-6" in text
    assert "LDTW" in text and "this project's definitions" in text


def test_eval_explains_nan_and_warns_on_a_handful_of_utterances():
    from memorytalker.evaluation import evaluate as ev

    assert ev.few_utterances_warning(ev.FEW_UTTERANCES) == []
    (w,) = ev.few_utterances_warning(2)
    assert "rest on 2 utterance(s)" in w and "too narrow" in w
    assert ev._value(float("nan"), ev.nan_reason("mouth_amplitude_r", 2)).startswith(
        "nan (a correlation over 2 utterance(s) needs at least 3")
    assert ev._value(0.12345) == "0.123" and ev._value(-0.5, "why", 2) == "-0.50"
    assert ev.nan_reason("unknown", 5) == "nan: undefined on this split"
