"""Studio benchmark: launch-to-first-frame, playback fps with every panel visible, and the
latency from a style-slider move to the updated mesh (10 s clip). Prints figures; not a test.

Run under an X server (software GL is fine):

    xvfb-run -s "-screen 0 1920x1080x24" .venv/bin/python bench/gui.py [--checkpoint CKPT]

Without ``--checkpoint`` it uses the bundled default checkpoint, or a tiny random model
(memorytalker.testing.tiny_checkpoint) when that is missing.
"""

from __future__ import annotations

import time

T_START = time.perf_counter()

import argparse  # noqa: E402
import os  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

os.environ.setdefault("QT_QPA_PLATFORM", "xcb")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _speech_like(seconds: float, sr: int = 16000):
    """(N,) float32 syllable-rate modulated harmonic signal (no TTS needed)."""
    import numpy as np

    rng = np.random.default_rng(0)
    t = np.arange(int(seconds * sr)) / sr
    f0 = 130 + 20 * np.sin(2 * np.pi * 0.7 * t)
    phase = 2 * np.pi * np.cumsum(f0) / sr
    voiced = sum(np.sin(k * phase) / k for k in range(1, 8))
    env = np.clip(np.sin(2 * np.pi * 4.0 * t + rng.uniform(0, 6)), 0, None) ** 2
    return (0.3 * voiced * env).astype(np.float32)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path)
    p.add_argument("--audio", type=Path, help="clip for launch + playback (default: sample or synthetic 4 s)")
    p.add_argument("--seconds", type=float, default=5.0, help="playback measurement length")
    p.add_argument("--size", default="1600x1000")
    p.add_argument("--trials", type=int, default=8, help="style-slider moves")
    p.add_argument("--only-3d", action="store_true", help="hide every panel (3D view + transport only)")
    args = p.parse_args(argv)

    import numpy as np
    import pyvista as pv
    import soundfile as sf
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from memorytalker.paths import default_checkpoint, sample_audio
    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.session import Session

    from app.runner import QtRunner
    from app.window import MainWindow

    tmp = Path(tempfile.mkdtemp(prefix="studio-bench-"))
    ckpt = args.checkpoint or default_checkpoint()
    if not Path(ckpt).exists():
        from memorytalker.testing import tiny_checkpoint

        ckpt = tiny_checkpoint(tmp / "tiny", output_scale=0.0002)  # a plausible, smooth face
        print(f"(no bundled checkpoint: using a tiny random model {ckpt})")
    audio = args.audio or sample_audio()
    if not Path(audio).exists():
        audio = tmp / "clip.wav"
        sf.write(str(audio), _speech_like(4.0), 16000)
    ten = tmp / "ten_seconds.wav"
    sf.write(str(ten), _speech_like(10.0), 16000)

    pv.global_theme.multi_samples = 0
    app = QApplication.instance() or QApplication([])
    runner = QtRunner()
    session = Session(runner, TimerClock())
    win = MainWindow(session, settings=QSettings(str(tmp / "bench.ini"), QSettings.Format.IniFormat))
    win.dialogs_enabled = False          # errors are printed, never a blocking dialog
    w, h = (int(x) for x in args.size.split("x"))
    win.resize(w, h)
    win.show()
    for d in win.docks.values():
        d.setVisible(not args.only_3d)
    win.docks["retrieved"].raise_()
    session.open_checkpoint(ckpt)
    session.open_audio(audio)

    def spin(cond, timeout=300.0):
        t0 = time.perf_counter()
        while not cond():
            app.processEvents()
            if win.errors:
                raise SystemExit(f"benchmark failed: {win.errors[-1]}")
            if time.perf_counter() - t0 > timeout:
                raise TimeoutError("benchmark step timed out")
            time.sleep(0.0005)

    spin(lambda: session.result is not None and win.view.frames_rendered > 0)
    app.processEvents()
    t_first = time.perf_counter() - T_START
    spin(lambda: runner.idle)
    e = session.engine
    print(f"device: software GL under {os.environ.get('DISPLAY', '?')}, window {w}x{h}, "
          f"3D view {win.view.plotter.width()}x{win.view.plotter.height()} px")
    print(f"model: {Path(ckpt).name} ({e.config.backbone.name}, {e.config.n_slots} slots, "
          f"{e.config.n_vertices} vertices); clip {session.n_frames} frames")
    print(f"launch -> first frame: {t_first:.2f} s (imports, checkpoint, backbone, encode, decode)")
    for _ in range(30):
        app.processEvents()

    # 1. real-time playback (frames advance by the clock at the clip's 30 fps)
    session.set_loop(True)
    session.seek(0)
    r0 = win.view.frames_rendered
    session.play()
    t0 = time.perf_counter()
    spin(lambda: time.perf_counter() - t0 >= args.seconds)
    session.pause()
    dt = time.perf_counter() - t0
    rt_fps = (win.view.frames_rendered - r0) / dt
    what = "3D view only" if args.only_3d else "every panel visible"
    print(f"playback, real time, {what}: {rt_fps:.1f} fps rendered "
          f"(clip is {session.fps:.0f} fps)")

    # 2. every frame as fast as possible (headroom): seek frame by frame
    n = min(session.n_frames, 90)
    t0 = time.perf_counter()
    for f in range(n):
        session.seek(f)
        app.processEvents()
    ef = n / (time.perf_counter() - t0)
    print(f"every-frame stepping throughput: {ef:.1f} fps (3D render + panels + repaint)")
    per = []
    for f in range(20):
        t1 = time.perf_counter()
        session.seek((f * 7) % session.n_frames)
        per.append(time.perf_counter() - t1)
    print(f"  per-frame session+panel update (without Qt repaint): {statistics.median(per) * 1000:.1f} ms "
          f"(3D render alone {win.view.last_render_s * 1000:.1f} ms)")

    # 3. style slider -> updated mesh, on a 10 s clip
    session.open_audio(ten)
    spin(lambda: session.result is not None and session.audio_path == ten and runner.idle)
    print(f"10 s clip: {session.n_frames} frames")
    lat = []
    for i in range(args.trials):
        scale = 0.5 + 0.25 * (i % 6)
        if session.result.style_scale == scale:
            scale += 0.125
        before = win.view.frames_rendered
        t0 = time.perf_counter()
        win.style_panel.set_slider_scale(scale)
        target = win.style_panel.slider_scale()
        spin(lambda: session.result.overrides.style_scale == target and not session.decode_pending
             and win.view.frames_rendered > before)
        lat.append(time.perf_counter() - t0)
    dec = session.timings.get("decode", float("nan"))
    print(f"style slider -> updated mesh (10 s clip): median {statistics.median(lat) * 1000:.0f} ms, "
          f"max {max(lat) * 1000:.0f} ms over {len(lat)} moves (Engine.decode {dec * 1000:.0f} ms)")
    # while playing: does the playhead keep moving during a re-decode?
    session.play()
    f0 = session.frame
    win.style_panel.set_slider_scale(2.0)
    spin(lambda: not session.decode_pending)
    t0 = time.perf_counter()
    spin(lambda: time.perf_counter() - t0 > 0.3)
    session.pause()
    print(f"playhead moved {session.frame - f0} frames across a re-decode while playing")
    win.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
