"""Comparison view core: shared clock, per-vertex errors, live LVE/FVE, topology, GT panes."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from memorytalker.errors import DatasetError, TemplateError
from memorytalker.evaluation.metrics import MetricInputError
from memorytalker.studio import compare as cmp


def seq_of(t, v=4, start=0.0):
    """(t, v, 3) vertices whose frame k is filled with start + k."""
    return (start + np.arange(t, dtype=np.float32))[:, None, None] * np.ones((1, v, 3), np.float32)


def test_align_lengths_and_frame_of_hold_last():
    a, b = seq_of(3), seq_of(5, start=10)
    assert cmp.align_lengths([a, b]) == 5
    assert cmp.align_lengths({"a": a}) == 3
    assert float(cmp.frame_of(a, 1)[0, 0]) == 1.0
    assert float(cmp.frame_of(a, 4)[0, 0]) == 2.0     # past its end: holds the last frame
    assert float(cmp.frame_of(a, -3)[0, 0]) == 0.0
    assert float(cmp.frame_of(b, 4)[0, 0]) == 14.0
    src = cmp.ComparisonSource("gt", gt_vertices=b)
    assert cmp.align_lengths([src, a]) == 5 and src.n_frames == 5
    with pytest.raises(ValueError):
        cmp.align_lengths([])
    assert cmp.frame_at_time(0.0, 30, 10) == 0
    assert cmp.frame_at_time(0.1, 30, 10) == 3
    assert cmp.frame_at_time(5.0, 30, 10) == 9


def test_per_vertex_error_mm_hand():
    gt = np.zeros((3, 3))
    pred = gt.copy()
    pred[1] = [0.003, 0.004, 0.0]          # 5 mm
    pred[2] = [0.0, 0.0, -0.001]           # 1 mm
    np.testing.assert_allclose(cmp.per_vertex_error_mm(pred, gt), [0.0, 5.0, 1.0], rtol=1e-6)
    with pytest.raises(MetricInputError):
        cmp.per_vertex_error_mm(pred, np.zeros((4, 3)))


def test_live_errors_hand():
    gt = np.zeros((3, 2, 3))
    pred = gt.copy()
    pred[:, 0, 0] = [0.001, 0.002, 0.003]  # lip vertex 0 errors 1, 2, 3 mm; vertex 1 exact
    lips = np.array([0])
    e1 = cmp.live_errors(pred, gt, lips, upto_frame=1)
    assert e1["frames"] == 2
    assert e1["lve"] == pytest.approx((1e-6 + 4e-6) / 2)
    assert e1["fve"] == pytest.approx((1e-6 / 2 + 4e-6 / 2) / 2)
    e_all = cmp.live_errors(pred, gt, lips)
    assert e_all["lve"] == pytest.approx(14e-6 / 3)
    assert cmp.live_errors(pred, gt, lips, upto_frame=99) == e_all
    assert cmp.live_errors(pred, gt, lips, upto_frame=0)["lve"] == pytest.approx(1e-6)
    # different lengths: common prefix
    longer = np.concatenate([gt, np.ones((2, 2, 3))])
    assert cmp.live_errors(pred, longer, lips) == pytest.approx(e_all)
    with pytest.raises(MetricInputError):
        cmp.live_errors(pred, np.zeros((3, 5, 3)), lips)


def test_check_same_topology():
    tri = np.array([[0, 1, 2], [1, 2, 3]])
    cmp.check_same_topology([(4, tri), (seq_of(2, 4), tri), seq_of(3, 4)])
    cmp.check_same_topology([seq_of(2)])
    with pytest.raises(TemplateError, match=r"'wide' has 5 vertices, 'ref' has 4"):
        cmp.check_same_topology({"ref": seq_of(2, 4), "wide": seq_of(2, 5)})
    with pytest.raises(TemplateError, match="different triangles"):
        cmp.check_same_topology({"a": (4, tri), "b": (4, tri[::-1])})
    with pytest.raises(TemplateError, match="different triangles"):
        cmp.check_same_topology({"a": (4, None), "b": (4, tri), "c": (4, tri[:1])})
    src = cmp.ComparisonSource("p", gt_vertices=seq_of(2, 4), triangles=tri)
    with pytest.raises(TemplateError):
        cmp.check_same_topology([src, (4, np.array([[0, 1, 3], [1, 2, 3]]))])


def test_source_requires_content():
    with pytest.raises(ValueError):
        cmp.ComparisonSource("empty")
    with pytest.raises(ValueError):
        cmp.ComparisonSource("p", gt_vertices=None, result=SimpleNamespace(vertices=seq_of(2))).ground_truth()


# -- ground truth pane with a real (tiny) model on a tiny VOCASET-layout corpus ------------------


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    from memorytalker.data.datasets import open_dataset
    from memorytalker.testing import tiny_faceformer_corpus

    root = tiny_faceformer_corpus(tmp_path_factory.mktemp("ff"), n_vertices=24, seconds=0.5)
    return open_dataset(root, "train", kind="vocaset", lip_indices=root / "lips.npy")


@pytest.fixture(scope="module")
def engine(tmp_path_factory, corpus):
    import torch

    torch.set_num_threads(1)
    from memorytalker.model.inference import Engine
    from memorytalker.testing import tiny_checkpoint

    tpl = corpus.templates[corpus.subjects[0]]
    return Engine.from_checkpoint(tiny_checkpoint(tmp_path_factory.mktemp("tiny"), template=tpl))


def test_ground_truth_result(engine, corpus):
    seq = corpus[0]
    src = cmp.ground_truth_result(seq, engine)
    assert src.result.n_frames == seq.n_frames == src.gt_vertices.shape[0]
    np.testing.assert_array_equal(src.gt_vertices, seq.vertices)
    np.testing.assert_array_equal(src.result.template, seq.template)
    assert src.result.value_address is not None
    assert src.audio_path == seq.wav_path and src.name == seq.id
    gt_pane = src.ground_truth()
    assert gt_pane.result is None and gt_pane.vertices is src.gt_vertices
    panes = [src, gt_pane]
    cmp.check_same_topology(panes)
    assert cmp.align_lengths(panes) == seq.n_frames
    err = cmp.live_errors(src.vertices, gt_pane.vertices, corpus.lip_indices, upto_frame=5)
    assert err["frames"] == 6 and np.isfinite(err["lve"]) and err["lve"] > 0
    e_mm = cmp.per_vertex_error_mm(cmp.frame_of(src, 5), cmp.frame_of(gt_pane, 5))
    assert e_mm.shape == (24,) and np.all(e_mm >= 0)


def test_ground_truth_result_rejects_misfits(engine, corpus):
    seq = corpus[0]
    bad = SimpleNamespace(id="odd", vertices=np.zeros((3, 10, 3), np.float32), fps=30.0)
    with pytest.raises(TemplateError, match="odd"):
        cmp.ground_truth_result(bad, engine)
    slow = SimpleNamespace(id="slow", vertices=seq.vertices, fps=25.0, template=seq.template,
                           wav_path=seq.wav_path, load_audio=seq.load_audio)
    with pytest.raises(DatasetError, match="25 fps"):
        cmp.ground_truth_result(slow, engine)


def test_ground_truth_alone_with_errors_over_time_across_meshes(engine, corpus, tmp_path):
    """A dataset sequence's ground truth compared without the main window's clip: a model of
    another mesh on the same clip gets the lip-gap difference once both meshes' lip pairs are
    known; a model of the ground truth's mesh its max lip-vertex error per frame."""
    from memorytalker.media.face import load_face_asset
    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.jobs import SyncRunner
    from memorytalker.studio.session import Session
    from memorytalker.testing import tiny_checkpoint

    seq = corpus[0]
    s = Session(SyncRunner(), TimerClock(), engine=engine)
    s.open_audio(seq.wav_path)
    c = cmp.Comparison(s)
    errors = []
    c.subscribe("error", errors.append)
    c.add_checkpoint(tiny_checkpoint(tmp_path / "face"))       # the bundled face: 4706 vertices
    c.remove(0)                                                # without the main clip
    c.add_dataset_sequence(None, "train", seq.id, dataset=corpus, ground_truth_only=True)
    assert not errors, errors
    face, gt = c.panes
    assert (face.kind, gt.kind) == ("checkpoint", "ground_truth") and c.ground_truth_pane is gt
    assert (face.n_vertices, gt.n_vertices) == (4706, 24) and not c.same_mesh(face, gt)
    np.testing.assert_array_equal(np.asarray(gt.result.vertices), seq.vertices)
    np.testing.assert_array_equal(c.lip_indices(gt), corpus.lip_indices)   # the dataset's lip set
    curves, notes = c.error_curves()
    assert curves == [] and "no lip pairs known for the 24-vertex mesh" in notes[0]
    assert gt.lip_gap_at(0) is None and face.lip_gap_at(0) is not None
    # lip pairs for the 24-vertex mesh: the lip-gap difference, frame by frame
    pairs = np.array([[corpus.lip_indices[0], corpus.lip_indices[1]]])
    c.set_lip_set(24, lip_pairs=pairs)
    (curve,), notes = c.error_curves()
    assert curve.pane is face and curve.what == "lip-gap difference" and notes == []
    g = np.asarray(seq.vertices, np.float64)
    gt_gap = (g[:, pairs[0, 0], 1] - g[:, pairs[0, 1], 1]) * 1000
    face_gap = load_face_asset().lip_gap(np.asarray(face.result.vertices)) * 1000
    t = min(gt_gap.size, face_gap.size)
    np.testing.assert_allclose(curve.values, np.abs(face_gap[:t] - gt_gap[:t]), atol=1e-6)
    c.set_lip_set(24, lip_pairs=[[0, 99]])                     # not on this mesh: refused
    assert "do not fit a mesh of 24 vertices" in errors[-1]
    # the main clip's model is on the ground truth's mesh: its max lip-vertex error per frame
    assert c.add_main()
    main = c.panes[0]
    curves, _ = c.error_curves()
    mine = next(k for k in curves if k.pane is main)
    v = np.asarray(main.result.vertices, np.float64)
    t = min(v.shape[0], g.shape[0])
    want = (np.linalg.norm(v[:t] - g[:t], axis=-1) * 1000)[:, corpus.lip_indices].max(axis=1)
    assert mine.what == "max lip-vertex error"
    np.testing.assert_allclose(mine.values, want, rtol=1e-6)
    # LVE is the mean of that error squared (m^2)
    assert float(np.mean((mine.values / 1000) ** 2)) == pytest.approx(
        cmp.live_errors(v[:t], g[:t], corpus.lip_indices)["lve"], rel=1e-6)
    c.close()
