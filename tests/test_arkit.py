"""ARKit curves: bounded least squares recovers known weights; Live Link Face CSV (read back by
a port of Epic's importer), NVIDIA Audio2Face JSON (read back by a reader written from the
schema) and the project's JSON."""

from __future__ import annotations

import json
import pickle
import re

import numpy as np
import pytest

from memorytalker.data.synth import generate_corpus
from memorytalker.errors import ExportError, TemplateError
from memorytalker.media.arkit import (
    A2F_NAMES,
    ARKIT_NAMES,
    LIVE_LINK_COLUMNS,
    ArkitSolver,
    arkit_face_for,
    arkit_format,
    parse_timecode,
    read_live_link_csv,
    timecode,
    timecode_rate,
    write_arkit_json,
    write_audio2face_json,
    write_live_link_csv,
)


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
    # 25 fps is stamped at 30 fps with fractional frames (what Epic's importer reads)
    assert timecode_rate(25) == 30 and timecode_rate(30) == 30 and timecode_rate(60) == 60
    assert timecode(1, 25) == "00:00:00:01.200" and timecode(26, 25) == "00:00:01:01.200"
    assert timecode(3, 60) == "00:00:00:03.000" and timecode(59, 60) == "00:00:00:59.000"
    start = parse_timecode("12:27:47:23", 30)
    assert start == ((12 * 60 + 27) * 60 + 47) * 30 + 23
    assert timecode(0, 30, start) == "12:27:47:23.000" and timecode(7, 30, start) == "12:27:48:00.000"
    assert timecode(1, 30, parse_timecode("23:59:59:29", 30)) == "00:00:00:00.000"   # a time of day


@pytest.mark.parametrize("text, rate, message", [
    ("12:27:47", 30, "HH:MM:SS:FF"), ("12:27:47:23.5", 30, "HH:MM:SS:FF"), ("noon", 30, "HH:MM:SS:FF"),
    ("24:00:00:00", 30, "out of range"), ("12:60:00:00", 30, "out of range"),
    ("12:00:00:30", 30, "frames 0-29"), ("12:00:00:60", 60, "frames 0-59"),
])
def test_bad_timecodes_are_refused(text, rate, message):
    with pytest.raises(ExportError, match=message):
        parse_timecode(text, rate)


def epic_import(text: str) -> tuple[list[str], int, np.ndarray, np.ndarray]:
    """What Epic's Live Link Face importer (UE 5 LiveLinkFaceImporterFactory.cpp, ported step
    by step) takes from a CSV: keys, the inferred frame rate, sample times (s) and values."""
    lines = [ln for ln in text.replace("\r\n", "\n").split("\n") if ln]   # ParseIntoArrayLines
    keys = [k for k in lines[0].split(",") if k]                             # ParseIntoArray(",")
    assert len(lines) > 1 and len(keys) >= 3
    assert keys[0] == "Timecode" and keys[1] == "BlendShapeCount"
    rows = [[v for v in ln.split(",") if v] for ln in lines[1:]]

    def parse(code: str) -> tuple[int, int, int, float]:
        parts = [p for p in code.split(":") if p]
        assert len(parts) == 4, code
        return int(parts[0]), int(parts[1]), int(parts[2]), float(parts[3])

    rate = 60 if any(parse(r[0])[3] > 30.0 for r in rows) else 30           # InferFrameRate
    times, values = [], []
    for r in rows:
        assert len(r) == len(keys)                                           # else the import stops
        h, m, s, f = parse(r[0])
        times.append(h * 3600 + m * 60 + s + f / rate)
        values.append([float(v) for v in r[2:]])
    return keys, rate, np.array(times), np.array(values)


@pytest.mark.parametrize("fps, start", [(30.0, None), (25.0, "09:15:00:12"), (60.0, "23:59:59:58")])
def test_live_link_csv(tmp_path, face, solver, fps, start):
    """Live Link Face's layout (as in recordings the app wrote: see media/arkit.py) and the
    times Epic's importer reads from it."""
    rng = np.random.default_rng(3)
    w = np.clip(rng.uniform(0, 1, (45, 52)), 0, 1).astype(np.float32)
    fit = solver.fit(face.blend(w, face.neutral), face.neutral)
    path = write_live_link_csv(tmp_path / "take.csv", fit.weights, fps, timecode_start=start)
    raw = path.read_bytes()
    assert b"\r" not in raw and raw.endswith(b"\n") and not raw.endswith(b"\n\n")
    lines = raw.decode("ascii").split("\n")[:-1]
    assert lines[0] == ",".join(LIVE_LINK_COLUMNS) and len(lines) == 46
    row = re.compile(r"\d\d:\d\d:\d\d:\d\d\.\d{3},61" + r",\d\.\d{10}" * 61)
    assert all(row.fullmatch(ln) for ln in lines[1:]), lines[1]
    assert all(ln.endswith(",0.0000000000" * 9) for ln in lines[1:])      # head/eyes do not move
    rate = timecode_rate(fps)
    t0 = 0 if start is None else parse_timecode(start, rate) / rate
    keys, inferred, times, values = epic_import(raw.decode("ascii"))
    assert keys == list(LIVE_LINK_COLUMNS) and inferred == rate
    expected = (t0 + np.arange(45) / fps) % 86400.0
    np.testing.assert_allclose(times, expected, atol=0.5e-3 / rate)
    np.testing.assert_allclose(values[:, :52], fit.weights, atol=5e-11 + 1e-7)
    codes, back = read_live_link_csv(path)
    assert len(codes) == 45 and codes[0] == lines[1].split(",")[0]
    np.testing.assert_allclose(back, fit.weights, atol=1e-7)


def read_audio2face(path) -> dict:
    """An Audio2Face blendshape JSON as its readers take it, written from the schema
    ({exportFps, trackPath, numPoses, numFrames, facsNames, weightMat, joints, rotations,
    translations}: weightMat[frame][pose], rotations[frame][joint] quaternions (4),
    translations[frame][joint] vectors (3)) and checking every rule of it; returns
    {"fps", "track", "curves": {name: (numFrames,) array}}."""
    doc = json.loads(path.read_text())
    assert set(doc) == {"exportFps", "trackPath", "numPoses", "numFrames", "facsNames",
                        "weightMat", "joints", "rotations", "translations"}
    assert isinstance(doc["exportFps"], float) and doc["exportFps"] > 0
    assert isinstance(doc["trackPath"], str)
    n_poses, n_frames = doc["numPoses"], doc["numFrames"]
    assert isinstance(n_poses, int) and isinstance(n_frames, int) and n_frames > 0
    names = doc["facsNames"]
    assert len(names) == n_poses == len(set(names)) and all(isinstance(n, str) for n in names)
    mat = doc["weightMat"]
    assert len(mat) == n_frames and all(len(r) == n_poses for r in mat)
    weights = np.array(mat, dtype=np.float64)
    assert np.isfinite(weights).all() and weights.min() >= 0 and weights.max() <= 1
    joints = doc["joints"]
    for key, width in (("rotations", 4), ("translations", 3)):
        assert len(doc[key]) == n_frames
        assert all(len(frame) == len(joints) and all(len(j) == width for j in frame) for frame in doc[key])
    return {"fps": doc["exportFps"], "track": doc["trackPath"],
            "curves": {n: weights[:, i] for i, n in enumerate(names)}}


def test_audio2face_json(tmp_path, face, solver):
    rng = np.random.default_rng(4)
    w = np.clip(rng.uniform(-0.3, 1, (20, 52)), 0, 1).astype(np.float32)
    fit = solver.fit(face.blend(w, face.neutral), face.neutral, fps=30.0)
    wav = tmp_path / "speech.wav"
    path = write_audio2face_json(tmp_path / "take.a2f.json", fit.weights, 30.0, track_path=wav)
    got = read_audio2face(path)
    assert got["fps"] == 30.0 and got["track"] == str(wav)
    assert list(got["curves"]) == list(A2F_NAMES) and set(A2F_NAMES) == set(ARKIT_NAMES)
    # Audio2Face's order: jawLeft before jawRight, mouthLeft before mouthRight
    assert A2F_NAMES[14:18] == ("jawForward", "jawLeft", "jawRight", "jawOpen")
    assert A2F_NAMES[21:23] == ("mouthLeft", "mouthRight")
    for i, name in enumerate(ARKIT_NAMES):                 # matched by name, as importers do
        np.testing.assert_allclose(got["curves"][name], fit.weights[:, i], atol=5e-8)
    assert arkit_format(path) == "a2f" and arkit_format("x.JSON") == "json" and arkit_format("x.csv") == "csv"
    with pytest.raises(ExportError, match="a2f.json"):
        arkit_format("x.txt")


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
