"""Time the whisper-tiny backbone (both input-length modes) on synthetic audio.

    python bench/backbone.py [--threads 2] [--seconds 1 10 60 600] [--repeat 3]

Prints, per clip length and mode, the best wall time of ``hidden_states`` and the real-time
factor (time / audio duration). Not a test.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seconds", type=float, nargs="+", default=[1, 10, 60, 600])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--modes", nargs="+", default=["trimmed", "padded"], choices=["trimmed", "padded"])
    args = ap.parse_args()

    import torch

    from memorytalker.backbones.whisper import WhisperTinyBackbone

    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    print(f"torch {torch.__version__}, {args.threads} thread(s)")
    for mode in args.modes:
        t0 = time.perf_counter()
        bb = WhisperTinyBackbone(pad_to_window=(mode == "padded"))
        print(f"[{mode}] load {time.perf_counter() - t0:.2f} s, {bb.num_parameters():,} params")
        bb.hidden_states(np.zeros(16000, np.float32))  # warm-up
        for sec in args.seconds:
            n = int(sec * 16000)
            t = np.arange(n) / 16000
            wav = (0.3 * np.sin(2 * np.pi * 150 * t) * (0.5 + 0.5 * np.sin(2 * np.pi * 4 * t))
                   + 0.02 * rng.standard_normal(n)).astype(np.float32)
            best = float("inf")
            reps = args.repeat if sec <= 60 else 1
            for _ in range(reps):
                t1 = time.perf_counter()
                h = bb.hidden_states(wav)
                best = min(best, time.perf_counter() - t1)
            print(f"[{mode}] {sec:7.1f} s -> {tuple(h.shape)}  {best:7.3f} s  RTF {best / sec:.4f}")


if __name__ == "__main__":
    main()
