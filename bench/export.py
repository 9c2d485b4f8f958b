"""Benchmark: 10 s of the real head (300 frames at 30 fps) with audio -> mp4 at 720x640.

Prints the total seconds, frames/s, the real-time ratio (export seconds / clip seconds;
< 1 is faster than real time) and the split between render (VTK render + pixel read),
encode (time the renderer waited on the ffmpeg pipe, plus the final flush), mux (audio pass)
and the CPU seconds ffmpeg used (it encodes in parallel with the rendering).

    VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow python bench/export.py [--seconds 10]
        [--width 720 --height 640] [--internals] [--compare] [--out /tmp/bench.mp4]
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np


def animation(asset, n_frames: int, fps: float, seed: int = 0) -> np.ndarray:
    """(T, V, 3) talking-like animation: smooth random jaw/mouth blendshape curves."""
    rng = np.random.default_rng(seed)
    names = list(asset.blendshape_names)
    w = np.zeros((n_frames, len(names)), dtype=np.float32)
    t = np.arange(n_frames) / fps
    for name, amp, hz in (("jawOpen", 0.5, 4.0), ("mouthFunnel", 0.3, 1.7),
                          ("mouthSmileLeft", 0.3, 0.5), ("mouthSmileRight", 0.3, 0.5),
                          ("mouthPucker", 0.3, 2.3), ("eyeBlinkLeft", 1.0, 0.3),
                          ("eyeBlinkRight", 1.0, 0.3), ("browInnerUp", 0.4, 0.7)):
        if name in names:
            phase = rng.uniform(0, 2 * np.pi)
            w[:, names.index(name)] = amp * np.clip(np.sin(2 * np.pi * hz * t + phase), 0, 1)
    return asset.blend(w)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--width", type=int, default=720)
    ap.add_argument("--height", type=int, default=640)
    ap.add_argument("--internals", action="store_true", help="add the internals strip")
    ap.add_argument("--compare", action="store_true", help="two panes side by side")
    ap.add_argument("--preset", default="veryfast", help="x264 preset")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)

    from memorytalker.media import render, video
    from memorytalker.media.face import load_face_asset

    asset = load_face_asset()
    n = int(round(args.seconds * args.fps))
    verts = animation(asset, n, args.fps)
    sr = 16000
    ts = np.arange(int(round(args.seconds * sr))) / sr
    audio = (0.2 * np.sin(2 * np.pi * 150 * ts) * (0.5 + 0.5 * np.sin(2 * np.pi * 3 * ts))
             ).astype(np.float32)
    rng = np.random.default_rng(1)
    n_slots = 32
    ka = rng.dirichlet(np.full(n_slots, 0.3), size=n).astype(np.float32)
    res = SimpleNamespace(vertices=verts, template=asset.neutral, fps=args.fps,
                          key_address=ka, style_weights=rng.uniform(0.3, 1.4, n_slots),
                          predicted_style_weights=rng.uniform(0.3, 1.4, n_slots))
    results = [res, res] if args.compare else [res]

    t0 = time.perf_counter()
    render.ensure_offscreen_rendering()
    probe_s = time.perf_counter() - t0
    out = args.out or Path(tempfile.mkdtemp(prefix="mt-bench-")) / "bench.mp4"
    tim: dict = {}
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    self0 = resource.getrusage(resource.RUSAGE_SELF)
    video.export_video(results, out, asset.triangles, audio=audio, width=args.width,
                        height=args.height, internals_strip=args.internals, timings=tim,
                        preset=args.preset)
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    self1 = resource.getrusage(resource.RUSAGE_SELF)
    own_cpu = (self1.ru_utime - self0.ru_utime) + (self1.ru_stime - self0.ru_stime)
    ff_cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    total = tim["total"]
    other = total - tim["setup"] - tim["render"] - tim["strip"] - tim["encode"] - tim["mux"]
    print(f"clip: {n} frames ({args.seconds:g} s at {args.fps:g} fps), {verts.shape[1]} "
          f"vertices, {len(results)} pane(s) {args.width}x{args.height}"
          f"{' + internals strip' if args.internals else ''}, x264 {args.preset}")
    print(f"offscreen probe (once per process): {probe_s:.2f} s")
    print(f"total export: {total:.2f} s  |  {n / total:.1f} frames/s  |  real-time ratio "
          f"{total / args.seconds:.2f} (<1 = faster than real time)")
    print(f"  setup (plotter + scene):    {tim['setup']:.2f} s (incl. pyvista's first import)")
    print(f"  render (VTK render + read): {tim['render']:.2f} s ({n / tim['render']:.1f} fps)")
    if args.internals:
        print(f"  internals strip:           {tim['strip']:.2f} s")
    print(f"  encode (waiting on ffmpeg): {tim['encode']:.2f} s; ffmpeg CPU in all "
          f"{ff_cpu:.2f} s (in parallel)")
    print(f"  mux audio (copy + AAC):     {tim['mux']:.2f} s")
    print(f"  other (checks, ffmpeg start/first frames, cleanup): {other:.2f} s")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"CPU seconds: this process (incl. llvmpipe threads) {own_cpu:.2f} + ffmpeg "
          f"{ff_cpu:.2f} = {own_cpu + ff_cpu:.2f} on {os.cpu_count()} cores; load average "
          f"{load:.1f} (other work on the machine slows the wall clock)")
    print(f"output: {out} ({out.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
