"""Live-mode benchmark: a wav fed through the live stream source at real-time pace.

    .venv/bin/python bench/live.py [AUDIO] [--checkpoint CKPT] [--threads 1] [--lookahead 1]
                                   [--block 320] [--repeat 2] [--gui]

The same path as the studio's live mode: ``FileSource(realtime=True)`` hands out 20 ms
blocks when a microphone would (block k at t0 + (k + 1) * 20 ms), a ``LiveRun`` worker
pushes them through the ``StreamingEngine`` and timestamps every frame. Printed:

* latency, audio-in -> frame ready: the time frame g is ready minus the time the sound at
  its instant (g / 30 s) was captured: block wait + look-ahead + compute;
* with ``--gui`` (needs an X server: run under ``xvfb-run``) the studio window in live mode
  also reports when it showed each frame: audio-in -> mesh on screen;
* compute per 33 ms chunk (StreamingEngine work per frame: backbone window, style, decoder);
* the deviation from offline inference of the same audio (max and lip mean, mm).

Targets: audio-in -> mesh on screen <= 150 ms at 30 fps on 2 cores; compute per chunk well
under 33 ms. The default uses 1 torch thread in the live worker (the other core renders).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def fmt(d: dict, scale: float = 1000.0, unit: str = "ms") -> str:
    return "  ".join(f"{k} {v * scale:6.1f} {unit}" for k, v in d.items())


def run_core(engine, wav, args):
    from dataclasses import replace

    from memorytalker.media.audio_input import FileSource
    from memorytalker.studio.live import LIVE_CONFIG, LiveRun

    cfg = replace(LIVE_CONFIG, lookahead_frames=args.lookahead)
    run = LiveRun(engine, FileSource(wav, block=args.block, realtime=True), cfg, threads=args.threads)
    frames = []
    run.on_frame = frames.append
    run.start()
    run.wait(timeout=len(wav) / 16000 * 5 + 30)
    run.stop()
    return run, frames


def run_gui(args):
    """The studio window in live mode on a file-fed source; returns its LiveRun and frames."""
    import pyvista as pv
    from PySide6.QtWidgets import QApplication

    from memorytalker_studio.plotkit import configure_pyqtgraph
    from memorytalker_studio.window import MainWindow

    pv.global_theme.multi_samples = 0
    configure_pyqtgraph()
    app = QApplication.instance() or QApplication(sys.argv[:1])
    win = MainWindow()
    win.dialogs_enabled = False
    win.resize(1600, 1000)
    win.show()
    win.session.open_checkpoint(args.checkpoint)
    t_end = time.monotonic() + 120
    while win.session.engine is None and time.monotonic() < t_end:
        app.processEvents()
        time.sleep(0.005)
    from dataclasses import replace

    from memorytalker.studio.live import LIVE_CONFIG

    win.live.start_file(args.audio, threads=args.threads,
                        config=replace(LIVE_CONFIG, lookahead_frames=args.lookahead))
    run = win.live.run
    frames = []
    run_frames = win.live.mode.subscribe("frame", frames.append)
    view = win.view
    show = view.show_vertices
    render = {"wall": [], "cpu": []}

    def timed_show(v):     # the GUI thread's cost of putting a frame on screen
        t, c = time.perf_counter(), time.thread_time()
        show(v)
        render["wall"].append(time.perf_counter() - t)
        render["cpu"].append(time.thread_time() - c)

    view.show_vertices = timed_show
    while win.live.run is not None and time.monotonic() < t_end:
        app.processEvents()
        time.sleep(0.001)
    run_frames()
    win.close()
    return run, frames, render


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("audio", nargs="?", help="wav to feed (default: the bundled sample)")
    ap.add_argument("--checkpoint")
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the live worker")
    ap.add_argument("--lookahead", type=int, default=1, help="look-ahead frames")
    ap.add_argument("--block", type=int, default=320, help="samples per source block")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--gui", action="store_true", help="also run the studio window (X server)")
    args = ap.parse_args()

    from memorytalker.media.audio import load_audio
    from memorytalker.media.face import load_face_asset
    from memorytalker.model.inference import Engine
    from memorytalker.paths import sample_audio
    from memorytalker.studio.live import percentiles

    args.audio = args.audio or str(sample_audio())
    wav = load_audio(args.audio)
    engine = Engine.from_checkpoint(args.checkpoint)
    _ = engine.backbone  # load outside the timing
    print(f"audio {args.audio} ({len(wav) / 16000:.2f} s); checkpoint {engine.checkpoint_path}")
    print(f"cores {os.cpu_count()}, load average {os.getloadavg()[0]:.2f}; live worker threads {args.threads}; "
          f"block {args.block} samples ({args.block / 16:.1f} ms); look-ahead {args.lookahead} frames")
    offline = engine.infer(wav).vertices
    lips = load_face_asset().lip_indices
    for rep in range(args.repeat):
        run, frames = run_core(engine, wav, args)
        s = run.stats.summary()
        v = np.stack([f.vertices for f in frames])
        n = min(len(v), len(offline))
        d = np.linalg.norm(v[:n] - offline[:n], axis=-1) * 1000
        print(f"\nrun {rep + 1} (core): {s['frames']} frames, algorithmic latency "
              f"{run.stream.latency_s * 1000:.1f} ms (look-ahead + receptive field)")
        print(f"  audio-in -> frame ready : {fmt(s['latency_s'])}")
        print(f"  compute per 33 ms chunk : {fmt(s['compute_s'])}   "
              f"(p95 = {s['compute_s']['p95'] * 1000 / 33.3:.0%} of a frame period)")
        cpu = percentiles([f.timings["cpu"] for f in frames])
        print(f"  CPU time per chunk      : {fmt(cpu)}   (the worker thread's own CPU seconds)")
        print(f"  deviation from offline  : max {d.max():.2f} mm, lip mean {d[:, lips].mean():.3f} mm")
    if args.gui:
        run, frames, render = run_gui(args)
        s = run.stats.summary()
        print(f"\nstudio window (live mode, every panel visible): {s['frames']} frames made, "
              f"{len(run.stats.shown)} shown")
        print(f"  mesh update + render    : {fmt(percentiles(render['wall']))}  "
              f"(CPU {fmt(percentiles(render['cpu']))})")
        print(f"  audio-in -> frame ready : {fmt(s['latency_s'])}")
        print(f"  audio-in -> on screen   : {fmt(s['shown_s'])}")
        print(f"  compute per 33 ms chunk : {fmt(s['compute_s'])}")
        shown = np.asarray(run.stats.shown)
        if shown.size:
            print(f"  frames on screen within 150 ms: {(shown <= 0.150).mean():.1%}")
    print("\ntargets: audio-in -> mesh on screen <= 150 ms at 30 fps on 2 cores; compute per chunk well under 33 ms")


if __name__ == "__main__":
    main()
