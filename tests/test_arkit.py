"""ARKit curves: bounded least squares recovers known weights; Live Link Face CSV and JSON."""

from __future__ import annotations

import csv
import json
import pickle

import numpy as np
import pytest

from memorytalker.data.synth import generate_corpus
from memorytalker.errors import ExportError, TemplateError
from memorytalker.media.arkit import (ARKIT_NAMES, LIVE_LINK_COLUMNS, ArkitSolver, arkit_face_for,
                                      read_live_link_csv, timecode, write_arkit_json,
                                      write_live_link_csv)
from memorytalker.media.face import load_face_asset


@pytest.fixture(scope="module")
def face():
    return load_face_asset()


@pytest.fixture(scope="module")
def solver(face):
    return ArkitSolver(face)


def to_arkit_order(face, w):
    return w[:, [face.blendshape_names.index(n) for n in ARKIT_NAMES]]


def test_arkit_order_and_columns(face):
    assert len(ARKIT_NAMES) == 52 and set(ARKIT_NAMES) == set(face.blendshape_names)
    assert ARKIT_NAMES[:2] == ("eyeBlinkLeft", "eyeLookDownLeft") and ARKIT_NAMES[-1] == "tongueOut"
    assert ARKIT_NAMES[14:18] == ("jawForward", "jawRight", "jawLeft", "jawOpen")
    assert len(LIVE_LINK_COLUMNS) == 63 and LIVE_LINK_COLUMNS[:3] == ("Timecode", "BlendShapeCount", "EyeBlinkLeft")
    assert LIVE_LINK_COLUMNS[-9:] == ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch",
                                      "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll")
    assert arkit_face_for(face.n_vertices) is not None and arkit_face_for(123) is None


def test_recovers_the_asset_blend(face, solver):
    rng = np.random.default_rng(0)
    w = np.clip(rng.uniform(-0.4, 1.2, (40, 52)), 0, 1).astype(np.float32)    # touches both bounds
    tpl = face.template({"gender": 0.5, "age": -0.3})
    fit = solver.fit(face.blend(w, tpl), tpl)
    # face.blend clamps mouthClose <= jawOpen: that is the blend the mesh shows
    np.testing.assert_allclose(fit.weights, to_arkit_order(face, face.clamp_weights(w)), atol=1e-4)
    assert fit.lip_error_mm["max"] < 1e-3 and fit.error_mm["max"] < 1e-3
    assert fit.weights.min() >= 0 and fit.weights.max() <= 1


def test_recovers_the_synthetic_corpus_curves(tmp_path, face, solver):
    """The corpus's own ARKit curves from its ground-truth meshes (FaceFormer layout)."""
    root = generate_corpus(tmp_path / "synth", n_speakers=2, seed=1, faceformer=True, workers=1,
                           progress=False, sentences=[21])
    meta = json.loads((root / "metadata.json").read_text())
    with open(root / "templates.pkl", "rb") as fh:
        templates = pickle.load(fh)
    assert meta["utterances"]
    for utt in meta["utterances"]:
        verts = np.load(root / "vertices_npy" / f"{utt['id']}.npy").reshape(utt["n_frames"], -1, 3)
        gt = np.load(root / "arkit" / f"{utt['id']}.npy")
        fit = solver.fit(verts, templates[utt["speaker"]])
        np.testing.assert_allclose(fit.weights, to_arkit_order(face, face.clamp_weights(gt)), atol=2e-4)
        assert fit.lip_error_mm["max"] < 0.005


@pytest.mark.slow
def test_smoothness_trades_fit_for_smooth_curves(face):
    rng = np.random.default_rng(2)
    t = np.arange(90) / 30.0
    w = np.zeros((90, 52), np.float32)
    w[:, face.blendshape_index("jawOpen")] = 0.4 + 0.3 * np.sin(2 * np.pi * 1.5 * t)
    w[:, face.blendshape_index("mouthFunnel")] = 0.3 + 0.2 * np.cos(2 * np.pi * 0.7 * t)
    v = face.blend(w, face.neutral) + rng.normal(0, 0.0004, (90, face.n_vertices, 3)).astype(np.float32)
    rough = ArkitSolver(face).fit(v, face.neutral)
    smooth = ArkitSolver(face, smoothness=0.05).fit(v, face.neutral)

    def wiggle(x):
        return np.abs(np.diff(x, 2, axis=0)).mean()

    assert wiggle(smooth.weights) < 0.5 * wiggle(rough.weights)
    assert smooth.error_mm["mean"] >= rough.error_mm["mean"]          # rough is the exact fit
    assert 0 <= smooth.weights.min() and smooth.weights.max() <= 1
    # optimality of the smooth solve: projected gradient of its objective ~ 0
    s = ArkitSolver(face, smoothness=0.05)
    x = smooth.weights.astype(np.float64)
    d = (v - face.neutral[None]).reshape(90, -1).astype(np.float64)
    lap = np.diff(np.eye(90), axis=0)
    grad = x @ (s._b @ s._b.T) - d @ s._b.T + 0.05 * s._g * (lap.T @ lap @ x)
    pg = np.where(x <= 1e-7, np.minimum(grad, 0), np.where(x >= 1 - 1e-7, np.maximum(grad, 0), grad))
    assert np.abs(pg).max() < 1e-5 * np.abs(d @ s._b.T).max()
    with pytest.raises(ValueError, match="smoothness"):
        ArkitSolver(face, smoothness=-1)


def test_fast_solve_is_close_to_the_exact_one(face, solver):
    rng = np.random.default_rng(5)
    w = np.clip(rng.uniform(-0.4, 1.2, (30, 52)), 0, 1).astype(np.float32)
    v = face.blend(w, face.neutral) + rng.normal(0, 0.0003, (30, face.n_vertices, 3)).astype(np.float32)
    exact = solver.fit(v, face.neutral)
    fast = solver.fit(v, face.neutral, fast=True)
    assert np.abs(fast.weights - exact.weights).max() < 0.02
    assert 0 <= fast.weights.min() and fast.weights.max() <= 1
    assert fast.lip_error_mm["mean"] <= exact.lip_error_mm["mean"] * 1.05 + 1e-3


def test_bad_vertices_are_refused(face, solver):
    with pytest.raises(TemplateError, match="shape"):
        solver.solve(np.zeros((3, 10, 3)))
    bad = np.zeros((2, face.n_vertices, 3), np.float32)
    bad[0, 0, 0] = np.nan
    with pytest.raises(TemplateError, match="NaN"):
        solver.solve(bad)


def test_timecode():
    assert timecode(0, 30) == "00:00:00:00.000"
    assert timecode(29, 30) == "00:00:00:29.000"
    assert timecode(30, 30) == "00:00:01:00.000"
    assert timecode(30 * 3661 + 7, 30) == "01:01:01:07.000"
    assert timecode(26, 25) == "00:00:01:01.000"


def test_live_link_csv(tmp_path, face, solver):
    rng = np.random.default_rng(3)
    w = np.clip(rng.uniform(0, 1, (45, 52)), 0, 1).astype(np.float32)
    fit = solver.fit(face.blend(w, face.neutral), face.neutral)
    path = write_live_link_csv(tmp_path / "take.csv", fit.weights, 30.0)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == LIVE_LINK_COLUMNS and len(rows) == 46
    assert rows[1][:2] == ["00:00:00:00.000", "61"] and rows[31][0] == "00:00:01:00.000"
    assert all(float(x) == 0.0 for r in rows[1:] for x in r[-9:])      # head/eyes do not move
    codes, back = read_live_link_csv(path)
    assert len(codes) == 45
    np.testing.assert_allclose(back, fit.weights, atol=1e-6)


def test_arkit_json(tmp_path, face, solver):
    w = np.full((5, 52), 0.25, np.float32)
    fit = solver.fit(face.blend(w, face.neutral), face.neutral, fps=25.0)
    doc = json.loads(write_arkit_json(tmp_path / "c.json", fit, extra={"audio": "a.wav"}).read_text())
    assert doc["format"] == "memorytalker-arkit" and doc["fps"] == 25.0 and doc["names"] == list(ARKIT_NAMES)
    assert np.asarray(doc["weights"]).shape == (5, 52) and doc["audio"] == "a.wav"
    assert doc["fit"]["lip_error_mm"]["max"] < 1e-3


def test_writers_refuse_bad_curves_and_paths(tmp_path):
    bad = np.zeros((4, 52))
    bad[1, 3] = np.inf
    target = tmp_path / "x.csv"
    with pytest.raises(ExportError, match="NaN or inf"):
        write_live_link_csv(target, bad, 30)
    with pytest.raises(ExportError, match="52"):
        write_live_link_csv(target, np.zeros((4, 51)), 30)
    with pytest.raises(ExportError, match="does not exist"):
        write_live_link_csv(tmp_path / "no" / "x.csv", np.zeros((4, 52)), 30)
    assert list(tmp_path.iterdir()) == []              # nothing left behind
    keep = tmp_path / "keep.csv"
    keep.write_text("precious")
    with pytest.raises(ExportError):
        write_live_link_csv(keep, bad, 30)
    assert keep.read_text() == "precious"
