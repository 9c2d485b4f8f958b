"""Export: mp4 read back with ffprobe/ffmpeg, file formats round trips, failures leave no trace."""

from __future__ import annotations

import argparse
import dataclasses
import errno
import json
import re
import shutil
import subprocess
import threading
import wave
from pathlib import Path

import numpy as np
import pytest

from memorytalker.commands import export as export_cmd
from memorytalker.errors import ExportError
from memorytalker.media import export, provenance, render, video, writers
from memorytalker.media.ffmpeg import ffmpeg_exe
from memorytalker.model.inference import InferenceResult, Overrides
from memorytalker.testing import uv_sphere as _uv_sphere
from memorytalker.utils.files import sha256_file
from memorytalker.utils.progress import CallbackProgress
from tests.helpers import tone

SR = 16000


# -- helpers (small, self-contained) ----------------------------------------------------------

def uv_sphere(nu: int = 20, nv: int = 12, r: float = 0.1):
    return _uv_sphere(nu, nv, r)


def make_result(t: int = 15, fps: float = 30.0, n_slots: int = 6, seed: int = 0,
                value_address: bool = False) -> tuple[InferenceResult, np.ndarray]:
    rng = np.random.default_rng(seed)
    v, f = uv_sphere()
    verts = np.repeat(v[None], t, axis=0)
    verts[:, v[:, 2] > 0, 1] += np.linspace(0.0, 0.02, t)[:, None]
    verts += rng.normal(scale=1e-4, size=verts.shape).astype(np.float32)
    logits = rng.normal(size=(t, n_slots)).astype(np.float32)
    ka = (np.exp(logits) / np.exp(logits).sum(1, keepdims=True)).astype(np.float32)
    mem = rng.normal(size=(n_slots, 4)).astype(np.float32)
    w = rng.uniform(0.2, 1.5, n_slots).astype(np.float32)
    res = InferenceResult(
        vertices=verts.astype(np.float32), template=v, fps=fps, content_logits=logits,
        key_address=ka, style_features=rng.normal(size=n_slots).astype(np.float32),
        predicted_style_weights=w * 0.9, style_weights=w, predicted_style_scale=0.9,
        style_scale=1.0, stylised_memory=mem * w[:, None], generic_memory=mem,
        retrieved=ka @ (mem * w[:, None]), generic_retrieved=ka @ mem,
        value_address=ka[::-1].copy() if value_address else None,
        overrides=Overrides(style_scale=1.0), timings={"decode": 0.01})
    return res, f


def write_wav(path: Path, wav: np.ndarray) -> Path:
    pcm = (np.clip(wav, -1, 1) * 32767).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(SR)
        w.writeframes(pcm.tobytes())
    return path


def probe(path: Path) -> dict:
    """Streams of a media file: {"video": {...}, "audio": {...} or None}."""
    if shutil.which("ffprobe"):
        out = subprocess.run(
            ["ffprobe", "-v", "error", "-count_frames", "-show_entries",
             "stream=codec_type,codec_name,width,height,r_frame_rate,nb_read_frames,duration,"
             "pix_fmt", "-of", "json", str(path)], capture_output=True, text=True, check=True)
        streams = json.loads(out.stdout)["streams"]
        info: dict = {"audio": None}
        for s in streams:
            if s["codec_type"] == "video":
                num, den = s["r_frame_rate"].split("/")
                info["video"] = {"codec": s["codec_name"], "width": s["width"],
                                 "height": s["height"], "fps": int(num) / int(den),
                                 "frames": int(s["nb_read_frames"]), "pix_fmt": s["pix_fmt"]}
            elif s["codec_type"] == "audio":
                info["audio"] = {"codec": s["codec_name"], "duration": float(s["duration"])}
        return info
    # fallback: the bundled ffmpeg decodes the file and reports what it saw
    out = subprocess.run([ffmpeg_exe(), "-hide_banner", "-i", str(path), "-f", "null",
                          "-"], capture_output=True, text=True)
    err = out.stderr
    v = re.search(r"Video: (\w+).*?(yuv\w+).*?(\d+)x(\d+).*?([\d.]+) fps", err)
    frames = re.findall(r"frame=\s*(\d+)", err)
    a = re.search(r"Audio: (\w+)", err)
    times = re.findall(r"time=(\d+):(\d+):([\d.]+)", err)
    h, m, s = times[-1]
    return {"video": {"codec": v.group(1), "pix_fmt": v.group(2), "width": int(v.group(3)),
                      "height": int(v.group(4)), "fps": float(v.group(5)),
                      "frames": int(frames[-1])},
            "audio": {"codec": a.group(1), "duration": int(h) * 3600 + int(m) * 60 + float(s)}
            if a else None}


def listing(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


# -- video -------------------------------------------------------------------------------------

def test_mp4_with_audio_reads_back(gl, tmp_path):
    res, f = make_result(t=15)
    tim: dict = {}
    out = video.export_video(res, tmp_path / "clip.mp4", f, audio=tone(0.5, 440.0, envelope=None), width=96,
                              height=80, timings=tim)
    assert out == tmp_path / "clip.mp4" and listing(tmp_path) == ["clip.mp4"]
    info = probe(out)
    v = info["video"]
    assert (v["codec"], v["pix_fmt"], v["width"], v["height"]) == ("h264", "yuv420p", 96, 80)
    assert v["frames"] == 15 and abs(v["fps"] - 30.0) < 1e-6
    assert info["audio"]["codec"] == "aac"
    assert abs(info["audio"]["duration"] - 0.5) <= 2 / 30
    assert set(tim) >= {"render", "encode", "mux", "total"} and tim["total"] > 0


def test_odd_size_made_even_and_audio_file_and_side_by_side(gl, tmp_path):
    a, f = make_result(t=12)
    b, _ = make_result(t=7, seed=3)
    wav = write_wav(tmp_path / "speech.wav", tone(12 / 30, 220.0, envelope=None))
    out = video.export_video([a, b], tmp_path / "cmp.mp4", f, audio_path=wav, width=65,
                              height=51, labels=["one", "two"], internals_strip=True)
    v = probe(out)["video"]
    assert v["width"] % 2 == 0 and v["height"] % 2 == 0
    assert v["width"] == 2 * 64  # panes x pane width (65 -> 64)
    assert v["height"] == 50 + render._even(max(48, 50 // 5))
    assert v["frames"] == 12  # the longest clip sets the length
    assert abs(probe(out)["audio"]["duration"] - 12 / 30) <= 2 / 30


def _lag(a: np.ndarray, b: np.ndarray) -> int:
    """The shift (samples) of ``a`` against ``b`` with the largest cross-correlation."""
    n = len(a) + len(b)
    xc = np.fft.irfft(np.fft.rfft(a, n) * np.conj(np.fft.rfft(b, n)), n)
    k = int(np.argmax(xc))
    return k if k <= len(a) else k - n


@pytest.mark.parametrize("container", ["wav", "m4a"])
def test_mp4_carries_the_source_audio(gl, tmp_path, container):
    """The mp4's sound is the file's own (48 kHz stereo, channels kept apart), in sync: the
    cross-correlation of each channel with the source peaks at lag 0; the model still reads
    the 16 kHz mono clip. A .wav, and an .m4a (AAC) that only ffmpeg reads."""
    import soundfile as sf

    from memorytalker.media.audio import load_audio
    from memorytalker.media.ffmpeg import decode_audio

    rng = np.random.default_rng(11)
    n = 24000                                                     # 0.5 s = 15 frames at 30 fps
    env = np.repeat(rng.uniform(0, 1, 50) > 0.5, n // 50)[:, None]
    src_wave = (0.25 * env * rng.standard_normal((n, 2))).astype(np.float32)   # L, R independent
    src = tmp_path / "take48k.wav"
    sf.write(src, src_wave, 48000, subtype="PCM_16")
    if container == "m4a":
        subprocess.run([ffmpeg_exe(), "-loglevel", "error", "-i", str(src), "-c:a", "aac",
                        "-b:a", "256k", str(tmp_path / "take48k.m4a")], check=True)
        src = tmp_path / "take48k.m4a"
    res, f = make_result(t=15)
    plan = export.ExportPlan(video=tmp_path / "take.mp4", width=48, height=48)
    wave16 = load_audio(src)
    export.write_exports(plan, [res], engine=None, audio_paths=[src], audio=wave16, overrides=None,
                         triangles=f, sound_path=src)
    back, sr = decode_audio(tmp_path / "take.mp4", 10.0)
    assert sr == 48000 and back.shape[1] == 2
    assert abs(len(back) - n) <= 1024                              # cut/padded at 15 frames
    ref = decode_audio(src, 10.0)[0]
    m = min(len(back), len(ref), n)
    for c in (0, 1):
        assert _lag(back[:m, c], ref[:m, c]) == 0
        assert np.corrcoef(back[:m, c], ref[:m, c])[0, 1] > 0.8    # the same channel (AAC of noise)
        assert abs(np.corrcoef(back[:m, c], ref[:m, 1 - c])[0, 1]) < 0.2  # not the other
    assert wave16.ndim == 1 and len(wave16) == n // 3                # the model's input


def test_mp4_sound_falls_back_to_the_clip(gl, tmp_path, caplog):
    """No file for the clip (a recording), or a file that is another clip: the 16 kHz clip."""
    import logging

    from memorytalker.media.ffmpeg import decode_audio

    res, f = make_result(t=15)
    other = write_wav(tmp_path / "other.wav", tone(2.0, 440.0, envelope=None))
    for name, path in (("take.mp4", tmp_path / "live take"), ("other.mp4", other)):
        plan = export.ExportPlan(video=tmp_path / name, width=48, height=48)
        with caplog.at_level(logging.WARNING):
            export.write_exports(plan, [res], engine=None, audio_paths=[path], audio=tone(0.5, 440.0, envelope=None),
                                 overrides=None, triangles=f, sound_path=path)
        back, sr = decode_audio(tmp_path / name, 10.0)
        assert sr == SR and back.shape[1] == 1 and abs(len(back) - SR // 2) <= 1024
    assert "other.wav holds 2.000 s of audio, the clip 0.500 s" in caplog.text


@pytest.mark.parametrize("rate, channels, expected", [
    (48000, 2, ["-c:a", "aac", "-b:a", "192k"]), (44100, 1, ["-c:a", "aac", "-b:a", "88k"]),
    (16000, 1, ["-c:a", "aac", "-b:a", "48k"]),
    (192000, 2, ["-c:a", "aac", "-b:a", "192k", "-ar", "96000"]),
    (48000, 12, ["-c:a", "aac", "-b:a", "192k", "-ac", "2"]),
])
def test_aac_keeps_the_source_rate_and_channels(rate, channels, expected):
    assert video.aac_arguments(rate, channels) == expected


def test_video_without_audio(gl, tmp_path):
    res, f = make_result(t=5)
    info = probe(video.export_video(res, tmp_path / "silent.mp4", f, width=48, height=48))
    assert info["video"]["frames"] == 5 and info["audio"] is None


def test_fractional_fps_is_kept(gl, tmp_path):
    res, f = make_result(t=6, fps=25.0)
    info = probe(video.export_video(res, tmp_path / "pal.mp4", f, width=48, height=48))
    assert abs(info["video"]["fps"] - 25.0) < 1e-6 and info["video"]["frames"] == 6
    assert video._fps_arg(30000 / 1001) == "30000/1001"


def test_bad_destinations_raise_and_leave_nothing(gl, tmp_path):
    res, f = make_result(t=3)
    with pytest.raises(ExportError, match="does not exist"):
        video.export_video(res, tmp_path / "missing" / "x.mp4", f, width=32, height=32)
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    with pytest.raises(ExportError, match="not a folder"):
        video.export_video(res, blocker / "x.mp4", f, width=32, height=32)
    with pytest.raises(ExportError, match="must end in"):
        video.export_video(res, tmp_path / "x.gif", f)
    with pytest.raises(ExportError, match="is a folder"):
        video.export_video(res, tmp_path, f)
    with pytest.raises(ExportError, match="does not exist"):
        writers.export_vertices_npy(res, tmp_path / "nope" / "v.npy")
    assert listing(tmp_path) == ["afile"]


def test_topology_mismatch_raises_before_rendering(tmp_path, monkeypatch):
    a, f = make_result(t=3)
    v2, f2 = uv_sphere(nu=10, nv=6)
    b = InferenceResult(**{**a.__dict__, "vertices": np.repeat(v2[None], 3, 0), "template": v2})

    def no_render(*args, **kw):  # pragma: no cover - must not be reached
        raise AssertionError("rendered before checking the topology")

    monkeypatch.setattr(render, "make_offscreen_plotter", no_render)
    with pytest.raises(ExportError, match="give one triangle array per clip"):
        video.export_video([a, b], tmp_path / "x.mp4", f)
    with pytest.raises(ExportError, match="clip 2: triangles index"):
        video.export_video([a, b], tmp_path / "x.mp4", [f, f])
    assert listing(tmp_path) == []


def test_cancel_keeps_the_previous_file(gl, tmp_path):
    res, f = make_result(t=15)
    dest = tmp_path / "keep.mp4"
    dest.write_bytes(b"previous export")
    ev = threading.Event()

    def cb(done, total, label):
        if done >= 5:
            ev.set()

    with pytest.raises(writers.ExportCancelled, match="cancelled"):
        video.export_video(res, dest, f, audio=tone(0.5, 440.0, envelope=None), width=48, height=48,
                            progress=CallbackProgress(cb, ev))
    assert dest.read_bytes() == b"previous export"
    assert listing(tmp_path) == ["keep.mp4"]  # temp files removed


def test_full_disk_is_a_clear_error(gl, tmp_path, monkeypatch):
    res, f = make_result(t=8)
    dest = tmp_path / "full.mp4"
    dest.write_bytes(b"old")
    real_write = video._FfmpegWriter.write

    def write(self, frame):
        if self.n_frames == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        real_write(self, frame)

    monkeypatch.setattr(video._FfmpegWriter, "write", write)
    with pytest.raises(ExportError, match="disk full"):
        video.export_video(res, dest, f, width=48, height=48)
    assert dest.read_bytes() == b"old" and listing(tmp_path) == ["full.mp4"]


def test_png_sequence(gl, tmp_path):
    res, f = make_result(t=4)
    d = tmp_path / "frames"
    d.mkdir()
    (d / "frame_00009.png").write_bytes(b"stale")
    (d / "notes.txt").write_text("mine")
    video.export_png_sequence(res, d, f, width=40, height=30)
    assert listing(d) == ["frame_00000.png", "frame_00001.png", "frame_00002.png",
                          "frame_00003.png", "notes.txt"]
    from PIL import Image

    img = np.asarray(Image.open(d / "frame_00002.png"))
    assert img.shape == (30, 40, 3)
    assert listing(tmp_path) == ["frames"]


# -- geometry and internals -------------------------------------------------------------------

def test_npy_round_trip_is_exact(tmp_path):
    res, _ = make_result(t=7)
    p = writers.export_vertices_npy(res, tmp_path / "v.npy")
    arr = np.load(p)
    assert arr.shape == (7, 3 * res.vertices.shape[1]) and arr.dtype == np.float32
    assert np.array_equal(arr.reshape(7, -1, 3), res.vertices)
    assert np.array_equal(arr[:, 3:6], res.vertices[:, 1])  # x, y, z per vertex


def read_obj(path: Path):
    vs, fs = [], []
    for line in path.read_text().splitlines():
        if line.startswith("v "):
            vs.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            fs.append([int(x.split("/")[0]) - 1 for x in line.split()[1:4]])
    return np.asarray(vs), np.asarray(fs)


def read_ply(path: Path):
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    assert header[1] == "format binary_little_endian 1.0"
    nv = int(next(h for h in header if h.startswith("element vertex")).split()[-1])
    nf = int(next(h for h in header if h.startswith("element face")).split()[-1])
    verts = np.frombuffer(data, dtype="<f4", count=3 * nv, offset=end).reshape(nv, 3)
    rec = np.frombuffer(data, dtype=np.dtype([("n", "u1"), ("v", "<i4", (3,))]), count=nf,
                        offset=end + 12 * nv)
    assert np.all(rec["n"] == 3) and end + 12 * nv + 13 * nf == len(data)
    return verts, rec["v"]


def test_obj_and_ply_round_trips(tmp_path):
    res, f = make_result(t=3)
    d = writers.export_meshes(res, tmp_path / "obj", "obj", f)
    assert listing(d) == ["frame_00000.obj", "frame_00001.obj", "frame_00002.obj"]
    for t in range(3):
        v, faces = read_obj(d / f"frame_{t:05d}.obj")
        np.testing.assert_allclose(v, res.vertices[t], atol=5e-7 + 1e-9)
        assert np.array_equal(faces, f)
    d = writers.export_meshes(res, tmp_path / "ply", "ply", f)
    for t in range(3):
        v, faces = read_ply(d / f"frame_{t:05d}.ply")
        assert np.array_equal(v, res.vertices[t]) and np.array_equal(faces, f)
    with pytest.raises(ExportError, match="'obj' or 'ply'"):
        writers.export_meshes(res, tmp_path / "x", "stl", f)


@pytest.mark.parametrize("n_vertices", [5023, 23370], ids=["vocaset-flame", "biwi"])
def test_faceformer_npy_keeps_the_checkpoints_topology(tmp_path, n_vertices):
    """A model on VOCASET's (FLAME, 5,023) or BIWI's (23,370) topology writes exactly that:
    (T, 3V) = (T, 15069) or (T, 70110), which FaceFormer's render.py reshapes with its own
    defaults (``--vertice_dim``), and the PLY of the same mesh gives it the faces."""
    import soundfile as sf

    from memorytalker.cli import main
    from memorytalker.testing import tiny_checkpoint

    rng = np.random.default_rng(0)
    template = (0.05 * rng.standard_normal((n_vertices, 3))).astype(np.float32)
    tri = rng.integers(0, n_vertices, (2 * n_vertices, 3))
    ckpt = tiny_checkpoint(tmp_path / "m", template=template, triangles=tri)
    wav = tmp_path / "clip.wav"
    sf.write(wav, tone(0.4, 440.0, envelope=None), SR)
    assert main(["export", str(wav), "--checkpoint", str(ckpt), "--npy", str(tmp_path / "o.npy"),
                 "--ply-dir", str(tmp_path / "ply")]) == 0
    pred = np.load(tmp_path / "o.npy")
    assert pred.shape == (12, 3 * n_vertices) and pred.dtype == np.float32
    v, faces = read_ply(tmp_path / "ply" / "frame_00000.ply")       # render.py takes its faces
    assert v.shape == (n_vertices, 3) and np.array_equal(faces, tri)
    # FaceFormer render.py: np.reshape(predicted_vertices, (-1, args.vertice_dim // 3, 3))
    frames = np.reshape(pred, (-1, (3 * n_vertices) // 3, 3))
    assert frames.shape == (12, n_vertices, 3)
    assert main(["infer", str(wav), "--checkpoint", str(ckpt), "-o", str(tmp_path / "i.npz")]) == 0
    with np.load(tmp_path / "i.npz") as z:
        np.testing.assert_allclose(frames, z["vertices"], atol=1e-6)


def test_internals_npz_keys(tmp_path):
    res, _ = make_result(t=5, value_address=True)
    p = writers.export_internals_npz(res, tmp_path / "i.npz")
    with np.load(p, allow_pickle=False) as z:
        keys = set(z.files)
        assert keys == {"key_address", "content_logits", "style_features", "style_weights",
                        "predicted_style_weights", "stylised_memory", "generic_memory",
                        "retrieved", "generic_retrieved", "value_address", "style_scale",
                        "predicted_style_scale", "fps", "n_frames", "overrides"}
        assert np.array_equal(z["key_address"], res.key_address)
        assert np.array_equal(z["value_address"], res.value_address)
        assert float(z["fps"]) == 30.0 and int(z["n_frames"]) == 5
        assert json.loads(str(z["overrides"]))["style_scale"] == 1.0
    res2, _ = make_result(t=5)
    with np.load(writers.export_internals_npz(res2, tmp_path / "j.npz")) as z:
        assert "value_address" not in z.files


def test_run_json_fields(tmp_path):
    audio = write_wav(tmp_path / "a.wav", tone(0.1, 440.0, envelope=None))
    sha = sha256_file(audio)
    import hashlib

    assert sha == hashlib.sha256(audio.read_bytes()).hexdigest()
    p = provenance.write_run_json(tmp_path / "run.json", checkpoint_sha256="ab" * 32,
                              audio_sha256=sha, overrides=Overrides(style_scale=1.5),
                              fps=30, extra={"camera": "front", "out": tmp_path / "x.mp4"})
    doc = json.loads(p.read_text())
    from memorytalker import __version__

    assert doc["memorytalker_version"] == __version__
    assert doc["checkpoint_sha256"] == "ab" * 32 and doc["audio_sha256"] == sha
    assert doc["overrides"] == {"style_scale": 1.5, "slot_weights": {}, "generic": False, "closure": "auto"}
    assert doc["fps"] == 30.0 and doc["extra"]["camera"] == "front"
    assert doc["extra"]["out"] == str(tmp_path / "x.mp4")
    assert "git_revision" in doc and re.match(r"\d{4}-\d\d-\d\dT", doc["created"])
    assert listing(tmp_path) == ["a.wav", "run.json"]


def test_run_record_is_the_one_provenance(tmp_path):
    """audio_sha256 is the file's sha256 for every caller; in-memory audio has none."""
    from types import SimpleNamespace

    audio = write_wav(tmp_path / "a.wav", tone(0.1, 440.0, envelope=None))
    engine = SimpleNamespace(checkpoint_sha256="cd" * 32, checkpoint_path=tmp_path / "m.safetensors")
    rec = provenance.run_record(engine=engine, audio_paths=[audio], overrides=Overrides(), fps=30,
                            command="studio export", outputs=[tmp_path / "x.mp4"], camera="front")
    assert rec["audio_sha256"] == sha256_file(audio) and rec["checkpoint_sha256"] == "cd" * 32
    assert rec["extra"]["audio"] == str(audio) and rec["extra"]["camera"] == "front"
    assert rec["extra"]["outputs"] == [str(tmp_path / "x.mp4")] and rec["extra"]["template"] is None
    two = provenance.run_record(engine=engine, audio_paths=[audio, Path("in-memory")], overrides=None,
                            fps=30, command="export", outputs=[])
    assert two["audio_sha256"] == [sha256_file(audio), None]
    doc = json.loads(provenance.write_run_json(tmp_path / "r.json", **two).read_text())
    assert doc["audio_sha256"] == [sha256_file(audio), None] and doc["extra"]["command"] == "export"


def test_cli_arguments_parse():
    parser = export_cmd.add_arguments(argparse.ArgumentParser())
    args = parser.parse_args(["a.wav", "-o", "o.mp4", "--compare", "b.wav", "c.wav",
                              "--style-scale", "1.5", "--camera", "side", "--labels",
                              "--internals", "--npz", "i.npz"])
    assert args.compare == [Path("b.wav"), Path("c.wav")] and args.style_scale == 1.5
    assert args.camera == "side" and args.labels and args.internals and not args.generic
    with pytest.raises(SystemExit):
        parser.parse_args(["a.wav", "--camera", "top"])


def test_cli_rejects_unknown_suffix_before_inference(tmp_path):
    parser = export_cmd.add_arguments(argparse.ArgumentParser())
    args = parser.parse_args([str(tmp_path / "a.wav"), "-o", str(tmp_path / "o.gif")])

    def factory(ckpt):  # pragma: no cover - must not be reached
        raise AssertionError("engine built before the output was checked")

    with pytest.raises(ExportError, match="suffix"):
        export.run_export(args, factory)


def test_probe_fallback_parses_the_bundled_ffmpeg(gl, tmp_path, monkeypatch):
    res, f = make_result(t=9)
    out = video.export_video(res, tmp_path / "c.mp4", f, audio=tone(0.3, 440.0, envelope=None), width=48,
                              height=40)
    monkeypatch.setattr(shutil, "which", lambda name: None)
    info = probe(out)
    assert info["video"]["frames"] == 9 and info["video"]["width"] == 48
    assert info["audio"]["codec"] == "aac"


@pytest.mark.slow
def test_cli_end_to_end_with_a_tiny_real_model(gl, tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("transformers")
    from memorytalker.model.inference import Engine
    from memorytalker.testing import tiny_checkpoint

    v, f = uv_sphere()
    ckpt = tiny_checkpoint(tmp_path / "ckpt", template=v, triangles=f)
    wav = write_wav(tmp_path / "speech.wav", tone(0.4, 180.0, envelope=None))
    wav2 = write_wav(tmp_path / "other.wav", tone(0.3, 300.0, envelope=None))
    parser = export_cmd.add_arguments(argparse.ArgumentParser())
    args = parser.parse_args([str(wav), "-o", str(tmp_path / "out.mp4"), "--checkpoint",
                              str(ckpt), "--compare", str(wav2), "--width", "64", "--height",
                              "48", "--labels", "--internals", "--npy", str(tmp_path / "v.npy"),
                              "--npz", str(tmp_path / "i.npz"), "--obj-dir",
                              str(tmp_path / "obj")])
    built = []

    def factory(path):
        engine = Engine.from_checkpoint(path)
        built.append((path, engine))
        return engine

    assert export.run_export(args, factory) == 0
    assert [p for p, _ in built] == [ckpt]
    info = probe(tmp_path / "out.mp4")
    assert info["video"]["frames"] == 12 and info["video"]["width"] == 128
    assert info["audio"]["codec"] == "aac"
    assert np.load(tmp_path / "v.npy").shape == (12, 3 * v.shape[0])
    assert len(list((tmp_path / "obj").glob("frame_*.obj"))) == 12
    doc = json.loads((tmp_path / "out.run.json").read_text())
    assert doc["audio_sha256"] == [sha256_file(wav), sha256_file(wav2)]
    assert doc["checkpoint_sha256"] == built[0][1].checkpoint_sha256 == sha256_file(ckpt)
    assert doc["extra"]["n_frames"] == [12, 9]


def test_export_command_parses_back_to_the_same_plan(tmp_path):
    """What the studio's export dialog shows is a command that means the same export."""
    import shlex

    from memorytalker.model.decode_options import DecodeOptions, decode_options

    plan = export.ExportPlan(video=tmp_path / "a b.mp4", png_dir=tmp_path / "png", npy=tmp_path / "v.npy",
                             obj_dir=tmp_path / "obj", ply_dir=tmp_path / "ply", npz=tmp_path / "i.npz",
                             arkit=tmp_path / "c.csv", glb=tmp_path / "g.glb",
                             run_json=tmp_path / "r.json", width=320, height=240, camera="side",
                             labels=True, internals=True, displacement=True,
                             arkit_smoothness=0.1, glb_basis="pca")
    options = DecodeOptions(tmp_path / "m.safetensors", tmp_path / "t.obj",
                            Overrides(style_scale=1.0 / 3.0, slot_weights=((3, 0.1), (12, 2.5)),
                                      generic=False))
    cmd = export.export_command(plan, tmp_path / "clip.wav", options)
    assert cmd[:3] == ["memorytalker", "export", str(tmp_path / "clip.wav")]
    args = export_cmd.add_arguments(argparse.ArgumentParser()).parse_args(
        shlex.split(shlex.join(cmd))[2:])                    # through the shell's quoting
    assert export.ExportPlan.from_args(args) == plan
    assert decode_options(args) == options                  # 1/3 survives exactly
    # only what renders gets the frame options; generic is a flag
    bare = export.ExportPlan(npy=tmp_path / "v.npy")
    cmd = export.export_command(bare, "c.wav", DecodeOptions(overrides=Overrides(generic=True)))
    assert cmd == ["memorytalker", "export", "c.wav", "--npy", str(tmp_path / "v.npy"), "--generic"]
    with pytest.raises(ExportError, match="nothing to export"):
        export.ExportPlan().check()
    with pytest.raises(ExportError, match="does not exist"):
        export.ExportPlan(npy=tmp_path / "missing" / "v.npy").check()


def test_write_exports_is_the_one_writer(tmp_path):
    from types import SimpleNamespace

    res, f = make_result(t=6)
    engine = SimpleNamespace(triangles=f, slot_labels=[f"s{i}" for i in range(6)],
                             checkpoint_path=None, checkpoint_sha256="ab" * 32)
    audio = write_wav(tmp_path / "a.wav", tone(0.2, 440.0, envelope=None))
    plan = export.ExportPlan(npy=tmp_path / "v.npy", npz=tmp_path / "i.npz", ply_dir=tmp_path / "ply")
    written = export.write_exports(plan, [res], engine=engine, audio_paths=[audio], audio=None,
                                   overrides=res.overrides, command="studio export",
                                   equivalent_command="memorytalker export ...")
    assert written == [tmp_path / "v.npy", tmp_path / "i.npz", tmp_path / "ply",
                       tmp_path / "v.run.json"]
    np.testing.assert_array_equal(np.load(tmp_path / "v.npy"), res.vertices.reshape(6, -1))
    assert list(np.load(tmp_path / "i.npz")["slot_labels"]) == engine.slot_labels
    doc = json.loads((tmp_path / "v.run.json").read_text())
    assert doc["extra"]["command"] == "studio export"
    assert doc["extra"]["equivalent_command"] == "memorytalker export ..."
    assert doc["extra"]["outputs"] == [str(p) for p in written[:-1]]
    assert doc["overrides"]["style_scale"] == 1.0 and doc["audio_sha256"] == sha256_file(audio)


def test_internals_npz_interrupted_inside_a_member_close_raises_the_interruption(tmp_path, monkeypatch):
    """A signal landing inside zipfile's own close of a member (seen under load): the
    interruption comes out (not zipfile's 'open writing handle' ValueError), no file is left.
    A real SIGTERM, raised at the entry of the third member's close, under the CLI's handlers."""
    import signal
    import zipfile

    from memorytalker.utils.signals import Terminated, signals_as_exceptions

    res, _ = make_result(t=12)
    real_close, calls = zipfile._ZipWriteFile.close, []

    def close(self):
        calls.append(1)
        if len(calls) == 3:                  # the third member: a signal at entry
            signal.raise_signal(signal.SIGTERM)
        return real_close(self)

    monkeypatch.setattr(zipfile._ZipWriteFile, "close", close)
    with pytest.raises(KeyboardInterrupt) as caught, signals_as_exceptions():
        writers.export_internals_npz(res, tmp_path / "i.npz", vertices=True)
    assert isinstance(caught.value, Terminated) and caught.value.signum == signal.SIGTERM
    assert len(calls) == 3                   # held back until that close was done, then raised
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []


def test_signals_deferred_holds_a_signal_until_the_step_is_done():
    """A SIGTERM inside ``signals_deferred`` waits for the step's end, then comes out as the
    CLI's interruption; without a signal nothing is raised; the handlers come back."""
    import signal

    from memorytalker.utils.signals import Terminated, signals_as_exceptions, signals_deferred

    before = signal.getsignal(signal.SIGTERM)
    done = []
    with signals_as_exceptions():
        with pytest.raises(Terminated) as caught:
            with signals_deferred():
                signal.raise_signal(signal.SIGTERM)
                signal.raise_signal(signal.SIGTERM)   # twice: raised once
                done.append("the step ran to its end")
        with signals_deferred():
            done.append("no signal")
    assert caught.value.signum == signal.SIGTERM
    assert done == ["the step ran to its end", "no signal"]
    assert signal.getsignal(signal.SIGTERM) is before


def test_comparison_command_parses_back_to_every_pane(tmp_path):
    """A side-by-side export of panes with their own checkpoint, template, overrides and name
    gives one command; its argument parser reads back the plan, the first pane's options,
    every --pane and the sound track."""
    import shlex

    from memorytalker.model.decode_options import DecodeOptions, decode_options

    plan = export.ExportPlan(video=tmp_path / "cmp.mp4", run_json=tmp_path / "cmp.run.json",
                             width=240, height=200, labels=True, internals=True)
    first = export.Pane(tmp_path / "a.wav", DecodeOptions(tmp_path / "m.safetensors", tmp_path / "t.obj",
                                                          Overrides(style_scale=1.0 / 3.0)), "main: a.wav")
    panes = [export.Pane(tmp_path / "b c.wav", DecodeOptions(tmp_path / "other model.safetensors", None,
                                                             Overrides(slot_weights=((3, 0.1), (7, 2.5)))),
                         "it's \"B\""),
             export.Pane(tmp_path / "a.wav", DecodeOptions(None, None, Overrides(generic=True)), None)]
    cmd = export.export_command(plan, first.audio, first.options, panes=panes, sound=2, name=first.name)
    args = export_cmd.add_arguments(argparse.ArgumentParser()).parse_args(
        shlex.split(shlex.join(cmd))[2:])
    assert export.ExportPlan.from_args(args) == plan
    assert decode_options(args) == first.options and args.name == first.name
    assert [export.parse_pane(s) for s in args.pane] == panes and args.sound == 2
    assert [p.label for p in panes] == ["it's \"B\"", "a  generic"]
    # a lone clip keeps the short command
    assert "--pane" not in export.export_command(plan, first.audio, first.options)
    # shown: one line the shell reads back, quotes inside a pane in double quotes
    assert shlex.split(export.shell_join(cmd)) == cmd
    named = export.export_command(plan, first.audio, first.options,
                                  panes=[dataclasses.replace(panes[1], name="scale 1.50")])
    line = export.shell_join(named)
    assert shlex.split(line) == named and "'\"'\"'" not in line and "--name 'scale 1.50'\"" in line
    for tricky in (["a b", "it's", 'say "x"', "$HOME's", "`x`'s", "back\\slash's", "", "plain"],):
        assert shlex.split(export.shell_join(tricky)) == tricky


@pytest.mark.parametrize("spec,message", [
    ("", r"--pane '': the following arguments are required: audio"),
    ("b.wav --slot 3=1 --slot 3=2", r"--pane 'b.wav --slot 3=1 --slot 3=2': --slot '3=2': slot 3 is already given"),
    ("b.wav --bogus", r"--pane 'b.wav --bogus': unrecognized arguments: --bogus"),
    ("b.wav --device cuda", r"unrecognized arguments: --device cuda"),
    ("'b.wav", r"--pane \"'b.wav\": No closing quotation"),
    ("b.wav --style-scale nan", r"style scale nan: must be a finite number"),
])
def test_a_bad_pane_is_one_clear_error(spec, message):
    with pytest.raises(ExportError, match=message):
        export.parse_pane(spec)


@pytest.mark.slow
def test_cli_panes_with_their_own_checkpoints_and_overrides(gl, tmp_path):
    """``--pane`` decodes each pane with its own checkpoint and overrides; run.json records
    every pane (audio and checkpoint sha256, overrides) and the chosen sound track."""
    pytest.importorskip("torch")
    from memorytalker.model.inference import Engine
    from memorytalker.testing import tiny_checkpoint

    v, f = uv_sphere()
    ck1 = tiny_checkpoint(tmp_path / "ckpt", template=v, triangles=f, name="one")
    ck2 = tiny_checkpoint(tmp_path / "ckpt", template=v, triangles=f, seed=1, name="two")
    wav = write_wav(tmp_path / "speech.wav", tone(0.4, 180.0, envelope=None))
    wav2 = write_wav(tmp_path / "other.wav", tone(0.3, 300.0, envelope=None))
    args = export_cmd.add_arguments(argparse.ArgumentParser()).parse_args(
        [str(wav), "--png-dir", str(tmp_path / "png"), "--checkpoint", str(ck1), "--width", "48",
         "--height", "48", "--pane", f"{wav2} --checkpoint {ck2} --slot 1=0.5 --name two",
         "--pane", f"{wav} --checkpoint {ck1} --generic", "--sound", "2"])
    built = []

    def factory(path):
        built.append(path)
        return Engine.from_checkpoint(path)

    assert export.run_export(args, factory) == 0
    assert built == [ck1, ck2]                                   # one engine per checkpoint
    assert len(list((tmp_path / "png").glob("*.png"))) == 12     # the longest pane
    doc = json.loads((tmp_path / "png.run.json").read_text())
    panes = doc["extra"]["panes"]
    assert [p["checkpoint_sha256"] for p in panes] == [sha256_file(ck1), sha256_file(ck2), sha256_file(ck1)]
    assert [p["audio_sha256"] for p in panes] == [sha256_file(wav), sha256_file(wav2), sha256_file(wav)]
    assert [p["name"] for p in panes] == ["speech", "two", "speech  generic"]
    assert panes[1]["overrides"]["slot_weights"] == {"1": 0.5} and panes[2]["overrides"]["generic"]
    assert doc["extra"]["sound"] == str(wav2) and doc["checkpoint_sha256"] == sha256_file(ck1)
    # a pane of another mesh (a model of another topology) is rendered on its own faces
    v3, f3 = uv_sphere(nu=10, nv=6)
    ck3 = tiny_checkpoint(tmp_path / "ckpt", template=v3 * 0.5, triangles=f3, seed=2, name="small")
    mixed = export_cmd.add_arguments(argparse.ArgumentParser()).parse_args(
        [str(wav), "--png-dir", str(tmp_path / "mixed"), "--checkpoint", str(ck1), "--width", "48",
         "--height", "48", "--pane", f"{wav} --checkpoint {ck3}"])
    assert export.run_export(mixed, factory) == 0
    from PIL import Image

    first = np.asarray(Image.open(sorted((tmp_path / "mixed").glob("*.png"))[0]))
    assert first.shape == (48, 96, 3)
    bg = first[0, 0].astype(int)
    for half in (first[:, :48], first[:, 48:]):      # each pane draws its own face
        assert (np.abs(half.astype(int) - bg).sum(axis=2) > 30).sum() > 100
    bad = export_cmd.add_arguments(argparse.ArgumentParser()).parse_args(
        [str(wav), "--png-dir", str(tmp_path / "png2"), "--pane", str(wav2), "--sound", "3"])
    with pytest.raises(ExportError, match=r"--sound 3: give a pane from 1 to 2 \(0: no sound\)"):
        export.run_export(bad, factory)
    assert not (tmp_path / "png2").exists()
