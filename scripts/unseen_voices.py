"""Run a checkpoint on speech it never saw and plot lip opening against time with the phones.

    .venv/bin/python scripts/unseen_voices.py [--checkpoint CKPT] [--out docs/unseen_voices.png]

Voices: the corpus's held-out voices (flite awb, espeak en-us+m2), plus an espeak voice at
slow (110 wpm) and fast (260 wpm) speed. For each clip it prints the mean lip opening of the
prediction during speech, in silence and on bilabial closures (mid-phone frames of p/b/m).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TEXT = "Maybe the brown puppy will bring more apples home by Monday."
CASES = [
    ("flite awb (held out)", dict(engine="flite", voice="awb")),
    ("espeak en-us+m2 (held out)", dict(engine="espeak", voice="en-us+m2", pitch=45, amplitude=110)),
    ("espeak en-us+f2, slow 110 wpm", dict(engine="espeak", voice="en-us+f2", speed=110, pitch=55)),
    ("espeak en-us+m3, fast 260 wpm", dict(engine="espeak", voice="en-us+m3", speed=260)),
]
BILABIAL = {"p", "b", "m"}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint")
    ap.add_argument("--out", default="docs/unseen_voices.png")
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from memorytalker.data.speech import VoiceSpec, synthesize
    from memorytalker.media.face import load_face_asset
    from memorytalker.model.inference import Engine

    engine = Engine.from_checkpoint(args.checkpoint)
    face = load_face_asset()
    fig, axes = plt.subplots(len(CASES), 1, figsize=(11, 2.3 * len(CASES)), sharey=True)
    print("| voice | speech mm | silence mm | bilabial mm |")
    print("|---|---:|---:|---:|")
    for ax, (name, spec) in zip(axes, CASES, strict=True):
        utt = synthesize(TEXT, VoiceSpec(**spec))
        pad = np.zeros(8000, np.float32)  # 0.5 s of silence on both sides
        wav = np.concatenate([pad, utt.wav, pad])
        res = engine.infer(wav)
        gap = 1e3 * face.lip_gap(res.vertices)
        t = np.arange(res.n_frames) / res.fps
        phones = [(p, s + 0.5, e + 0.5) for p, s, e in utt.phones]
        speech = np.zeros(res.n_frames, bool)
        bil = np.zeros(res.n_frames, bool)
        for p, s, e in phones:
            if p == "sil":
                continue
            speech[(t >= s) & (t < e)] = True
            if p in BILABIAL:
                mid = (s + e) / 2
                bil[np.argmin(np.abs(t - mid))] = True
        silence = ~speech & ((t < 0.4) | (t > t[-1] - 0.4))
        print(f"| {name} | {gap[speech].mean():.2f} | {gap[silence].mean():.2f} | {gap[bil].mean():.2f} |")
        ax.plot(t, gap, color="C0", lw=1.5)
        for p, s, e in phones:
            if p == "sil":
                continue
            ax.axvspan(s, e, color="C3" if p in BILABIAL else "0.9", alpha=0.35 if p in BILABIAL else 0.5, lw=0)
            ax.text((s + e) / 2, -1.5, p, ha="center", va="top", fontsize=6)
        ax.set_title(name, fontsize=9, loc="left")
        ax.set_ylabel("lip gap (mm)")
    axes[-1].set_xlabel("time (s)   (red: bilabial p/b/m; grey: other phones)")
    fig.suptitle(f'"{TEXT}" — predicted lip opening, checkpoint {Path(engine.checkpoint_path).name}', fontsize=10)
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
