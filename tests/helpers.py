"""Plain helpers shared by the test modules: ``from tests.helpers import tone, write_tone, ...``.

The fixtures live in ``tests/conftest.py`` (and the studio's in ``tests/gui/conftest.py``, its
window helpers in ``tests/gui/helpers.py``); helpers that the benchmarks use too (tiny
checkpoints and corpora, ``FakeTime``, ``ManualRunner``, ``uv_sphere``) are in
``memorytalker.testing``. Here:

- paths: ``ROOT`` (the checkout), ``RELEASE_TINY`` (``tests/data/release_tiny``: a tiny model
  of the authors' release code and the tensors it computed);
- test audio: :func:`tone` ((N,) float32 samples) and :func:`write_tone` (the same as a WAV),
  :func:`write_noise` (white noise as a 16-bit WAV);
- a synthetic-corpus folder: :func:`make_synthetic` on the bundled head (:func:`face_asset_or_skip`);
- :func:`approx` (``pytest.approx`` with tight tolerances), :func:`load_script` (a module of
  ``scripts/``), :func:`child_pids` (a process's children, from ``/proc``),
  :func:`release_template_obj` (the release template as an OBJ with faces).
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import pickle
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
RELEASE_TINY = ROOT / "tests" / "data" / "release_tiny"

SR = 16000   # the model's sample rate (memorytalker.media.audio.SAMPLE_RATE), Hz


def tone(seconds: float, f0: float = 180.0, *, sr: int = SR, amp: float = 0.3,
         envelope: tuple[float, float] | None = (0.5, 0.5), env_hz: float = 3.0, harmonics: int = 1,
         noise: float = 0.0, seed: int = 0, channels: int = 1) -> np.ndarray:
    """A voiced-like test signal, ``int(seconds * sr)`` samples at ``sr`` Hz: (N,) float32, or
    (N, channels) with the same signal in every channel.

    ``amp`` times the first ``harmonics`` harmonics of ``f0`` Hz (the h-th at amplitude 1/h),
    times the syllable envelope ``envelope[0] + envelope[1] * sin(2 pi env_hz t)`` (None: none),
    plus ``noise`` times white Gaussian noise from ``numpy.random.default_rng(seed)``.
    """
    t = np.arange(int(seconds * sr)) / sr
    wav = np.sin(2 * np.pi * f0 * t)
    for h in range(2, harmonics + 1):
        wav = wav + np.sin(2 * np.pi * f0 * h * t) / h
    wav = amp * wav
    if envelope is not None:
        wav = wav * (envelope[0] + envelope[1] * np.sin(2 * np.pi * env_hz * t))
    if noise:
        wav = wav + noise * np.random.default_rng(seed).standard_normal(t.size)
    out = wav.astype(np.float32)
    return out if channels == 1 else np.stack([out] * channels, axis=1)


def write_tone(path: str | os.PathLike[str], seconds: float, f0: float = 180.0, *, sr: int = SR,
               subtype: str | None = None, **kw) -> Path:
    """Write :func:`tone` (``kw``: its other arguments) as a WAV file at ``sr`` Hz (``subtype``:
    soundfile's; None: its WAV default, 16-bit PCM); returns the path."""
    import soundfile as sf

    sf.write(str(path), tone(seconds, f0, sr=sr, **kw), sr, subtype=subtype)
    return Path(path)


def write_noise(path: Path, seconds: float, seed: int = 0) -> None:
    """``max(1, round(seconds * SR))`` samples of white noise (standard deviation 0.1, from
    ``numpy.random.default_rng(seed)``) as a 16-bit WAV file at ``SR`` Hz."""
    import soundfile as sf

    n = max(1, int(round(seconds * SR)))
    rng = np.random.default_rng(seed)
    sf.write(str(path), (0.1 * rng.standard_normal(n)).astype(np.float32), SR, subtype="PCM_16")


def face_asset_or_skip():
    """The bundled head asset and its path (``assets/face/head.npz``); the test is skipped where
    it is not built."""
    face = pytest.importorskip("memorytalker.media.face")
    from memorytalker.paths import default_face_asset

    if not default_face_asset().is_file():
        pytest.skip("assets/face/head.npz not built")
    return face.load_face_asset(), default_face_asset()


def make_synthetic(root: Path, asset, asset_path: Path, frames: int = 9) -> dict:
    """A synthetic-corpus folder (``memorytalker data synth``'s layout) at ``root``: three speakers
    (S01, S02 train, S03 val), ``frames`` frames of random ARKit weights (frames, 52) and a noise
    WAV per utterance, ``metadata.json`` (with phone timings) and ``templates.pkl`` (per-speaker
    templates (V, 3) around ``asset.neutral``). Returns {"weights", "templates", "meta"}."""
    rng = np.random.default_rng(3)
    for d in ("wav", "arkit"):
        (root / d).mkdir(parents=True, exist_ok=True)
    sha = getattr(asset, "sha256", None) or hashlib.sha256(asset_path.read_bytes()).hexdigest()
    speakers = {
        "S01": {"split": "train", "style": {"amplitude": 1.2, "lead": 0.01}},
        "S02": {"split": "train", "style": {"amplitude": 0.8, "lead": -0.01}},
        "S03": {"split": "val", "style": {"amplitude": 1.0, "lead": 0.0}},
    }
    utts, weights, templates = [], {}, {}
    for spk in speakers:
        templates[spk] = (np.asarray(asset.neutral)
                          + 0.001 * rng.standard_normal(asset.neutral.shape)).astype(np.float32)
        for n in ((1, 2) if speakers[spk]["split"] == "train" else (21,)):
            uid = f"{spk}_sentence{n:02d}"
            w = rng.uniform(0, 1, (frames, len(asset.blendshape_names))).astype(np.float32)
            np.save(root / "arkit" / f"{uid}.npy", w)
            write_noise(root / "wav" / f"{uid}.wav", frames / 30)
            weights[uid] = w
            utts.append({"id": uid, "speaker": spk, "sentence": n, "text": "a test",
                         "n_frames": frames, "n_samples": round(frames / 30 * SR),
                         "phones": [["sil", 0.0, 0.05], ["m", 0.05, 0.15], ["aa", 0.15, 0.3]]})
    meta = {"format": "memorytalker-synth", "version": 1, "fps": 30, "sample_rate": SR,
            "seed": 0, "face_asset_sha256": sha, "blendshape_names": list(asset.blendshape_names),
            "speakers": speakers, "utterances": utts}
    (root / "metadata.json").write_text(json.dumps(meta))
    with (root / "templates.pkl").open("wb") as f:
        pickle.dump(templates, f)
    return {"weights": weights, "templates": templates, "meta": meta}


def approx(x, rel: float = 1e-9, abs: float = 1e-12):
    """``pytest.approx`` with the tight tolerances of hand-computed float64 figures."""
    return pytest.approx(x, rel=rel, abs=abs)


def load_script(name: str) -> ModuleType:
    """Import ``scripts/<name>.py`` (the scripts are no package) and return the module."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def child_pids(pid: int) -> list[int]:
    """The pids whose parent is ``pid`` (read from ``/proc/*/stat``; Linux only)."""
    kids = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(d))
    return kids


def release_template_obj(directory: Path) -> Path:
    """The release template (``RELEASE_TINY/template.npy``) as ``directory/head.obj`` with faces
    (its convex hull), as a researcher would give the FLAME head."""
    from scipy.spatial import ConvexHull

    v = np.load(RELEASE_TINY / "template.npy")
    path = directory / "head.obj"
    path.write_text("".join(f"v {x:.7f} {y:.7f} {z:.7f}\n" for x, y, z in v) +
                    "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in ConvexHull(v).simplices))
    return path
