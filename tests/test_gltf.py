"""glTF 2.0 export, read back with real glTF readers (pygltflib, VTK; the Khronos validator
where it is installed) and checked against the spec."""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pygltflib
import pytest
import soundfile as sf

from memorytalker.errors import ExportError
from memorytalker.media.arkit import ARKIT_NAMES
from memorytalker.media.gltf import GLB_MAGIC, export_glb
from memorytalker.testing import uv_sphere
from tests.helpers import write_tone

_DTYPES = {5126: np.float32, 5125: np.uint32, 5123: np.uint16}
_WIDTH = {"SCALAR": 1, "VEC3": 3}


def read_accessor(gltf, blob, index):
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    n = acc.count * _WIDTH[acc.type]
    return np.frombuffer(blob, _DTYPES[acc.componentType], n,
                         view.byteOffset + (acc.byteOffset or 0)).reshape(acc.count, -1)


def check_spec(path):
    """Container and accessor rules of the glTF 2.0 spec; returns (GLTF2, BIN blob)."""
    raw = path.read_bytes()
    magic, version, length = struct.unpack_from("<III", raw, 0)
    assert (magic, version, length) == (GLB_MAGIC, 2, len(raw))
    json_len, json_type = struct.unpack_from("<II", raw, 12)
    assert json_type == 0x4E4F534A and json_len % 4 == 0
    bin_len, bin_type = struct.unpack_from("<II", raw, 20 + json_len)
    assert bin_type == 0x004E4942 and bin_len % 4 == 0 and 28 + json_len + bin_len == len(raw)
    json.loads(raw[20:20 + json_len])                         # valid JSON, space padded
    gltf = pygltflib.GLTF2().load(str(path))
    blob = gltf.binary_blob()
    assert gltf.asset.version == "2.0" and gltf.buffers[0].byteLength == bin_len == len(blob)
    for view in gltf.bufferViews:
        assert view.byteOffset % 4 == 0 and view.byteOffset + view.byteLength <= len(blob)
    prim = gltf.meshes[0].primitives[0]
    bounded = [prim.attributes.POSITION] + [t["POSITION"] for t in prim.targets] \
        + [s.input for s in gltf.animations[0].samplers]
    for i in bounded:                                           # min/max are required there
        acc = gltf.accessors[i]
        data = read_accessor(gltf, blob, i)
        assert acc.min is not None and acc.max is not None
        np.testing.assert_allclose(acc.min, data.min(axis=0), rtol=0, atol=0)
        np.testing.assert_allclose(acc.max, data.max(axis=0), rtol=0, atol=0)
    for acc in gltf.accessors:
        view = gltf.bufferViews[acc.bufferView]
        size = np.dtype(_DTYPES[acc.componentType]).itemsize * _WIDTH[acc.type]
        assert acc.count * size <= view.byteLength
    n_v = gltf.accessors[prim.attributes.POSITION].count
    for target in prim.targets:                                 # a normal delta per target
        assert set(target) == {"POSITION", "NORMAL"}
        acc = gltf.accessors[target["NORMAL"]]
        assert (acc.count, acc.type, acc.componentType) == (n_v, "VEC3", 5126)
        assert np.isfinite(read_accessor(gltf, blob, target["NORMAL"])).all()
    material = gltf.materials[prim.material]                    # not an untextured white mesh
    colour = material.pbrMetallicRoughness.baseColorFactor
    assert len(colour) == 4 and colour[3] == 1.0 and max(colour[:3]) - min(colour[:3]) > 0.2
    assert material.pbrMetallicRoughness.metallicFactor == 0.0
    return gltf, blob


def animated_vertices(gltf, blob):
    """What a viewer shows at every keyframe: POSITION + weights @ targets."""
    prim = gltf.meshes[0].primitives[0]
    base = read_accessor(gltf, blob, prim.attributes.POSITION)
    targets = np.stack([read_accessor(gltf, blob, t["POSITION"]) for t in prim.targets])
    sampler = gltf.animations[0].samplers[0]
    times = read_accessor(gltf, blob, sampler.input)[:, 0]
    weights = read_accessor(gltf, blob, sampler.output).reshape(len(times), len(prim.targets))
    verts = base[None] + np.einsum("tk,kvc->tvc", weights.astype(np.float64), targets.astype(np.float64))
    return times, weights, verts


def test_arkit_glb(tmp_path, face):
    rng = np.random.default_rng(0)
    w = np.clip(rng.uniform(-0.5, 1.0, (24, 52)), 0, 1) * 0.8
    tpl = face.template({"gender": -0.4})
    result = SimpleNamespace(vertices=face.blend(w, tpl), template=tpl, fps=30.0)
    audio = 0.1 * np.sin(np.arange(12800) / 10.0).astype(np.float32)
    report = export_glb(result, tmp_path / "clip.glb", face.triangles, audio=audio)
    assert report.kind == "arkit" and report.n_targets == 52 and report.n_keyframes == 24
    assert report.error_mm["max"] < 1e-3 and report.bytes == (tmp_path / "clip.glb").stat().st_size

    gltf, blob = check_spec(tmp_path / "clip.glb")
    mesh = gltf.meshes[0]
    assert mesh.extras["targetNames"] == list(ARKIT_NAMES) and len(mesh.weights) == 52
    prim = mesh.primitives[0]
    np.testing.assert_array_equal(read_accessor(gltf, blob, prim.indices).reshape(-1, 3), face.triangles)
    normals = read_accessor(gltf, blob, prim.attributes.NORMAL)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
    channel = gltf.animations[0].channels[0]
    assert channel.target.path == "weights" and channel.target.node == 0 and gltf.nodes[0].mesh == 0
    assert gltf.animations[0].samplers[0].interpolation == "LINEAR"
    times, weights, verts = animated_vertices(gltf, blob)
    np.testing.assert_allclose(times, np.arange(24) / 30.0, atol=1e-6)
    assert weights.min() >= 0 and weights.max() <= 1
    np.testing.assert_allclose(verts, result.vertices, atol=2e-6)
    wav, sr = sf.read(tmp_path / "clip.wav", dtype="float32")
    assert sr == 16000 and wav.shape == audio.shape and np.abs(wav - audio).max() < 1e-4


def test_normal_deltas_follow_the_surface(tmp_path, face):
    """A viewer's blended normals, normalize(N + sum w dN), against the true normals of each
    animated frame: far closer than the template's normals alone."""
    from memorytalker.media.gltf import vertex_normals

    rng = np.random.default_rng(1)
    w = np.zeros((30, 52), np.float32)
    for name, top in (("jawOpen", 1.0), ("mouthSmileLeft", 0.6), ("mouthFunnel", 0.5),
                      ("mouthPucker", 0.4), ("eyeBlinkLeft", 1.0)):
        w[:, face.blendshape_index(name)] = rng.uniform(0, top, 30)
    verts = face.blend(w, face.neutral)
    export_glb(SimpleNamespace(vertices=verts, template=face.neutral, fps=30.0), tmp_path / "n.glb",
               face.triangles)
    gltf, blob = check_spec(tmp_path / "n.glb")
    prim = gltf.meshes[0].primitives[0]
    base = read_accessor(gltf, blob, prim.attributes.NORMAL)
    deltas = np.stack([read_accessor(gltf, blob, t["NORMAL"]) for t in prim.targets])
    _, weights, _ = animated_vertices(gltf, blob)

    def angle(a, b):
        a = a / np.linalg.norm(a, axis=-1, keepdims=True)
        b = b / np.linalg.norm(b, axis=-1, keepdims=True)
        return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1, 1)))

    blended = np.stack([angle(base + np.einsum("k,kvc->vc", weights[t], deltas),
                              vertex_normals(verts[t], face.triangles)) for t in range(30)])
    static = np.stack([angle(base, vertex_normals(verts[t], face.triangles)) for t in range(30)])
    # measured: mean 0.70 deg, 99th percentile 9.1 deg with the deltas; 4.5 / 42 deg without
    assert blended.mean() < 1.0 and blended.mean() < static.mean() / 4
    assert np.percentile(blended, 99) < np.percentile(static, 99) / 3


def _validator_dir():
    """A folder whose node_modules holds the Khronos glTF validator (npm gltf-validator):
    $GLTF_VALIDATOR_DIR, else .venv/gltf-validator (where scripts/install.sh puts it), else None."""
    root = Path(__file__).resolve().parents[1]
    folder = Path(os.environ.get("GLTF_VALIDATOR_DIR") or root / ".venv" / "gltf-validator")
    if (folder / "node_modules" / "gltf-validator").is_dir() and shutil.which("node"):
        return folder
    return None


def test_khronos_validator_finds_nothing(tmp_path, face):
    """The Khronos glTF validator: 0 errors, 0 warnings, 0 infos on both bases (where it is
    installed: scripts/install.sh does it when npm is there)."""
    folder = _validator_dir()
    if folder is None:
        pytest.skip("the Khronos glTF validator is not installed (scripts/install.sh, with npm)")
    w = np.clip(np.random.default_rng(0).uniform(-0.5, 1.0, (12, 52)), 0, 1)
    export_glb(SimpleNamespace(vertices=face.blend(w, face.neutral), template=face.neutral, fps=30.0),
               tmp_path / "a.glb", face.triangles)
    v, tri = uv_sphere()
    motion = 0.01 * np.sin(np.arange(20)[:, None, None] / 3.0) * v[None]
    export_glb(SimpleNamespace(vertices=(v[None] + motion).astype(np.float32), template=v, fps=25.0),
               tmp_path / "p.glb", tri)
    script = ("const fs=require('fs'),v=require('gltf-validator');"
              "v.validateBytes(new Uint8Array(fs.readFileSync(process.argv[1])))"
              ".then(r=>console.log(JSON.stringify(r.issues)))")
    for name in ("a.glb", "p.glb"):
        out = subprocess.run(["node", "-e", script, str(tmp_path / name)], cwd=folder,
                             capture_output=True, text=True, timeout=120, check=True)
        issues = json.loads(out.stdout)
        assert (issues["numErrors"], issues["numWarnings"], issues["numInfos"]) == (0, 0, 0), issues


def test_a_lazy_track_exports_the_same_file(tmp_path, face):
    """Vertices read chunk by chunk (a VertexTrack, as a long clip's) give the same glb."""
    from memorytalker.model.vertex_track import VertexTrack

    w = np.clip(np.random.default_rng(5).uniform(-0.5, 1.0, (23, 52)), 0, 1) * 0.7
    verts = face.blend(w, face.neutral)
    off = verts - face.neutral[None]
    track = VertexTrack(face.neutral, len(verts), lambda a, b: off[a:b], fps=30.0, chunk_frames=5)
    for kind in ("arkit", "pca"):
        a = export_glb(SimpleNamespace(vertices=verts, template=face.neutral, fps=30.0),
                       tmp_path / f"{kind}_array.glb", face.triangles, basis=kind)
        b = export_glb(SimpleNamespace(vertices=track, template=face.neutral, fps=30.0),
                       tmp_path / f"{kind}_track.glb", face.triangles, basis=kind)
        assert a.n_targets == b.n_targets
        _, wa, va = animated_vertices(*check_spec(a.path))
        _, wb, vb = animated_vertices(*check_spec(b.path))
        np.testing.assert_allclose(vb, va, atol=1e-6)
        assert b.error_mm["max"] == pytest.approx(a.error_mm["max"], abs=1e-4)


def test_wav_beside_is_the_source_audio(tmp_path, face):
    """With the audio file, the .wav beside the .glb is the file's own sound: 48 kHz stereo
    samples as they are, not the model's 16 kHz mono."""
    rng = np.random.default_rng(7)
    src = tmp_path / "take48k.wav"
    stereo = (0.2 * rng.standard_normal((48000, 2))).astype(np.float32)
    sf.write(src, stereo, 48000, subtype="PCM_24")
    w = np.zeros((30, 52), np.float32)
    report = export_glb(SimpleNamespace(vertices=face.blend(w, face.neutral), template=face.neutral, fps=30.0),
                        tmp_path / "take.glb", face.triangles, audio_path=src)
    back, sr = sf.read(report.audio_path, dtype="float32")
    assert sr == 48000 and back.shape == (48000, 2) and sf.info(report.audio_path).subtype == "PCM_24"
    np.testing.assert_allclose(back, sf.read(src, dtype="float32")[0], atol=1e-6)
    with pytest.raises(ExportError, match="not both"):
        export_glb(SimpleNamespace(vertices=face.blend(w, face.neutral), template=face.neutral, fps=30.0),
                   tmp_path / "x.glb", face.triangles, audio_path=src, audio=np.zeros(10, np.float32))
    with pytest.raises(ExportError, match="does not exist"):
        export_glb(SimpleNamespace(vertices=face.blend(w, face.neutral), template=face.neutral, fps=30.0),
                   tmp_path / "x.glb", face.triangles, audio_path=tmp_path / "none.wav")
    assert not (tmp_path / "x.glb").exists() and not (tmp_path / "x.wav").exists()


def test_pca_glb_for_another_mesh(tmp_path):
    v, tri = uv_sphere()
    t = np.arange(50)[:, None, None] / 25.0
    motion = 0.01 * np.sin(2 * np.pi * t) * v[None] + 0.004 * np.cos(5 * t) * np.roll(v, 3, axis=0)[None]
    result = SimpleNamespace(vertices=(v[None] + motion).astype(np.float32), template=v, fps=25.0)
    report = export_glb(result, tmp_path / "s.glb", tri, tol_mm=0.05)
    assert report.kind == "pca" and 1 <= report.n_targets <= 4 and report.n_keyframes == 50
    assert report.error_mm["max"] <= 0.05 and report.audio_path is None
    gltf, blob = check_spec(tmp_path / "s.glb")
    times, _, verts = animated_vertices(gltf, blob)
    np.testing.assert_allclose(times, np.arange(50) / 25.0, atol=1e-6)
    err_mm = np.linalg.norm(verts - result.vertices, axis=-1).max() * 1000
    assert err_mm <= 0.05 + 1e-3 and err_mm == pytest.approx(report.error_mm["max"], abs=1e-3)
    # a coarser tolerance needs fewer targets
    coarse = export_glb(result, tmp_path / "c.glb", tri, tol_mm=5.0)
    assert coarse.n_targets <= report.n_targets and coarse.error_mm["max"] <= 5.0


def test_pca_basis_on_the_head_when_asked(tmp_path, face):
    w = np.zeros((30, 52), np.float32)
    w[:, face.blendshape_index("jawOpen")] = np.linspace(0, 1, 30)
    result = SimpleNamespace(vertices=face.blend(w, face.neutral), template=face.neutral, fps=30.0)
    report = export_glb(result, tmp_path / "p.glb", face.triangles, basis="pca")
    assert report.kind == "pca" and report.n_targets == 1 and report.error_mm["lip_max"] < 1e-3


def test_bad_exports_leave_nothing(tmp_path, face):
    v, tri = uv_sphere()
    ok = SimpleNamespace(vertices=np.stack([v, v * 1.01]), template=v, fps=30.0)
    with pytest.raises(ExportError, match=".glb"):
        export_glb(ok, tmp_path / "x.gltf", tri)
    with pytest.raises(ExportError, match="does not exist"):
        export_glb(ok, tmp_path / "missing" / "x.glb", tri)
    with pytest.raises(ExportError, match="no ARKit basis"):
        export_glb(ok, tmp_path / "x.glb", tri, basis="arkit")
    bad = SimpleNamespace(vertices=np.stack([v, v * np.nan]), template=v, fps=30.0)
    with pytest.raises(ExportError, match="NaN"):
        export_glb(bad, tmp_path / "x.glb", tri)
    with pytest.raises(ExportError, match="triangles"):
        export_glb(ok, tmp_path / "x.glb", tri + 10_000)
    with pytest.raises(ExportError, match="audio"):
        export_glb(ok, tmp_path / "x.glb", tri, audio=np.array([np.nan], np.float32))
    assert list(tmp_path.iterdir()) == []
    keep = tmp_path / "keep.glb"
    keep.write_bytes(b"precious")
    with pytest.raises(ExportError):
        export_glb(bad, keep, tri)
    assert keep.read_bytes() == b"precious"


def test_vtk_gltf_reader_plays_the_animation(tmp_path, face):
    """A second, independent glTF implementation (VTK's reader) applies the morph targets
    and the weights animation to the same vertices."""
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    w = np.zeros((30, 52), np.float32)
    w[:, face.blendshape_index("jawOpen")] = np.linspace(0, 1, 30)
    w[:, face.blendshape_index("mouthSmileLeft")] = np.linspace(0.5, 0, 30)
    result = SimpleNamespace(vertices=face.blend(w, face.neutral), template=face.neutral, fps=30.0)
    export_glb(result, tmp_path / "jaw.glb", face.triangles)
    reader = vtk.vtkGLTFReader()
    reader.SetFileName(str(tmp_path / "jaw.glb"))
    reader.ApplyDeformationsToGeometryOn()
    reader.UpdateInformation()
    assert reader.GetNumberOfAnimations() == 1
    reader.EnableAnimation(0)
    reader.SetFrameRate(30)
    reader.UpdateInformation()
    for frame in (0, 11, 29):
        reader.UpdateTimeStep(frame / 30.0)
        it = reader.GetOutput().NewIterator()
        it.InitTraversal()
        points = vtk_to_numpy(it.GetCurrentDataObject().GetPoints().GetData())
        np.testing.assert_allclose(points, result.vertices[frame], atol=1e-6)


# -- the export command ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    return write_tone(tmp_path_factory.mktemp("clip") / "speech.wav", 1.0, 170.0)


@pytest.mark.slow
def test_cli_export_glb_and_arkit_csv(tmp_path, tiny_ckpt, clip, caplog):
    import csv
    import logging

    from memorytalker.cli import main

    out = tmp_path / "take.glb"
    with caplog.at_level(logging.INFO):
        rc = main(["export", str(clip), "--checkpoint", str(tiny_ckpt), "-o", str(out),
                   "--arkit", str(tmp_path / "take.csv"), "--style-scale", "1.5"])
    assert rc == 0
    assert "lip error mean" in caplog.text and "arkit morph targets" in caplog.text   # fit errors printed
    gltf, blob = check_spec(out)
    assert len(gltf.meshes[0].primitives[0].targets) == 52
    times, weights, _ = animated_vertices(gltf, blob)
    assert len(times) == 30                                         # 1 s at 30 fps
    rows = list(csv.reader(open(tmp_path / "take.csv", newline="")))
    assert len(rows) == 31
    np.testing.assert_allclose(np.array([[float(x) for x in r[2:54]] for r in rows[1:]]), weights, atol=1e-5)
    assert (tmp_path / "take.wav").exists()
    doc = json.loads((tmp_path / "take.run.json").read_text())
    assert doc["overrides"]["style_scale"] == 1.5
    assert doc["extra"]["arkit"]["lip_error_mm"]["max"] >= 0 and doc["extra"]["glb"]["targets"] == 52


@pytest.mark.slow
def test_cli_export_arkit_json_and_pca_glb(tmp_path, tiny_ckpt, clip):
    from memorytalker.cli import main

    assert main(["export", str(clip), "--checkpoint", str(tiny_ckpt), "--arkit", str(tmp_path / "c.json"),
                 "--glb", str(tmp_path / "p.glb"), "--glb-basis", "pca", "--arkit-smoothness", "0.01"]) == 0
    doc = json.loads((tmp_path / "c.json").read_text())
    assert doc["n_frames"] == 30 and doc["fit"]["smoothness"] == 0.01
    gltf, _ = check_spec(tmp_path / "p.glb")
    assert gltf.meshes[0].extras["targetNames"][0] == "pca00"


@pytest.mark.parametrize("extra, message", [
    (["--arkit", "x.txt"], ".a2f.json (NVIDIA Audio2Face) or .json"),
    (["--glb", "x.gltf"], "must end in .glb"),
    (["--arkit", "missing/x.csv"], "does not exist"),
    (["-o", "x.glb", "--arkit-smoothness", "-1"], "--arkit-smoothness"),
])
def test_cli_export_bad_arguments(tmp_path, tiny_ckpt, clip, capsys, monkeypatch, extra, message):
    from memorytalker.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["export", str(clip), "--checkpoint", str(tiny_ckpt), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []                 # checked before the inference


def test_cli_export_arkit_needs_the_basis(tmp_path, clip):
    from memorytalker.cli import main
    from memorytalker.testing import tiny_checkpoint

    v, tri = uv_sphere()
    ckpt = tiny_checkpoint(tmp_path / "sphere", template=v, triangles=tri)
    rc = main(["export", str(clip), "--checkpoint", str(ckpt), "--arkit", str(tmp_path / "a.csv")])
    assert rc == 2 and not (tmp_path / "a.csv").exists()
    assert main(["export", str(clip), "--checkpoint", str(ckpt), "-o", str(tmp_path / "s.glb")]) == 0
    gltf, _ = check_spec(tmp_path / "s.glb")
    assert gltf.meshes[0].extras["targetNames"][0] == "pca00"


def test_cli_export_audio2face_timecode_and_source_sound(tmp_path, tiny_ckpt):
    """`--arkit OUT.a2f.json` (trackPath: the clip), `--arkit-timecode-start` on the CSV, and
    the .wav beside the .glb at the recording's own 48 kHz stereo."""
    from memorytalker.cli import main

    t = np.arange(48000) / 48000
    stereo = np.stack([0.3 * np.sin(2 * np.pi * 170 * t), 0.2 * np.sin(2 * np.pi * 230 * t)], 1)
    clip = tmp_path / "take48k.wav"
    sf.write(clip, stereo.astype(np.float32), 48000)
    ck = ["--checkpoint", str(tiny_ckpt)]
    assert main(["export", str(clip), *ck, "-o", str(tmp_path / "t.glb"),
                 "--arkit", str(tmp_path / "t.a2f.json")]) == 0
    doc = json.loads((tmp_path / "t.a2f.json").read_text())
    assert doc["trackPath"] == str(clip.resolve()) and doc["numFrames"] == 30
    assert doc["exportFps"] == 30.0 and len(doc["facsNames"]) == 52
    wav, sr = sf.read(tmp_path / "t.wav", dtype="float32")
    assert sr == 48000 and wav.shape == (48000, 2)
    np.testing.assert_allclose(wav, stereo, atol=1e-4)
    assert main(["export", str(clip), *ck, "--arkit", str(tmp_path / "t.csv"),
                 "--arkit-timecode-start", "14:03:27:10"]) == 0
    rows = (tmp_path / "t.csv").read_text().split("\n")
    assert rows[1].startswith("14:03:27:10.000,61,") and rows[30].startswith("14:03:28:09.000,61,")


@pytest.mark.parametrize("extra, message", [
    (["--arkit", "x.csv", "--arkit-timecode-start", "25:00:00:00"], "out of range"),
    (["--arkit", "x.csv", "--arkit-timecode-start", "10:00"], "HH:MM:SS:FF"),
    (["--arkit", "x.a2f.json", "--arkit-timecode-start", "10:00:00:00"], "give --arkit OUT.csv"),
])
def test_cli_export_bad_timecodes(tmp_path, tiny_ckpt, clip, capsys, monkeypatch, extra, message):
    from memorytalker.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["export", str(clip), "--checkpoint", str(tiny_ckpt), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []                 # checked before the inference
