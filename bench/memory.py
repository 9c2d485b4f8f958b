"""Peak memory of the commands on a long clip (issues 12 and 23: <= 1.5 GB RSS for 10 minutes).

Writes a speech-like clip, runs ``memorytalker infer`` (float32 vertices and ``--float16``
offsets) and every kind of ``memorytalker export`` (mp4 with sound, small panes so rendering
stays quick; .glb + Live Link Face .csv; Audio2Face .a2f.json; the PCA-basis .glb; FaceFormer
.npy + internals .npz; with ``--meshes`` per-frame PLY) as child processes and prints each
one's peak RSS (the kernel's ru_maxrss), wall time and output size, and the largest difference
between the float16 and float32 vertices in mm. ``--rate 48000 --channels 2``: the clip as a
48 kHz stereo recording (the exports then carry that sound). Prints figures; not a test. The
studio's peak with a 10-minute clip: ``bench/gui.py --cases long``.

    .venv/bin/python bench/memory.py [--seconds 600] [--checkpoint CKPT] [--jobs infer glb ...]
                                     [--rate 48000 --channels 2] [--meshes]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from gui import _speech_like  # the same synthetic speech as the studio bench

TARGET_MB = 1536

#: name -> (title, subcommand, output option, output, more arguments (``{tmp}``: the folder))
JOBS = {
    "infer": ("infer (float32 vertices)", "infer", "-o", "f32.npz", []),
    "infer16": ("infer --float16 (offsets)", "infer", "-o", "f16.npz", ["--float16"]),
    "mp4": ("export mp4 160x144 + audio", "export", "-o", "clip.mp4", ["--width", "160", "--height", "144"]),
    "glb": ("export .glb + ARKit .csv", "export", "-o", "clip.glb", ["--arkit", "{tmp}/clip.csv"]),
    "a2f": ("export Audio2Face .a2f.json", "export", "--arkit", "clip.a2f.json", []),
    "pca": ("export .glb, PCA basis", "export", "-o", "pca.glb", ["--glb-basis", "pca"]),
    "npy": ("export .npy + .npz", "export", "-o", "clip.npy", ["--npz", "{tmp}/clip_internals.npz"]),
    "ply": ("export PLY frames", "export", "--ply-dir", "ply", []),
}
DEFAULT_JOBS = ["infer", "infer16", "mp4", "glb", "a2f", "pca", "npy"]


def run(cmd: list[str]) -> tuple[int, float, float]:
    """(exit status, peak RSS MB, wall seconds) of one child process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, usage.ru_maxrss / 1024, time.perf_counter() - t0


def _size_mb(path: Path) -> float:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.iterdir()) / 1e6
    return path.stat().st_size / 1e6 if path.exists() else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--checkpoint", type=Path)
    ap.add_argument("--jobs", nargs="+", default=None, choices=sorted(JOBS))
    ap.add_argument("--meshes", action="store_true", help="also the per-frame PLY export (~3 GB of files)")
    ap.add_argument("--skip-export", action="store_true", help="only the two infer runs")
    ap.add_argument("--rate", type=int, default=16000, help="the clip's sample rate (Hz)")
    ap.add_argument("--channels", type=int, default=1, help="the clip's channels")
    args = ap.parse_args(argv)
    import soundfile as sf

    jobs = args.jobs or (DEFAULT_JOBS[:2] if args.skip_export else DEFAULT_JOBS + (["ply"] if args.meshes else []))
    tmp = Path(tempfile.mkdtemp(prefix="mt-mem-"))
    try:
        wav = tmp / "long.wav"
        mono = _speech_like(args.seconds)
        if args.rate != 16000:
            from scipy.signal import resample_poly

            mono = resample_poly(mono, args.rate, 16000).astype(np.float32)
        sf.write(str(wav), np.repeat(mono[:, None], args.channels, axis=1) if args.channels > 1 else mono,
                 args.rate)
        del mono
        exe = [sys.executable, "-m", "memorytalker.cli"]
        ck = ["--checkpoint", str(args.checkpoint)] if args.checkpoint else []
        print(f"clip: {args.seconds:g} s at {args.rate} Hz x {args.channels} ({wav.stat().st_size / 1e6:.0f} MB "
              f"wav); target peak RSS <= {TARGET_MB} MB; {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
        print("| command | exit | peak RSS MB | wall s | output MB |")
        print("|---|---:|---:|---:|---:|")
        for name in jobs:
            title, sub, flag, out, extra = JOBS[name]
            out_path = tmp / out
            extra = [e.replace("{tmp}", str(tmp)) for e in extra]
            rc, peak, wall = run(exe + [sub, str(wav), flag, str(out_path)] + ck + extra)
            more = sum(_size_mb(Path(e)) for e in extra if e.startswith(str(tmp)))
            over = "" if peak <= TARGET_MB else "  (over the target)"
            shown = " ".join([flag, out] + [a.replace(str(tmp) + "/", "") for a in extra])
            print(f"| {title} (`{sub} {shown}`) | {rc} | "
                  f"{peak:.0f}{over} | {wall:.1f} | {_size_mb(out_path) + more:.1f} |", flush=True)
            if name == "ply":
                shutil.rmtree(out_path, ignore_errors=True)     # ~3 GB
        if {"infer", "infer16"} <= set(jobs):
            a = np.load(tmp / "f32.npz")
            h = np.load(tmp / "f16.npz")
            err = 0.0
            largest = 0.0
            v32, off = a["vertices"], h["offsets"]     # each NpzFile member is read once
            tpl16, tpl32 = h["template"][None], a["template"][None]
            for s in range(0, v32.shape[0], 600):   # frame blocks: the comparison itself stays small
                ref = v32[s:s + 600]
                back = tpl16 + off[s:s + 600].astype(np.float32)
                err = max(err, float(np.abs(back - ref).max()))
                largest = max(largest, float(np.abs(ref - tpl32).max()))
            print(f"float16 offsets: max |error| {err * 1000:.4f} mm over {v32.shape[0]} frames "
                  f"(largest offset {largest * 1000:.2f} mm)")
            a.close()
            h.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)      # the clip and the outputs (~1-3 GB)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
