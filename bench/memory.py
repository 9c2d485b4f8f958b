"""Peak memory of the commands on a long clip (issue 12: <= 1.5 GB RSS for 10 minutes).

Writes a speech-like clip, runs ``memorytalker infer`` (float32 vertices and ``--float16``
offsets) and ``memorytalker export`` (mp4 with sound, small panes so rendering stays quick)
as child processes and prints each one's peak RSS (the kernel's ru_maxrss), wall time and
output size, and the largest difference between the float16 and float32 vertices in mm.
Prints figures; not a test. The studio's peak with a 10-minute clip: ``bench/gui.py
--cases long``.

    .venv/bin/python bench/memory.py [--seconds 600] [--checkpoint CKPT] [--skip-export]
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

from gui import _speech_like  # noqa: E402  (the same synthetic speech as the studio bench)

TARGET_MB = 1536


def run(cmd: list[str]) -> tuple[int, float, float]:
    """(exit status, peak RSS MB, wall seconds) of one child process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, usage.ru_maxrss / 1024, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--checkpoint", type=Path)
    ap.add_argument("--skip-export", action="store_true")
    args = ap.parse_args(argv)
    import soundfile as sf

    tmp = Path(tempfile.mkdtemp(prefix="mt-mem-"))
    wav = tmp / "long.wav"
    sf.write(str(wav), _speech_like(args.seconds), 16000)
    exe = [sys.executable, "-m", "memorytalker.cli"]
    ck = ["--checkpoint", str(args.checkpoint)] if args.checkpoint else []
    print(f"clip: {args.seconds:g} s ({wav.stat().st_size / 1e6:.0f} MB wav); target peak RSS "
          f"<= {TARGET_MB} MB; {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print("| command | exit | peak RSS MB | wall s | output MB |")
    print("|---|---:|---:|---:|---:|")
    outs = {}
    jobs = [("infer (float32 vertices)", "infer", tmp / "f32.npz", []),
            ("infer --float16 (offsets)", "infer", tmp / "f16.npz", ["--float16"])]
    if not args.skip_export:
        jobs.append(("export mp4 160x144 + audio", "export", tmp / "clip.mp4",
                     ["--width", "160", "--height", "144"]))
    for title, sub, out, extra in jobs:
        rc, peak, wall = run(exe + [sub, str(wav), "-o", str(out)] + ck + extra)
        size = out.stat().st_size / 1e6 if out.exists() else float("nan")
        outs[title] = out
        flag = "" if peak <= TARGET_MB else "  (over the target)"
        print(f"| `{sub} {' '.join(extra)}` | {rc} | {peak:.0f}{flag} | {wall:.1f} | {size:.1f} |",
              flush=True)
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
    shutil.rmtree(tmp, ignore_errors=True)      # the clip and the outputs (~1 GB)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
