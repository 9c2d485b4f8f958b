"""Inference benchmark: backbone / model / override times, real-time factor, peak RSS.

    .venv/bin/python bench/inference.py [--checkpoint CKPT] [--lengths 1 10 60 600] [--threads 2]

Uses the bundled default checkpoint (whisper-tiny backbone) when present, else a randomly
initialised model of the default architecture on the bundled face (same cost). Audio is
speech-like noise (amplitude-modulated harmonics). Each length runs three passes after a
warm-up; the median is printed. Peak RSS is read from the kernel (VmHWM) after each length,
so it is monotone over the run. Targets: RTF <= 0.03 for 10 s, 60 s and 10 min clips;
override re-run <= 50 ms for 10 s.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def speechlike(seconds: float, seed: int = 0) -> np.ndarray:
    sr = 16000
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * sr)) / sr
    f0 = 120 + 30 * np.sin(2 * np.pi * 0.7 * t)
    phase = 2 * np.pi * np.cumsum(f0) / sr
    voiced = sum(np.sin(k * phase) / k for k in range(1, 12))
    env = np.clip(np.sin(2 * np.pi * 2.5 * t), 0, None) ** 0.5
    return (0.2 * env * voiced + 0.005 * rng.standard_normal(t.size)).astype(np.float32)


def peak_rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def make_engine(checkpoint: str | None):
    from memorytalker.model.inference import Engine
    from memorytalker.paths import default_checkpoint

    path = checkpoint or (default_checkpoint() if default_checkpoint().exists() else None)
    if path:
        return Engine.from_checkpoint(path), str(path)
    import tempfile

    from memorytalker.model.checkpoint import save_checkpoint
    from memorytalker.config import model_config_from_dict
    from memorytalker.config import load_json
    from memorytalker.data.phones import PHONES
    from memorytalker.media.face import load_face_asset
    from memorytalker.model import MemoryTalker

    asset = load_face_asset()
    mcfg = load_json(Path(__file__).resolve().parents[1] / "configs" / "default.json")["model"]
    cfg = model_config_from_dict({**mcfg, "n_vertices": asset.n_vertices, "n_slots": len(PHONES),
                                  "slot_labels": list(PHONES)})
    tmp = Path(tempfile.mkdtemp()) / "random.safetensors"
    save_checkpoint(tmp, MemoryTalker(cfg), asset.neutral, asset.triangles, {"stage": 0})
    return Engine.from_checkpoint(tmp), "random init (default architecture)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint")
    ap.add_argument("--lengths", type=float, nargs="+", default=[1, 10, 60, 600])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    import torch

    from memorytalker.model.inference import Overrides

    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    engine, source = make_engine(args.checkpoint)
    bb = engine.backbone
    print(f"checkpoint: {source}")
    print(f"backbone: {bb.name}  params {bb.num_parameters():,}  (load {time.perf_counter() - t0:.2f} s)")
    counts = engine.model.parameter_counts()
    print("model params: " + ", ".join(f"{k} {v:,}" for k, v in counts.items()) +
          f"  (total {sum(counts.values()):,})")
    print(f"threads: {torch.get_num_threads()}")
    engine.infer(speechlike(2.0))  # warm-up
    print()
    print("| audio | backbone s | content+style s | decode s | total s | RTF | override s | peak RSS MB |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for seconds in args.lengths:
        wav = speechlike(seconds)
        reps = args.repeats if seconds <= 60 else 1
        bbs, cs, ds, tots, ovs = [], [], [], [], []
        for r in range(reps):
            t = time.perf_counter()
            clip = engine.encode(wav)
            res = engine.decode(clip)
            tots.append(time.perf_counter() - t)
            bbs.append(clip.timings["backbone"])
            cs.append(clip.timings["content"] + clip.timings["style"])
            ds.append(res.timings["decode"])
            t = time.perf_counter()
            engine.decode(clip, Overrides(style_scale=1.7 + r))
            ovs.append(time.perf_counter() - t)
            del res
        med = statistics.median
        print(f"| {seconds:g} s | {med(bbs):.3f} | {med(cs):.3f} | {med(ds):.3f} | {med(tots):.3f} | "
              f"{med(tots) / seconds:.4f} | {med(ovs):.3f} | {peak_rss_mb():.0f} |", flush=True)
    print("\ntargets: RTF <= 0.03 (10 s, 60 s, 10 min); override <= 0.050 s for 10 s")


if __name__ == "__main__":
    main()
