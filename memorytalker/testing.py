"""Tiny, randomly initialised but real models for tests and benchmarks (nothing downloaded).

``tiny_checkpoint(dir)`` writes a tiny random HuBERT (transformers) to ``dir/hubert`` and a
small MemoryTalker checkpoint on the bundled face asset (or a given template) to
``dir/tiny.safetensors``, so tests run the real code path end to end in a second or two.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import pickle
import signal
import time
from pathlib import Path

import numpy as np
import soundfile as sf

from memorytalker.config import BackboneConfig, ModelConfig, StyleEncoderConfig
from memorytalker.media.audio import SAMPLE_RATE
from memorytalker.media.face import load_face_asset
from memorytalker.studio.jobs import SyncRunner


def tiny_hubert_dir(path: str | Path, hidden: int = 32) -> Path:
    """Save a tiny random ``HubertModel`` (50 Hz, ``hidden``-d) to ``path``; returns it."""
    # torch and transformers (~4 s) load when a model is made: process-pool workers import
    # this module by name (worker_task), and tests import it for its small helpers
    import torch
    from transformers import HubertConfig, HubertModel

    path = Path(path)
    if (path / "config.json").exists():
        return path
    torch.manual_seed(0)
    cfg = HubertConfig(
        hidden_size=hidden, num_hidden_layers=2, num_attention_heads=2, intermediate_size=2 * hidden,
        conv_dim=(16, 16, 16, 16, 16, 16, 16), conv_stride=(5, 2, 2, 2, 2, 2, 2),
        conv_kernel=(10, 3, 3, 3, 3, 2, 2), num_conv_pos_embeddings=16, num_conv_pos_embedding_groups=2,
        vocab_size=8)
    HubertModel(cfg).save_pretrained(str(path))
    return path


def tiny_model_config(n_vertices: int, hubert_dir: str | Path, hidden: int = 32, n_slots: int = 8,
                      slot_labels: list[str] | None = None):
    return ModelConfig(
        n_vertices=n_vertices, n_slots=n_slots, channels=16, kappa=4.0, heads=2, ffn=32, dropout=0.0,
        backbone=BackboneConfig(name="hubert", path=str(hubert_dir), hidden_dim=hidden),
        style=StyleEncoderConfig(bank_size=2, bank_channels=4, channels=16, n_conv_blocks=2,
                                 n_dense_blocks=1, embedding=16),
        slot_labels=slot_labels or [f"s{i}" for i in range(n_slots)])


def tiny_checkpoint(directory: str | Path, template: np.ndarray | None = None,
                    triangles: np.ndarray | None = None, seed: int = 0,
                    output_scale: float = 0.002, n_slots: int = 8, name: str = "tiny",
                    model_options: dict | None = None) -> Path:
    """Write a tiny random checkpoint ``directory/NAME.safetensors`` whose output head is NOT
    zero (so the face moves); the tiny HuBERT goes to ``directory/hubert`` (shared).

    Args:
        template: (V, 3) neutral face; default: the bundled face asset's neutral.
        output_scale: std of the random output-head weights (metres per unit feature).
        n_slots: memory slots (checkpoints of other slot counts: overrides across models).
        model_options: other ``ModelConfig`` fields (e.g. ``{"memory_skip": True}``).
    """
    import torch  # lazy, as in tiny_hubert_dir (the model modules import torch too)

    from memorytalker.model import MemoryTalker
    from memorytalker.model.checkpoint import save_checkpoint

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    if template is None:
        asset = load_face_asset()
        template, triangles = asset.neutral, asset.triangles
    hub = tiny_hubert_dir(directory / "hubert")
    torch.manual_seed(seed)
    cfg = dataclasses.replace(tiny_model_config(len(template), hub, n_slots=n_slots), **(model_options or {}))
    model = MemoryTalker(cfg)
    with torch.no_grad():
        model.decoder.head.weight.normal_(0.0, output_scale)
    path = directory / f"{name}.safetensors"
    save_checkpoint(path, model, template, triangles, info={"stage": 0, "note": "tiny random test model"})
    return path


class FakeTime:
    """A clock for :class:`~memorytalker.studio.clock.TimerClock` that moves only when a test
    adds to ``t`` (seconds)."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


VOCASET_TINY_SPLIT = {
    "train": ("FaceTalk_170728_03272_TA", "FaceTalk_170904_00128_TA"),
    "val": ("FaceTalk_170811_03275_TA",),
    "test": ("FaceTalk_170809_00138_TA",),
}


BIWI_TINY_SPLIT = {"train": ("F2", "M3"), "val": ("F2", "M3"), "test": ("F2",)}
BIWI_TINY_SENTENCES = {"train": (1, 2, 3), "val": (33,), "test": (37, 38)}


def tiny_faceformer_corpus(root: str | Path, n_vertices: int = 24, seconds: float = 1.0,
                           seed: int = 0, kind: str = "vocaset") -> Path:
    """A tiny VOCASET- or BIWI-layout corpus (FaceFormer format) with real audio.

    Writes ``wav/``, ``vertices_npy/`` ((T, 3V) float32 at 60 fps for VOCASET, 25 fps for
    BIWI), ``templates.pkl`` and ``lips.npy`` (lip vertex indices) under ``root``. The motion
    follows the audio's loudness envelope, so a model can learn something from it. VOCASET:
    train subjects have sentences 1-3, val/test subjects sentences 21-22; BIWI (``F2_e01``
    names): train sentences 1-3, val 33, test 37-38 of the same subjects.
    """
    root = Path(root)
    (root / "wav").mkdir(parents=True, exist_ok=True)
    (root / "vertices_npy").mkdir(exist_ok=True)
    rng = np.random.default_rng(seed)
    templates = {}
    basis = rng.normal(0, 0.002, (n_vertices, 3)).astype(np.float32)
    biwi = kind == "biwi"
    src_fps = 25 if biwi else 60
    for split, subjects in (BIWI_TINY_SPLIT if biwi else VOCASET_TINY_SPLIT).items():
        sentences = BIWI_TINY_SENTENCES[split] if biwi else ((1, 2, 3) if split == "train" else (21, 22))
        for s_i, subj in enumerate(subjects):
            if subj not in templates:
                templates[subj] = rng.normal(0, 0.05, (n_vertices, 3)).astype(np.float32)
            gain = 0.5 + 0.5 * s_i
            for sent in sentences:
                sr = SAMPLE_RATE
                t = np.arange(int(seconds * sr)) / sr
                env = 0.5 * (1 + np.sin(2 * np.pi * (1.5 + 0.3 * sent) * t))
                wav = (gain * 0.3 * env * np.sin(2 * np.pi * (140 + 20 * sent) * t)).astype(np.float32)
                name = f"{subj}_e{sent:02d}" if biwi else f"{subj}_sentence{sent:02d}"
                sf.write(root / "wav" / f"{name}.wav", wav, sr)
                n_src = int(round(seconds * src_fps))
                env_src = np.interp(np.arange(n_src) / src_fps, t, env).astype(np.float32)
                verts = templates[subj][None] + gain * env_src[:, None, None] * basis[None]
                np.save(root / "vertices_npy" / f"{name}.npy", verts.reshape(n_src, -1))
    with open(root / "templates.pkl", "wb") as f:
        pickle.dump(templates, f)
    np.save(root / "lips.npy", np.arange(min(6, n_vertices)))
    return root


def tone(seconds: float, sr: int = SAMPLE_RATE, f0: float = 190.0, channels: int = 1) -> np.ndarray:
    """A voiced-like test signal: an ``f0`` Hz sine with a 3 Hz syllable envelope, peak 0.3;
    (N,) float32 at ``sr`` Hz, or (N, C) with the extra channels at half amplitude."""
    t = np.arange(int(round(seconds * sr))) / sr
    x = (0.3 * np.sin(2 * np.pi * f0 * t) * (0.6 + 0.4 * np.sin(2 * np.pi * 3 * t))).astype(np.float32)
    return x if channels == 1 else np.stack([x] + [0.5 * x] * (channels - 1), axis=1)


def write_tone(path: str | Path, seconds: float, f0: float = 190.0, sr: int = SAMPLE_RATE) -> Path:
    """Write :func:`tone` as a float WAV file at ``sr`` Hz; returns the path."""
    sf.write(str(path), tone(seconds, sr, f0), sr)
    return Path(path)


def uv_sphere(nu: int = 24, nv: int = 16, r: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """A small UV sphere for render/export tests: (V, 3) float32 metres, (F, 3) int32 triangles."""
    th = np.linspace(0.0, np.pi, nv)
    ph = np.linspace(0.0, 2 * np.pi, nu, endpoint=False)
    t, p = np.meshgrid(th, ph, indexing="ij")
    v = np.stack([r * np.sin(t) * np.cos(p), r * np.cos(t), r * np.sin(t) * np.sin(p)], -1)
    faces = []
    for i in range(nv - 1):
        for j in range(nu):
            a, b = i * nu + j, i * nu + (j + 1) % nu
            c, d = (i + 1) * nu + j, (i + 1) * nu + (j + 1) % nu
            faces += [[a, b, c], [b, d, c]]
    return v.reshape(-1, 3).astype(np.float32), np.asarray(faces, dtype=np.int32)


class ManualRunner:
    """A session runner that queues jobs; ``run(i)`` runs the i-th queued one (tests of which
    result wins when jobs finish out of order)."""

    def __init__(self) -> None:
        self.jobs: list = []

    def submit(self, fn, on_done, on_error, label=""):
        self.jobs.append((fn, on_done, on_error, label))

    def post(self, callback):
        callback()

    def run(self, index: int = 0) -> None:
        fn, on_done, on_error, _ = self.jobs.pop(index)
        SyncRunner().submit(fn, on_done, on_error)

    def run_all(self) -> None:
        while self.jobs:
            self.run()


def alsa_null_env(directory: str | Path) -> dict | None:
    """Environment for a subprocess whose ALSA default device is the null device (PortAudio
    then opens streams without a sound card; they are not paced in real time), or None when
    this machine has no ALSA configuration."""
    if not os.path.exists("/usr/share/alsa/alsa.conf"):
        return None
    conf = Path(directory) / "asound.conf"
    conf.write_text("</usr/share/alsa/alsa.conf>\npcm.!default { type null }\n")
    return dict(os.environ, ALSA_CONFIG_PATH=str(conf))


def textgrid_text(tiers: dict[str, list[tuple[float, float, str]]]) -> str:
    """A Praat TextGrid in the long text format that Montreal Forced Aligner writes: one
    IntervalTier per ``tiers`` entry (name -> [(start s, end s, label), ...], in order)."""
    xmax = max(end for intervals in tiers.values() for _, end, _ in intervals)
    lines = ['File type = "ooTextFile"', 'Object class = "TextGrid"', "", "xmin = 0",
             f"xmax = {xmax:g}", "tiers? <exists>", f"size = {len(tiers)}", "item []:"]
    for i, (name, intervals) in enumerate(tiers.items(), 1):
        lines += [f"    item [{i}]:", '        class = "IntervalTier"', f'        name = "{name}"',
                  "        xmin = 0", f"        xmax = {xmax:g}",
                  f"        intervals: size = {len(intervals)}"]
        for k, (a, b, label) in enumerate(intervals, 1):
            lines += [f"        intervals [{k}]:", f"            xmin = {a:g}",
                      f"            xmax = {b:g}", f'            text = "{label}"']
    return "\n".join(lines) + "\n"


def worker_task(item: tuple[str, float]) -> str:
    """A process-pool task for the tests of :mod:`memorytalker.utils.processes` (workers import
    it by name). ``(what, seconds)``: sleep, then ``"ok"`` returns the name of the worker
    process, ``"raise"`` raises ValueError, a signal name (``"SIGSEGV"``, ``"SIGKILL"``) makes
    the worker kill itself with that signal, ``"exit"`` leaves with status 3."""
    what, seconds = item
    time.sleep(seconds)
    if what == "raise":
        raise ValueError("bad item")
    if what == "exit":
        os._exit(3)
    if what.startswith("SIG"):
        if what == "SIGSEGV":
            signal.signal(signal.SIGSEGV, signal.SIG_DFL)    # no faulthandler report
        os.kill(os.getpid(), getattr(signal, what))
        time.sleep(60)
    return multiprocessing.current_process().name
