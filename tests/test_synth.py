"""Visemes (lip seal, opening, style) and the synthetic corpus (layout, metadata, determinism)."""

from __future__ import annotations

import argparse
import json
import pickle
import shutil

import numpy as np
import pytest
import soundfile as sf

from memorytalker.data import synth
from memorytalker.data.phones import PHONES, frame_phone_labels
from memorytalker.data.speech import VoiceSpec, synthesize
from memorytalker.data.visemes import ARKIT_NAMES, SpeakingStyle, arkit_weights, seal_mask
from memorytalker.errors import MemoryTalkerError
from memorytalker.media.face import load_face_asset, default_face_asset

pytestmark = [
    pytest.mark.skipif(shutil.which("espeak-ng") is None or shutil.which("flite") is None,
                       reason="needs the Debian packages espeak-ng and flite"),
    pytest.mark.skipif(not default_face_asset().is_file(), reason="needs assets/face/head.npz"),
]


@pytest.fixture(scope="module")
def face():
    return load_face_asset()


@pytest.fixture(scope="module")
def utterances():
    text = "Bob may move the map. Father parked far from the farm."
    return [synthesize(text, VoiceSpec("espeak", "en-us+m3")),
            synthesize(text, VoiceSpec("flite", "slt"))]


def _gap_mm(face, phones, n, style=SpeakingStyle()):
    w = arkit_weights(phones, n, 30.0, style, face.blendshape_names)
    return face.lip_gap(face.blend(w)) * 1000, w


def test_arkit_names_match_face(face):
    assert tuple(face.blendshape_names) == ARKIT_NAMES


def test_bilabials_seal_and_open_vowels_open(face, utterances):
    for utt in utterances:
        n = max(1, round(len(utt.wav) / 16000 * 30))
        for style in (SpeakingStyle(), SpeakingStyle(amplitude=1.4, protrusion=0.8, smoothness=1.3,
                                                      lead_s=0.02, asymmetry=0.1, rest_jaw=0.05)):
            gap, w = _gap_mm(face, utt.phones, n, style)
            assert w.shape == (n, 52) and w.dtype == np.float32
            assert w.min() >= 0 and w.max() <= 1
            sealed = seal_mask(utt.phones, n, 30.0, style.lead_s)
            assert sealed.sum() >= 8                        # b, b, m, m, m, p, p, m, ...
            assert np.abs(gap[sealed]).max() < 1.0          # lips sealed on /p b m/
            labels = np.array(PHONES)[frame_phone_labels(utt.phones, n)]
            open_v = np.isin(labels, ["aa", "ae"])
            assert open_v.sum() >= 6
            assert np.median(gap[open_v]) > 8.0 and gap[open_v].max() > 12.0
            assert gap[-1] < 2.5                            # closes into the final silence


def test_style_amplitude_and_smoothness(face, utterances):
    utt = utterances[0]
    n = max(1, round(len(utt.wav) / 16000 * 30))
    means = [_gap_mm(face, utt.phones, n, SpeakingStyle(amplitude=a))[0].mean()
             for a in (0.6, 1.0, 1.4)]
    assert means[0] < means[1] < means[2]
    assert means[2] > 1.6 * means[0]
    rough = [np.abs(np.diff(_gap_mm(face, utt.phones, n, SpeakingStyle(smoothness=s))[1],
                            axis=0)).mean() for s in (0.6, 1.4)]
    assert rough[1] < rough[0]
    # protrusion: more pucker/funnel, less smile
    ix = {k: i for i, k in enumerate(face.blendshape_names)}
    _, w_pro = _gap_mm(face, utt.phones, n, SpeakingStyle(protrusion=1.0))
    _, w_spr = _gap_mm(face, utt.phones, n, SpeakingStyle(protrusion=-1.0))
    assert w_pro[:, ix["mouthPucker"]].sum() > 2 * w_spr[:, ix["mouthPucker"]].sum()
    assert w_pro[:, ix["mouthSmileLeft"]].sum() < 0.5 * w_spr[:, ix["mouthSmileLeft"]].sum()


def test_split_counts_and_speakers():
    assert synth.split_counts(12) == (8, 2, 2)
    assert synth.split_counts(20) == (16, 2, 2)
    assert synth.split_counts(2) == (1, 0, 1)
    specs = synth.speaker_specs(12)
    assert [s.name for s in specs] == [f"S{i:02d}" for i in range(1, 13)]
    splits = [s.split for s in specs]
    assert splits.count("train") == 8 and splits.count("val") == 2 and splits.count("test") == 2
    train = [s.voice for s in specs if s.split == "train"]
    assert {v.engine for v in train} == {"espeak", "flite"}
    for t in (s.voice for s in specs if s.split == "test"):
        assert all(t.voice != v.voice for v in train)                     # unseen voice
        assert all((t.pitch, t.speed, t.amplitude) != (v.pitch, v.speed, v.amplitude) for v in train)
        assert all(t.amplitude != v.amplitude for v in train)             # unseen knob values
    for n in (12, 30):
        used = {(s.voice.engine, s.voice.voice) for s in synth.speaker_specs(n)}
        assert not used & set(synth.HELD_OUT_VOICES)
    amps = [synth.amplitude_style(a) for a in (40, 55, 100, 175, 250)]
    assert amps[0] == amps[1] == pytest.approx(0.6) and amps[3] == amps[4] == pytest.approx(1.4)
    assert amps[1] < amps[2] < amps[3]


@pytest.fixture(scope="module")
def mini(tmp_path_factory):
    out = tmp_path_factory.mktemp("mini") / "corpus"
    synth.generate_corpus(out, n_speakers=2, seed=3, workers=1, progress=False,
                          sentences=[21, 22], faceformer=True)
    return out


def test_corpus_layout_and_metadata(mini, face):
    meta = json.loads((mini / "metadata.json").read_text())
    for key in ("format", "version", "fps", "sample_rate", "seed", "face_asset_sha256",
                "blendshape_names", "phone_inventory", "style_parameters", "speakers",
                "utterances"):
        assert key in meta, key
    assert meta["format"] == "memorytalker-synth" and meta["version"] == 1
    assert meta["fps"] == 30 and meta["sample_rate"] == 16000 and meta["seed"] == 3
    assert meta["face_asset_sha256"] == face.sha256
    assert meta["blendshape_names"] == list(face.blendshape_names)
    assert meta["phone_inventory"] == list(PHONES)
    assert set(meta["speakers"]) == {"S01", "S02"}
    assert [meta["speakers"][s]["split"] for s in ("S01", "S02")] == ["train", "test"]
    for spk in meta["speakers"].values():
        for key in ("split", "engine", "voice", "pitch", "speed", "amplitude", "identity", "style"):
            assert key in spk
        assert list(spk["style"]) == meta["style_parameters"]
        assert set(spk["identity"]) == set(face.identity_names)
    ids = sorted(u["id"] for u in meta["utterances"])
    assert ids == ["S01_sentence21", "S01_sentence22", "S02_sentence21", "S02_sentence22"]
    with open(mini / "templates.pkl", "rb") as fh:
        templates = pickle.load(fh, encoding="latin-1")
    assert set(templates) == {"S01", "S02"}
    assert not np.allclose(templates["S01"], templates["S02"])
    for u in meta["utterances"]:
        wav, sr = sf.read(mini / "wav" / f"{u['id']}.wav", dtype="int16")
        assert sr == 16000 and wav.ndim == 1 and len(wav) == u["n_samples"]
        assert sf.info(str(mini / "wav" / f"{u['id']}.wav")).subtype == "PCM_16"
        arkit = np.load(mini / "arkit" / f"{u['id']}.npy")
        assert arkit.dtype == np.float32 and arkit.shape == (u["n_frames"], 52)
        assert u["n_frames"] == max(1, round(u["n_samples"] / 16000 * 30))
        dur = u["n_samples"] / 16000
        assert all(0 <= s < e <= dur + 1e-5 for _, s, e in u["phones"])
        assert all(p in PHONES for p, _, _ in u["phones"]) and u["raw_phones"]
        verts = np.load(mini / "vertices_npy" / f"{u['id']}.npy")
        assert verts.shape == (u["n_frames"], 3 * face.n_vertices) and verts.dtype == np.float32
        expect = face.blend(arkit, templates[u["speaker"]]).reshape(u["n_frames"], -1)
        np.testing.assert_allclose(verts, expect, atol=1e-6)


def test_corpus_deterministic_across_workers_and_seeds(mini, tmp_path):
    again = synth.generate_corpus(tmp_path / "again", n_speakers=2, seed=3, workers=2,
                                  progress=False, sentences=[21, 22])
    other = synth.generate_corpus(tmp_path / "other", n_speakers=2, seed=4, workers=1,
                                  progress=False, sentences=[21, 22])
    for uid in ("S01_sentence21", "S02_sentence22"):
        a = np.load(mini / "arkit" / f"{uid}.npy")
        np.testing.assert_array_equal(a, np.load(again / "arkit" / f"{uid}.npy"))
        assert (mini / "wav" / f"{uid}.wav").read_bytes() == (again / "wav" / f"{uid}.wav").read_bytes()
        b = np.load(other / "arkit" / f"{uid}.npy")
        assert a.shape == b.shape and not np.array_equal(a, b)
    m1 = json.loads((mini / "metadata.json").read_text())
    m2 = json.loads((again / "metadata.json").read_text())
    assert m1["speakers"] == m2["speakers"] and m1["utterances"] == m2["utterances"]


def test_output_folder_and_cli(tmp_path, capsys):
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("mine")
    with pytest.raises(MemoryTalkerError, match="not empty"):
        synth.generate_corpus(junk, n_speakers=1, workers=1, progress=False, sentences=[1])
    parser = argparse.ArgumentParser()
    synth.add_synth_arguments(parser)
    out = tmp_path / "cli"
    args = parser.parse_args(["--out", str(out), "--speakers", "1", "--workers", "1",
                              "--sentences", "1-2", "--no-progress"])
    assert synth.run_synth(args) == 0
    assert "wrote 2 utterances of 1 speakers" in capsys.readouterr().out
    assert synth.run_synth(args) == 0        # an earlier corpus in the folder is replaced
    assert len(list((out / "wav").iterdir())) == 2
