"""Dataset loaders on tiny corpora built in tmp_path (FaceFormer VOCASET/BIWI, synthetic)."""

from __future__ import annotations

import json
import logging
import pickle
from pathlib import Path

import numpy as np
import pytest

from memorytalker.data.datasets import (
    BIWI_N_VERTICES,
    Sequence,
    check_alignment,
    open_dataset,
)
from memorytalker.data.faceformer import load_vertex_indices, parse_sequence_name
from memorytalker.errors import DatasetError
from tests.helpers import face_asset_or_skip, make_synthetic, write_noise

SR = 16000
TRAIN = "FaceTalk_170728_03272_TA"
VAL = "FaceTalk_170811_03275_TA"
TEST = "FaceTalk_170809_00138_TA"
V = 10


def make_faceformer(root: Path, seqs: dict[str, list[int]], *, v: int = V, src_fps: float = 60.0,
                    frames: int = 11, name: str = "{s}_sentence{n:02d}", seed: int = 0,
                    templates: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Write vertices_npy/, wav/ and templates.pkl; returns {stem: raw (frames, 3v) array}."""
    rng = np.random.default_rng(seed)
    (root / "vertices_npy").mkdir(parents=True, exist_ok=True)
    (root / "wav").mkdir(exist_ok=True)
    if templates is None:
        templates = {s: rng.standard_normal((v, 3)).astype(np.float32) for s in seqs}
    with (root / "templates.pkl").open("wb") as f:
        pickle.dump(templates, f)
    raw = {}
    for k, (subj, sentences) in enumerate(seqs.items()):
        for n in sentences:
            stem = name.format(s=subj, n=n)
            arr = rng.standard_normal((frames, 3 * v)).astype(np.float32)
            np.save(root / "vertices_npy" / f"{stem}.npy", arr)
            write_noise(root / "wav" / f"{stem}.wav", frames / src_fps, seed=k * 100 + n)
            raw[stem] = arr
    return raw


@pytest.fixture()
def voca(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray]]:
    root = tmp_path / "voca"
    raw = make_faceformer(root, {TRAIN: [1, 20, 21, 40, 41], VAL: [1, 20, 21, 40, 41],
                                 TEST: [1, 20, 21, 40, 41]})
    return root, raw


def _ids(ds) -> set[tuple[str, int]]:
    return {(i.subject, i.sentence) for i in ds.infos}


# ------------------------------------------------------------------------------ parsing


def test_parse_sequence_name():
    assert parse_sequence_name("FaceTalk_170728_03272_TA_sentence01") == (TRAIN, 1)
    assert parse_sequence_name("F2_e37") == ("F2", 37)
    assert parse_sequence_name("M6_40") == ("M6", 40)
    assert parse_sequence_name("S03_sentence12") == ("S03", 12)
    with pytest.raises(ValueError):
        parse_sequence_name("nosentence")


# ------------------------------------------------------------------------------ VOCASET


def test_vocaset_split_membership(voca):
    root, _ = voca
    train = open_dataset(root, "train")
    assert train.kind == "vocaset"
    assert _ids(train) == {(TRAIN, n) for n in (1, 20, 21, 40)}
    assert _ids(open_dataset(root, "val")) == {(VAL, 21), (VAL, 40)}
    assert _ids(open_dataset(root, "test")) == {(TEST, 21), (TEST, 40)}
    assert len(open_dataset(root, "all")) == 15
    # overrides replace the split's subjects / sentences
    sub = open_dataset(root, "all", subjects=[VAL], sentences=[1, 41])
    assert _ids(sub) == {(VAL, 1), (VAL, 41)}
    with pytest.raises(DatasetError, match="test_unseen"):
        open_dataset(root, "test_unseen")


def test_vocaset_frame_dropping_template_and_audio(voca):
    root, raw = voca
    ds = open_dataset(root, "train")
    i = ds.index_of(f"{TRAIN}_sentence21")
    seq = ds[i]
    assert isinstance(seq, Sequence)
    assert seq.fps == 30.0
    assert seq.n_frames == 6  # 11 frames at 60 fps -> frames 0,2,4,6,8,10
    expected = raw[f"{TRAIN}_sentence21"][::2].reshape(6, V, 3)
    np.testing.assert_array_equal(seq.vertices, expected)
    assert seq.vertices.dtype == np.float32
    with (root / "templates.pkl").open("rb") as f:
        templates = pickle.load(f)
    np.testing.assert_array_equal(seq.template, templates[TRAIN])
    assert seq.template.shape == (V, 3) and seq.template.dtype == np.float32
    assert seq.phone_labels is None and seq.style is None
    assert seq.subject == TRAIN and seq.sentence == 21
    assert seq.wav_path == root / "wav" / f"{TRAIN}_sentence21.wav"
    # audio: 11/60 s -> 5.5 frames at 30 fps vs 6 mesh frames: within tolerance
    assert check_alignment(seq) == pytest.approx(11 / 60 * 30 - 6, abs=1e-3)
    wav = seq.load_audio()
    assert wav.dtype == np.float32 and wav.shape == (round(11 / 60 * SR),)
    # an explicit source fps of 30: no dropping
    ds30 = open_dataset(root, "train", source_fps=30)
    assert ds30[i].n_frames == 11
    with pytest.raises(DatasetError, match="source_fps"):
        open_dataset(root, "train", source_fps=45)


def test_vertices_are_loaded_lazily(voca):
    root, _ = voca
    ds = open_dataset(root, "train")
    i = ds.index_of(f"{TRAIN}_sentence01")
    path = root / "vertices_npy" / f"{TRAIN}_sentence01.npy"
    path.write_bytes(b"garbage")  # after open: only the access notices
    with pytest.raises(DatasetError, match=path.name):
        ds[i]
    ds[ds.index_of(f"{TRAIN}_sentence20")]  # the others still load


def test_audio_mismatch_warns(tmp_path, caplog):
    root = tmp_path / "v"
    make_faceformer(root, {TRAIN: [1, 2]}, frames=60)  # 1 s
    write_noise(root / "wav" / f"{TRAIN}_sentence02.wav", 1.5)  # 45 frames vs 30
    with caplog.at_level(logging.WARNING):
        ds = open_dataset(root, "train")
    assert f"{TRAIN}_sentence02" in caplog.text
    assert f"{TRAIN}_sentence01" not in caplog.text
    report = dict(ds.alignment_report())
    assert list(report) == [f"{TRAIN}_sentence02"]
    assert report[f"{TRAIN}_sentence02"] == pytest.approx(15.0)
    seq = ds[ds.index_of(f"{TRAIN}_sentence02")]
    assert check_alignment(seq, tolerance_frames=20) == pytest.approx(15.0)
    with pytest.raises(DatasetError, match="sentence02.wav"):
        check_alignment(seq, strict=True)


# ------------------------------------------------------------------------------ BIWI


def test_biwi_splits_and_fps(tmp_path):
    root = tmp_path / "biwi"
    raw = make_faceformer(root, {"F2": [1, 32, 33, 36, 37, 40], "F1": [1, 37, 40]},
                          src_fps=25.0, frames=7, name="{s}_e{n:02d}")
    ds = open_dataset(root, "train", kind="biwi")
    assert ds.fps == 25.0 and ds.frame_step == 1
    assert _ids(ds) == {("F2", 1), ("F2", 32)}
    assert _ids(open_dataset(root, "val", kind="biwi")) == {("F2", 33), ("F2", 36)}
    assert _ids(open_dataset(root, "test", kind="biwi")) == {("F2", 37), ("F2", 40)}
    assert _ids(open_dataset(root, "test_unseen", kind="biwi")) == {("F1", 37), ("F1", 40)}
    seq = ds[ds.index_of("F2_e01")]
    assert seq.n_frames == 7  # no frame dropping at 25 fps
    np.testing.assert_array_equal(seq.vertices, raw["F2_e01"].reshape(7, V, 3))
    assert check_alignment(seq) == pytest.approx(0.0, abs=1e-3)
    # small V with BIWI subject names: auto-detects biwi
    assert open_dataset(root, "train").kind == "biwi"


def test_auto_detect_biwi_by_vertex_count(tmp_path):
    root = tmp_path / "b"
    make_faceformer(root, {"subjA": [37]}, v=BIWI_N_VERTICES, src_fps=25.0, frames=2)
    ds = open_dataset(root, "all")
    assert ds.kind == "biwi" and ds.n_vertices == BIWI_N_VERTICES
    assert ds[0].vertices.shape == (2, BIWI_N_VERTICES, 3)


def test_auto_detect_unsure_and_unknown(tmp_path):
    root = tmp_path / "x"
    make_faceformer(root, {"someone": [1]})
    with pytest.raises(DatasetError, match="give the dataset kind, vocaset or biwi"):
        open_dataset(root, "all")
    assert len(open_dataset(root, "all", kind="vocaset")) == 1
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DatasetError, match="vertices_npy"):
        open_dataset(empty, "train")
    with pytest.raises(DatasetError, match="not found"):
        open_dataset(tmp_path / "missing", "train")


# ------------------------------------------------------------------------------ bad input


def test_subject_without_template(tmp_path):
    root = tmp_path / "v"
    make_faceformer(root, {TRAIN: [1], VAL: [21]},
                    templates={TRAIN: np.zeros((V, 3), np.float32)})
    assert len(open_dataset(root, "train")) == 1  # VAL not selected: fine
    with pytest.raises(DatasetError, match=rf"{VAL}_sentence21\.npy"):
        open_dataset(root, "val")


def test_vertex_count_mismatch(tmp_path):
    root = tmp_path / "v"
    make_faceformer(root, {TRAIN: [1, 2]})
    np.save(root / "vertices_npy" / f"{TRAIN}_sentence02.npy", np.zeros((4, 3 * (V + 1)), np.float32))
    with pytest.raises(DatasetError, match=rf"sentence02\.npy.*{V} vertices"):
        open_dataset(root, "train")


def test_orphans_are_skipped_with_a_warning(tmp_path, caplog):
    root = tmp_path / "v"
    make_faceformer(root, {TRAIN: [1, 2, 3]})
    (root / "vertices_npy" / f"{TRAIN}_sentence02.npy").unlink()
    (root / "wav" / f"{TRAIN}_sentence03.wav").unlink()
    (root / "wav" / "README.wav").write_bytes(b"")
    with caplog.at_level(logging.WARNING):
        ds = open_dataset(root, "train")
    assert [i.sentence for i in ds.infos] == [1]
    assert f"{TRAIN}_sentence02.wav" in caplog.text   # wav without npy
    assert f"{TRAIN}_sentence03.npy" in caplog.text   # npy without wav
    assert "README.wav" in caplog.text                # unparsable name


def test_unreadable_files_raise(tmp_path):
    root = tmp_path / "v"
    make_faceformer(root, {TRAIN: [1, 2]})
    npy = root / "vertices_npy" / f"{TRAIN}_sentence02.npy"
    npy.write_bytes(npy.read_bytes()[:-8])  # truncated
    with pytest.raises(DatasetError, match="sentence02.npy.*truncated"):
        open_dataset(root, "train")
    npy.write_bytes(b"not an npy at all")
    with pytest.raises(DatasetError, match="sentence02.npy"):
        open_dataset(root, "train")
    make_faceformer(root, {TRAIN: [1, 2]})
    wav = root / "wav" / f"{TRAIN}_sentence01.wav"
    wav.write_bytes(b"RIFF0000WAVEjunk")
    with pytest.raises(DatasetError, match="sentence01.wav"):
        open_dataset(root, "train")
    assert len(open_dataset(root, "train", check_audio=False)) == 2
    (root / "templates.pkl").write_bytes(b"\x80\x04junk")
    with pytest.raises(DatasetError, match="templates.pkl"):
        open_dataset(root, "train")


def test_bad_template_shape_and_empty_split(tmp_path):
    root = tmp_path / "v"
    make_faceformer(root, {TRAIN: [1]}, templates={TRAIN: np.zeros((V, 2), np.float32)})
    with pytest.raises(DatasetError, match=rf"{TRAIN}.*templates\.pkl.*shape"):
        open_dataset(root, "train")
    root2 = tmp_path / "w"
    make_faceformer(root2, {TRAIN: [1]})
    with pytest.raises(DatasetError, match="no vocaset sequences for split 'val'"):
        open_dataset(root2, "val")
    with pytest.raises(DatasetError, match="unknown split"):
        open_dataset(root2, "training")


# ------------------------------------------------------------------------------ indices


def test_lip_and_upper_face_indices(tmp_path, voca):
    root, _ = voca
    ds = open_dataset(root, "train")
    assert ds.lip_indices is None and ds.upper_face_indices is None
    with pytest.raises(DatasetError, match="lip_indices"):
        ds.require_lip_indices()
    with pytest.raises(DatasetError, match="no upper-face vertex indices; give its upper-face indices"):
        ds.require_upper_face_indices()

    txt = tmp_path / "lve.txt"
    txt.write_text("3, 1\n2 7\n")
    npy = tmp_path / "fdd.npy"
    np.save(npy, np.array([9, 0, 0]))
    ds = open_dataset(root, "train", lip_indices=txt, upper_face_indices=npy)
    np.testing.assert_array_equal(ds.require_lip_indices(), [1, 2, 3, 7])
    np.testing.assert_array_equal(ds.require_upper_face_indices(), [0, 9])

    masks = tmp_path / "FLAME_masks.pkl"
    with masks.open("wb") as f:
        pickle.dump({"lips": np.array([4, 5]), "forehead": np.array([0, 1]),
                     "eye_region": np.array([1, 2]), "nose": np.array([6])}, f)
    ds = open_dataset(root, "train", lip_indices=masks)
    np.testing.assert_array_equal(ds.lip_indices, [4, 5])
    np.testing.assert_array_equal(ds.upper_face_indices, [0, 1, 2])

    np.testing.assert_array_equal(load_vertex_indices(np.arange(V) < 2, "lips", V), [0, 1])
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 99")
    with pytest.raises(DatasetError, match="bad.txt"):
        open_dataset(root, "train", lip_indices=bad)
    with pytest.raises(DatasetError, match="not found"):
        open_dataset(root, "train", lip_indices=tmp_path / "nope.npy")
    with masks.open("wb") as f:
        pickle.dump({"lips": np.array([4, 5])}, f)
    with pytest.raises(DatasetError, match="forehead"):
        open_dataset(root, "train", lip_indices=masks)


# ------------------------------------------------------------------------------ synthetic


def test_synthetic_corpus(tmp_path):
    asset, asset_path = face_asset_or_skip()
    from memorytalker.phonetics.phones import frame_phone_labels

    root = tmp_path / "synth"
    made = make_synthetic(root, asset, asset_path)
    ds = open_dataset(root, "train")
    assert ds.kind == "synthetic" and ds.fps == 30.0
    assert ds.subjects == ("S01", "S02") and len(ds) == 4
    assert [i.subject for i in open_dataset(root, "val").infos] == ["S03"]
    np.testing.assert_array_equal(ds.lip_indices, asset.lip_indices)
    np.testing.assert_array_equal(ds.upper_face_indices, asset.upper_face_indices)
    seq = ds[ds.index_of("S02_sentence02")]
    tmpl = made["templates"]["S02"]
    expected = asset.blend(made["weights"]["S02_sentence02"], tmpl)
    np.testing.assert_allclose(seq.vertices, expected, atol=1e-6)
    assert seq.vertices.shape == (9, asset.neutral.shape[0], 3)
    np.testing.assert_array_equal(seq.template, tmpl)
    assert dict(seq.style) == {"amplitude": 0.8, "lead": -0.01}
    phones = made["meta"]["utterances"][0]["phones"]
    np.testing.assert_array_equal(seq.phone_labels, frame_phone_labels(phones, 9, fps=30.0))
    assert seq.phone_labels.dtype == np.int64
    assert ds.triangles is not None

    # asset hash mismatch
    meta = json.loads((root / "metadata.json").read_text())
    meta["face_asset_sha256"] = "0" * 64
    (root / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="sha256"):
        open_dataset(root, "train")


def test_synthetic_missing_arkit(tmp_path):
    asset, asset_path = face_asset_or_skip()
    root = tmp_path / "synth"
    make_synthetic(root, asset, asset_path)
    (root / "arkit" / "S01_sentence02.npy").unlink()
    with pytest.raises(DatasetError, match="S01_sentence02.npy"):
        open_dataset(root, "train")
    assert len(open_dataset(root, "val")) == 1


def test_synthetic_missing_wav_is_skipped_and_reported(tmp_path, caplog):
    """One lost clip does not make the corpus unusable (compare picker, speaker map)."""
    asset, asset_path = face_asset_or_skip()
    root = tmp_path / "synth"
    make_synthetic(root, asset, asset_path)
    (root / "wav" / "S01_sentence02.wav").unlink()
    with caplog.at_level(logging.WARNING):
        ds = open_dataset(root, "train")
    assert [i.id for i in ds.infos] == ["S01_sentence01", "S02_sentence01", "S02_sentence02"]
    assert ds.skipped == ("S01_sentence02.wav: audio missing",)
    assert "S01_sentence02.wav" in caplog.text
    assert open_dataset(root, "val").skipped == ()


class _RunsCode:
    def __reduce__(self):
        import os

        return (os.getcwd, ())


@pytest.mark.parametrize("protocol", [2, 4, 5])
def test_templates_pickles_are_read_without_running_code(tmp_path, protocol):
    """numpy arrays in any pickle protocol (the synthetic corpus writes protocol 2, VOCASET's
    file is a Python-2 pickle) are read; anything that names a callable is refused."""
    import pickle

    from memorytalker.media.face import read_templates

    tpl = {"A": np.arange(12, dtype=np.float32).reshape(4, 3), "B": np.ones((4, 3), np.float64)}
    path = tmp_path / "templates.pkl"
    path.write_bytes(pickle.dumps(tpl, protocol=protocol))
    got = read_templates(path)
    assert set(got) == {"A", "B"} and np.array_equal(got["A"], tpl["A"])
    path.write_bytes(pickle.dumps({"A": _RunsCode()}, protocol=protocol))
    with pytest.raises(DatasetError, match="refused posix.getcwd"):
        read_templates(path)
