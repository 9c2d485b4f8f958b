"""Speaker map: numpy PCA, silhouette, and feature collection on a tiny real model."""

from __future__ import annotations

import numpy as np
import pytest

from memorytalker.evaluation.metrics import silhouette
from memorytalker.studio import speaker_map as sm
from tests.helpers import tone, write_tone

# -- pure numpy -------------------------------------------------------------------------------


def test_speaker_from_filename():
    assert sm.speaker_from_filename("FaceTalk_170728_03272_TA_sentence01.wav") == "FaceTalk_170728_03272_TA"
    assert sm.speaker_from_filename("/x/S03_sentence12") == "S03"
    assert sm.speaker_from_filename("spk3_take2.wav") == "spk3"
    assert sm.speaker_from_filename("alice.wav") == "alice"


def test_pca_hand_line():
    X = np.array([[4.0, 7.0], [5.0, 7.0], [6.0, 7.0]])
    Y, ratio = sm.pca_2d(X)
    np.testing.assert_allclose(Y[:, 0], [-1.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(Y[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(ratio, [1.0, 0.0], atol=1e-12)
    # sign convention: negating the data negates the coordinates (components stay put)
    Yn, _ = sm.pca_2d(-X)
    np.testing.assert_allclose(Yn[:, 0], [1.0, 0.0, -1.0], atol=1e-12)
    # degenerate inputs
    Y1, r1 = sm.pca_2d(np.ones((3, 4)))
    assert np.all(Y1 == 0) and np.all(r1 == 0)
    Yd, rd = sm.pca_2d(np.array([[0.0], [2.0]]))
    np.testing.assert_allclose(Yd, [[-1, 0], [1, 0]])
    np.testing.assert_allclose(rd, [1, 0])
    with pytest.raises(sm.SpeakerMapError):
        sm.pca_2d(np.zeros((0, 3)))


def three_clusters(rng, per=20, d=6, noise=0.1):
    centres = np.zeros((3, d))
    centres[1, 0] = 10.0      # largest spread along axis 0
    centres[2, 1] = 4.0       # then axis 1
    X = np.concatenate([c + noise * rng.standard_normal((per, d)) for c in centres])
    labels = np.repeat(["a", "b", "c"], per)
    return X, labels


def test_pca_separates_three_clusters():
    rng = np.random.default_rng(0)
    X, labels = three_clusters(rng)
    Y, ratio = sm.pca_2d(X)
    assert Y.shape == (60, 2)
    assert ratio[0] > ratio[1] > 0 and ratio.sum() <= 1 + 1e-12
    assert ratio.sum() > 0.99          # the 2 centre directions hold almost all variance
    means = np.stack([Y[labels == k].mean(0) for k in "abc"])
    spread = max(Y[labels == k].std(0).max() for k in "abc")
    gaps = [np.linalg.norm(means[i] - means[j]) for i in range(3) for j in range(i + 1, 3)]
    assert min(gaps) > 20 * spread
    assert silhouette(Y, labels) > 0.9
    # PC1 is the axis-0 direction (sign: largest loading positive -> cluster b on the right)
    assert means[1, 0] > means[0, 0]


def test_silhouette_hand_case():
    X = np.array([[0.0], [1.0], [10.0], [11.0]])
    s = silhouette(X, ["a", "a", "b", "b"])
    expected = np.mean([9.5 / 10.5, 8.5 / 9.5, 8.5 / 9.5, 9.5 / 10.5])
    assert s == pytest.approx(expected, rel=1e-12)
    # singleton cluster contributes 0: point 3 alone
    s2 = silhouette(X, ["a", "a", "a", "b"])
    a0, b0 = (1 + 10) / 2, 11
    a1, b1 = (1 + 9) / 2, 10
    a2, b2 = (10 + 9) / 2, 1
    exp2 = np.mean([(b0 - a0) / max(a0, b0), (b1 - a1) / max(a1, b1), (b2 - a2) / max(a2, b2), 0.0])
    assert s2 == pytest.approx(exp2, rel=1e-12)
    assert np.isnan(silhouette(X, ["a"] * 4))
    assert np.isnan(silhouette(X, ["a", "b", "c", "d"]))
    with pytest.raises(sm.SpeakerMapError):
        silhouette(X, ["a", "b"])


def test_silhouette_separated_vs_shuffled():
    rng = np.random.default_rng(1)
    X, labels = three_clusters(rng, per=30)
    assert silhouette(X, labels) > 0.8
    shuffled = rng.permutation(labels)
    assert abs(silhouette(X, shuffled)) < 0.1


# -- collection with a real (tiny) model ---------------------------------------------------------


@pytest.fixture(scope="module")
def engine(tmp_path_factory):
    import torch

    torch.set_num_threads(1)
    from memorytalker.model.inference import Engine
    from memorytalker.testing import tiny_checkpoint

    return Engine.from_checkpoint(tiny_checkpoint(tmp_path_factory.mktemp("tiny")))


VOICE = {"envelope": (0.6, 0.4), "env_hz": 4.0}   # tests.helpers.tone's syllables here


@pytest.fixture(scope="module")
def wav_folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("wavs")
    for spk, f0 in (("A", 120.0), ("B", 260.0)):
        for sent in (1, 2):
            write_tone(d / f"{spk}_sentence{sent:02d}.wav", 0.5, f0 + 10 * sent, **VOICE)
    (d / "notes.txt").write_text("not audio")
    return d


def test_collect_from_folder(engine, wav_folder):
    calls = []
    pts = sm.collect_clip_features(engine, wav_folder, progress=lambda d, t: calls.append((d, t)))
    assert [p.name for p in pts] == ["A_sentence01", "A_sentence02", "B_sentence01", "B_sentence02"]
    assert [p.speaker for p in pts] == ["A", "A", "B", "B"]
    assert calls == [(0, 4), (1, 4), (2, 4), (3, 4), (4, 4)]
    n, c = engine.config.n_slots, engine.config.channels
    for p in pts:
        assert p.style_features.shape == (n,) and p.retrieved_mean.shape == (c,)
        assert np.all(np.isfinite(p.style_features)) and p.n_frames == 15
    # the point equals what the engine gives for that file
    from memorytalker.media.audio import load_audio

    r = engine.infer(load_audio(wav_folder / "B_sentence02.wav"))
    np.testing.assert_allclose(pts[3].style_features, r.style_features, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(pts[3].retrieved_mean, r.retrieved.mean(0), rtol=1e-5, atol=1e-6)

    m = sm.build_speaker_map(pts)
    assert m.style_xy.shape == (4, 2) and m.retrieved_xy.shape == (4, 2)
    assert m.speakers == ("A", "B")
    summary = m.summary()
    assert -1.0 <= summary["style_silhouette"] <= 1.0
    assert summary["style_ratio_pc1"] >= summary["style_ratio_pc2"]
    assert m.silhouette(["x", "y", "x", "y"]) == pytest.approx(
        silhouette(m.features("style"), ["x", "y", "x", "y"]))


def test_collect_waves_labels_and_cancel(engine):
    from memorytalker.utils.progress import Cancelled

    waves = [tone(0.5, 150, **VOICE), tone(0.5, 300, **VOICE), tone(0.5, 160, **VOICE)]
    pts = sm.collect_clip_features(engine, waves, ["p", "q", "p"])
    assert [p.speaker for p in pts] == ["p", "q", "p"] and pts[0].path is None
    with pytest.raises(sm.SpeakerMapError, match="2 speaker labels for 3 clips"):
        sm.collect_clip_features(engine, waves, ["p", "q"])
    done = []
    with pytest.raises(Cancelled):
        sm.collect_clip_features(engine, waves, ["p", "q", "p"], progress=lambda d, t: done.append(d),
                                 cancelled=lambda: len(done) >= 2)
    assert done == [0, 1]


def test_collect_from_dataset_split(engine, tmp_path):
    from memorytalker.data.datasets import open_dataset
    from memorytalker.testing import tiny_faceformer_corpus

    root = tiny_faceformer_corpus(tmp_path / "ff", seconds=0.4)
    ds = open_dataset(root, "train", kind="vocaset")
    pts = sm.collect_clip_features(engine, ds)
    assert len(pts) == len(ds) == 6
    assert [p.speaker for p in pts] == [info.subject for info in ds.infos]
    assert sm.build_speaker_map(pts).speakers == tuple(sorted(ds.subjects))
