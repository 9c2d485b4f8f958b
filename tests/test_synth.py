"""Visemes (lip seal, opening, style) and the synthetic corpus (layout, metadata, determinism)."""

from __future__ import annotations

import argparse
import json
import os
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from memorytalker.commands import synth as synth_command
from memorytalker.data import synth, synth_presets
from memorytalker.data.sentences import sentence
from memorytalker.data.speech import VoiceSpec, synthesize
from memorytalker.errors import MemoryTalkerError
from memorytalker.media.face import default_face_asset
from memorytalker.phonetics.phones import PHONES, frame_phone_labels
from memorytalker.phonetics.visemes import ARKIT_NAMES, SpeakingStyle, arkit_weights, seal_mask
from tests.helpers import child_pids

pytestmark = [
    pytest.mark.skipif(shutil.which("espeak-ng") is None or shutil.which("flite") is None
                       or shutil.which("festival") is None,
                       reason="needs the Debian packages espeak-ng, flite and festival"),
    pytest.mark.skipif(not default_face_asset().is_file(), reason="needs assets/face/head.npz"),
]


@pytest.fixture(scope="module")
def utterances():
    text = "Bob may move the map. Father parked far from the farm."
    return [synthesize(text, VoiceSpec("espeak", "en-us+m3")),
            synthesize(text, VoiceSpec("flite", "slt")),
            synthesize(text, VoiceSpec("festival", "cmu_us_slt_arctic_hts"))]


def _gap_mm(face, phones, n, style=SpeakingStyle()):
    w = arkit_weights(phones, n, 30.0, style, face.blendshape_names)
    return face.lip_gap(face.blend(w)) * 1000, w


def test_arkit_names_match_face(face):
    assert tuple(face.blendshape_names) == ARKIT_NAMES


def test_bilabials_seal_and_open_vowels_open(face, utterances):
    """Every engine's voice: sealed /p b m/, open vowels, closing into the final pause."""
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


def test_silence_stays_closed_and_leads_in_late(face, utterances):
    """Ground truth: closed lips in pauses, at most ~60 ms of anticipation before speech,
    also after a long added lead (and through a breath)."""
    from scipy.ndimage import binary_dilation

    from memorytalker.data.realism import pad_silence

    for utt in utterances:
        wav, phones, rec = pad_silence(utt.wav, utt.phones, np.random.default_rng(1),
                                       lead=(0.8, 0.8), p_breath=1.0)
        assert "breath" in rec and phones[0] == ("sil", 0.0, phones[1][1])
        n = max(1, round(len(wav) / 16000 * 30))
        gap, _ = _gap_mm(face, phones, n)
        labels = frame_phone_labels(phones, n)
        speech = labels != 0
        far = ~binary_dilation(speech, iterations=2)        # > 67 ms from any phone
        assert far.sum() >= 25
        assert gap[far].max() < 2.5 and np.median(gap[far]) < 1.2
        onset = int(np.argmax(speech))
        assert gap[: onset - 2].max() < 2.5                  # the leading silence, frame 0 on


def test_split_counts_and_speakers():
    from memorytalker.data import voices as V

    assert V.split_counts(105) == (93, 6, 6)
    assert V.split_counts(48) == (36, 6, 6)
    assert V.split_counts(12) == (8, 2, 2)
    assert V.split_counts(4) == (2, 1, 1)
    assert V.split_counts(3) == (1, 1, 1) and V.split_counts(2) == (1, 0, 1)
    specs = synth.speaker_specs()
    assert len(specs) == synth_presets.DEFAULT_SPEAKERS == 105
    assert [s.name for s in specs[:2]] == ["S001", "S002"]
    by = {sp: [s for s in specs if s.split == sp] for sp in ("train", "val", "test")}
    assert [len(v) for v in by.values()] == [93, 6, 6]
    train_voices = {(s.voice.engine, s.voice.voice) for s in by["train"]}
    assert len(train_voices) == 93 == len(V.TRAIN_VOICES)           # every training voice once
    assert {s.voice.engine for s in by["train"]} == {"espeak", "flite", "festival"}
    fam = lambda s: V.Voice(s.voice.engine, s.voice.voice).family  # noqa: E731
    train_fam = {fam(s) for s in by["train"]}
    for sp in ("val", "test"):
        assert not {fam(s) for s in by[sp]} & train_fam             # whole voices held out
    assert {fam(s) for s in by["test"]} >= {"ked", "awb"}
    # every working espeak variant is in the pool, once
    variants = {V.Voice(e, v).variant for e, v in ((x.engine, x.name) for x in V.VOICES) if e == "espeak"}
    assert variants == set(V.ESPEAK_VARIANTS) and len(V.ESPEAK_VARIANTS) == 97
    vdir = __import__("pathlib").Path("/usr/lib/x86_64-linux-gnu/espeak-ng-data/voices/!v")
    if vdir.is_dir():
        shipped = {p.name for p in vdir.iterdir()}
        assert set(V.ESPEAK_VARIANTS) | set(V.ESPEAK_EXCLUDED_VARIANTS) == shipped
    # knobs: distinct per speaker; evaluation speakers spread over the loudness range
    knobs = {(s.voice.pitch, s.voice.speed, s.voice.amplitude, s.voice.formant) for s in specs}
    assert len(knobs) == len(specs)
    for sp in ("val", "test"):
        pos = sorted(synth.amplitude_position(s.voice.amplitude) for s in by[sp])
        assert np.all(np.diff(pos) > 0.05) and pos[0] < 0.17 and pos[-1] > 0.83
    # sentences: train speakers 9 of 1-60 (each sentence said several times), eval 61-80
    said = [n for s in by["train"] for n in s.sentences]
    assert all(len(s.sentences) == 9 for s in by["train"]) and set(said) == set(range(1, 61))
    assert all(s.sentences == tuple(range(61, 81)) for s in by["val"] + by["test"])
    amps = [synth.amplitude_style(a) for a in (40, 55, 100, 175, 250)]
    assert amps[0] == amps[1] == pytest.approx(0.6) and amps[3] == amps[4] == pytest.approx(1.4)
    assert amps[1] < amps[2] < amps[3]
    assert synth.effort_tilt(55) == -2.0 and synth.effort_tilt(175) == 2.0


@pytest.fixture(scope="module")
def mini(tmp_path_factory):
    """4 speakers (2 train with sentences 1-2, 1 val and 1 test with 61): espeak + festival."""
    out = tmp_path_factory.mktemp("mini") / "corpus"
    synth.generate_corpus(out, n_speakers=4, seed=3, workers=1, progress=False,
                          sentences=[1, 2, 61], faceformer=True)
    return out


@pytest.mark.slow
def test_corpus_layout_and_metadata(mini, face):
    meta = json.loads((mini / "metadata.json").read_text())
    for key in ("format", "version", "fps", "sample_rate", "seed", "face_asset_sha256",
                "blendshape_names", "phone_inventory", "style_parameters", "style_audible",
                "style_inaudible", "sentence_pools", "split_utterances", "speakers", "utterances"):
        assert key in meta, key
    assert meta["format"] == "memorytalker-synth" and meta["version"] == 2
    assert meta["fps"] == 30 and meta["sample_rate"] == 16000 and meta["seed"] == 3
    assert meta["face_asset_sha256"] == face.sha256
    assert meta["blendshape_names"] == list(face.blendshape_names)
    assert meta["phone_inventory"] == list(PHONES)
    assert set(meta["style_audible"]) | set(meta["style_inaudible"]) == set(meta["style_parameters"])
    assert set(meta["speakers"]) == {"S001", "S002", "S003", "S004"}
    assert [meta["speakers"][s]["split"] for s in sorted(meta["speakers"])] == ["train", "train", "val", "test"]
    assert meta["split_utterances"] == {"train": 4, "val": 1, "test": 1}
    engines = {sp["engine"] for sp in meta["speakers"].values()}
    assert {"espeak", "festival"} <= engines
    for spk in meta["speakers"].values():
        for key in ("split", "engine", "voice", "family", "pitch", "speed", "amplitude", "formant",
                    "effort_tilt", "identity", "style", "measured", "sentences"):
            assert key in spk
        assert list(spk["style"]) == meta["style_parameters"]
        assert set(spk["identity"]) == set(face.identity_names)
        assert spk["style"]["amplitude"] == pytest.approx(synth.amplitude_style(spk["amplitude"]), abs=1e-5)
    ids = sorted(u["id"] for u in meta["utterances"])
    assert ids == ["S001_sentence01", "S001_sentence02", "S002_sentence01", "S002_sentence02",
                   "S003_sentence61", "S004_sentence61"]
    with open(mini / "templates.pkl", "rb") as fh:
        templates = pickle.load(fh, encoding="latin-1")
    assert set(templates) == set(meta["speakers"])
    assert not np.allclose(templates["S001"], templates["S002"])
    for u in meta["utterances"]:
        wav, sr = sf.read(mini / "wav" / f"{u['id']}.wav", dtype="int16")
        assert sr == 16000 and wav.ndim == 1 and len(wav) == u["n_samples"]
        assert sf.info(str(mini / "wav" / f"{u['id']}.wav")).subtype == "PCM_16"
        arkit = np.load(mini / "arkit" / f"{u['id']}.npy")
        assert arkit.dtype == np.float32 and arkit.shape == (u["n_frames"], 52)
        assert u["n_frames"] == max(1, round(u["n_samples"] / 16000 * 30))
        dur = u["n_samples"] / 16000
        assert all(0 <= s < e <= dur + 1e-5 for _, s, e in u["phones"])
        assert u["phones"][0][1] == 0.0 and u["phones"][-1][2] == pytest.approx(dur, abs=1e-5)
        assert all(p in PHONES for p, _, _ in u["phones"]) and u["raw_phones"]
        train = meta["speakers"][u["speaker"]]["split"] == "train"
        rec = u["recording"]
        assert bool(rec) == train                      # realism on training utterances only
        if train:
            assert 0.05 <= rec["lead_silence_s"] <= 1.2 and 0.05 <= rec["trail_silence_s"] <= 0.8
            first = next(s for p, s, _ in u["phones"] if p != "sil")
            assert first >= rec["lead_silence_s"]
        verts = np.load(mini / "vertices_npy" / f"{u['id']}.npy")
        assert verts.shape == (u["n_frames"], 3 * face.n_vertices) and verts.dtype == np.float32
        expect = face.blend(arkit, templates[u["speaker"]]).reshape(u["n_frames"], -1)
        np.testing.assert_allclose(verts, expect, atol=1e-6)


@pytest.mark.slow
def test_corpus_deterministic_across_workers_and_seeds(mini, tmp_path):
    again = synth.generate_corpus(tmp_path / "again", n_speakers=4, seed=3, workers=2,
                                  progress=False, sentences=[1, 2, 61])
    other = synth.generate_corpus(tmp_path / "other", n_speakers=4, seed=4, workers=1,
                                  progress=False, sentences=[1, 2, 61])
    for uid in ("S001_sentence01", "S002_sentence02", "S004_sentence61"):
        a = np.load(mini / "arkit" / f"{uid}.npy")
        np.testing.assert_array_equal(a, np.load(again / "arkit" / f"{uid}.npy"))
        assert (mini / "wav" / f"{uid}.wav").read_bytes() == (again / "wav" / f"{uid}.wav").read_bytes()
        assert (mini / "wav" / f"{uid}.wav").read_bytes() != (other / "wav" / f"{uid}.wav").read_bytes()
        b = np.load(other / "arkit" / f"{uid}.npy")
        assert not np.array_equal(a, b)
    assert (mini / "metadata.json").read_bytes() == (again / "metadata.json").read_bytes()
    assert (mini / "templates.pkl").read_bytes() == (again / "templates.pkl").read_bytes()


def _corpus_files(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_output_folder_cli_and_safe_regeneration(tmp_path, capsys, monkeypatch):
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("mine")
    with pytest.raises(MemoryTalkerError, match="not empty"):
        synth.generate_corpus(junk, n_speakers=1, workers=1, progress=False, sentences=[1])
    assert (junk / "notes.txt").read_text() == "mine"
    parser = argparse.ArgumentParser()
    synth_command.add_arguments(parser)
    out = tmp_path / "cli"
    args = parser.parse_args(["--out", str(out), "--speakers", "1", "--workers", "1",
                              "--sentences", "1-2", "--no-progress"])
    assert synth.run_synth(args) == 0
    assert "wrote 2 utterances of 1 speakers (train 2, val 0, test 0)" in capsys.readouterr().out
    before = _corpus_files(out)
    # interrupted regeneration (Ctrl-C in the middle): the old corpus is untouched, no temp folder
    calls = []

    def boom(job):
        calls.append(job)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(job)

    real = synth._run_speaker
    monkeypatch.setattr(synth, "_run_speaker", boom)
    with pytest.raises(KeyboardInterrupt):
        synth.generate_corpus(out, n_speakers=4, seed=9, workers=1, progress=False, sentences=[1, 61])
    monkeypatch.undo()
    assert _corpus_files(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cli", "junk"]
    # a complete regeneration replaces it
    assert synth.run_synth(args) == 0
    assert len(list((out / "wav").iterdir())) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cli", "junk"]


@pytest.mark.slow
def test_sigterm_leaves_the_old_corpus(tmp_path, mini):
    """SIGTERM to `memorytalker data synth` while it rebuilds: exit 130, old corpus intact."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "corpus"
    shutil.copytree(mini, out)
    before = _corpus_files(out)
    proc = subprocess.Popen([sys.executable, "-m", "memorytalker.cli", "data", "synth", "--out", str(out),
                             "--speakers", "12", "--workers", "2", "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 60
    while time.time() < deadline and not list(tmp_path.glob(".corpus.building-*/wav/*.wav")):
        time.sleep(0.1)
    assert list(tmp_path.glob(".corpus.building-*")), "generation did not start"
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and b"interrupted" in err and b"Traceback" not in err
    assert _corpus_files(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["corpus"]


def test_empty_splits_warn(tmp_path, caplog):
    with caplog.at_level("WARNING"):
        synth.generate_corpus(tmp_path / "c", n_speakers=3, workers=1, progress=False, sentences=[1])
    text = caplog.text
    assert "val, test came out empty" in text and "--preset smoke" in text
    assert "only one training speaker" in text


def test_smoke_preset_is_the_smallest_working_corpus():
    from pathlib import Path

    from memorytalker.config import load_run_config

    preset = synth_presets.PRESETS["smoke"]
    specs = synth.speaker_specs(preset["speakers"], sentences=synth._parse_ranges(preset["sentences"]))
    n = {sp: sum(len(s.sentences) for s in specs if s.split == sp) for sp in ("train", "val", "test")}
    assert n == {"train": 6, "val": 2, "test": 2}
    assert len({s.name for s in specs if s.split == "train"}) == 2     # stage 2 needs two
    run = load_run_config(Path(__file__).resolve().parents[1] / "configs" / "smoke.json")
    assert run.data_root == "data/smoke" and run.stage1.epochs <= 3 and run.stage2.epochs <= 2


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
@pytest.mark.slow
def test_a_killed_worker_ends_data_synth_within_seconds(tmp_path):
    """A synthesis worker that dies (here SIGKILL, as the OOM killer does; a segfault is the
    same to the parent) ends `data synth` at once: exit 2, one line naming the speaker and the
    signal, no temporary folder (multiprocessing.Pool waited for ever instead)."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "corpus"
    proc = subprocess.Popen([sys.executable, "-m", "memorytalker.cli", "data", "synth", "--out", str(out),
                             "--speakers", "12", "--workers", "2", "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 60
        while time.time() < deadline and not list(tmp_path.glob(".corpus.building-*/wav/*.wav")):
            time.sleep(0.1)
        # pool workers run multiprocessing's spawn_main (the resource tracker is a child too)
        pool = [k for k in child_pids(proc.pid) if b"spawn_main" in Path(f"/proc/{k}/cmdline").read_bytes()]
        assert pool, "no worker process found"
        os.kill(pool[0], signal.SIGKILL)
        t0 = time.monotonic()
        _, err = proc.communicate(timeout=60)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    text = err.decode()
    assert proc.returncode == 2, text
    assert took < 15
    assert "Traceback" not in text and "was killed by SIGKILL" in text and "speaker S0" in text, text
    assert len(text.strip().splitlines()) == 1, text
    assert list(tmp_path.iterdir()) == []


def test_stale_build_folders_of_killed_runs_are_removed(tmp_path, caplog):
    """`.OUT.building-PID-*` of a run that was SIGKILLed (its process is gone) is removed by the
    next run, with a warning; one of a live process (a run writing now) is kept."""
    import subprocess

    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / f".c.building-{dead.pid}-0123abcd"
    (stale / "wav").mkdir(parents=True)
    live = tmp_path / f".c.building-{os.getppid()}-0123abcd"
    live.mkdir()
    with caplog.at_level("WARNING"):
        synth.generate_corpus(tmp_path / "c", n_speakers=1, workers=1, progress=False, sentences=[1])
    assert not stale.exists() and live.exists()
    assert f"left by an earlier run that was killed (process {dead.pid})" in caplog.text
    assert sorted(p.name for p in tmp_path.iterdir()) == [live.name, "c"]


@pytest.mark.slow
def test_synthesis_needs_no_jit_compiler(tmp_path):
    """The corpus's pitch measure is numpy YIN: `data synth` never imports numba, so a numba
    cache that concurrent compiles corrupted (librosa's, inside the environment) cannot crash
    it, and its workers compile nothing at the same time."""
    import subprocess
    import sys

    code = ("import sys\nfrom memorytalker.data import synth\n"
            f"synth.generate_corpus({str(tmp_path / 'c')!r}, n_speakers=1, workers=1, progress=False, sentences=[1])\n"
            "print('numba' in sys.modules, 'librosa' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-2:] == ["False", "False"]


@pytest.mark.slow
def test_numpy_yin_agrees_with_librosa(tmp_path):
    """memorytalker.media.pitch.yin is librosa.yin's algorithm (f0 of a voice within 0.01 Hz);
    librosa runs in a subprocess with its own numba cache folder."""
    import subprocess
    import sys

    from memorytalker.media.pitch import yin

    utt = synthesize(sentence(1), VoiceSpec("espeak", "en-us+f3"))
    np.save(tmp_path / "wav.npy", utt.wav.astype(np.float64))
    code = ("import numpy as np, librosa, sys\n"
            f"y = np.load({str(tmp_path / 'wav.npy')!r})\n"
            "np.save(sys.argv[1], librosa.yin(y, fmin=60, fmax=400, sr=16000, frame_length=1024))\n")
    ref_path = tmp_path / "ref.npy"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    out = subprocess.run([sys.executable, "-c", code, str(ref_path)], capture_output=True, text=True,
                         timeout=300, env=env)
    assert out.returncode == 0, out.stderr
    ref = np.load(ref_path)
    ours = yin(utt.wav, fmin=60, fmax=400, sr=16000, frame_length=1024)
    assert ours.shape == ref.shape
    np.testing.assert_allclose(ours, ref, rtol=1e-5, atol=0.01)
    assert 150 < np.median(ours) < 350          # a female espeak voice
