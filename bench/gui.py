"""Studio benchmark: launch-to-first-frame, playback and every-frame stepping with every panel
visible, the 4-pane comparison window, and a 10-minute clip (first frame, scrub and
style-slider latency at the playhead, peak memory). Prints figures; not a test.

Run under an X server (software GL is fine):

    xvfb-run -a -s "-screen 0 1920x1080x24" .venv/bin/python bench/gui.py [--checkpoint CKPT]
        [--cases main,compare,long] [--long-seconds 600] [--screenshots DIR]

Without ``--checkpoint`` it uses the bundled default checkpoint, or a tiny random model
(memorytalker.testing.tiny_checkpoint) when that is missing. Targets (issue 11): every-frame
stepping >= 60 fps with every panel visible; the 4-pane compare window >= 30 fps in real time;
on a 10-minute clip: first frame <= 5 s, slider -> updated mesh at the playhead <= 100 ms;
peak RSS <= 1.5 GB (issue 12). Besides wall-clock figures it prints the CPU milliseconds per
frame (this process, llvmpipe's threads included, plus the X server's), which say what an idle
machine would reach when other work shares the cores.
"""

from __future__ import annotations

import time

T_START = time.perf_counter()

import argparse  # noqa: E402
import glob  # noqa: E402
import os  # noqa: E402
import shutil  # noqa: E402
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
    t = np.arange(int(seconds * sr), dtype=np.float32) / sr
    f0 = 130 + 20 * np.sin(2 * np.pi * 0.7 * t)
    phase = (2 * np.pi * np.cumsum(f0, dtype=np.float64) / sr).astype(np.float32)
    voiced = sum(np.sin(k * phase) / k for k in range(1, 8))
    env = np.clip(np.sin(2 * np.pi * 4.0 * t + rng.uniform(0, 6)), 0, None) ** 2
    return (0.3 * voiced * env).astype(np.float32)


def _peak_rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _xserver_cpu_s() -> float:
    """CPU seconds the X server of $DISPLAY has used (Xvfb), NaN when it cannot be found."""
    disp = os.environ.get("DISPLAY", "").lstrip(":").split(".")[0]
    for p in glob.glob("/proc/[0-9]*/cmdline"):
        try:
            argv = Path(p).read_bytes().split(b"\0")
        except OSError:
            continue
        if argv and argv[0].endswith((b"Xvfb", b"Xorg")) and f":{disp}".encode() in argv:
            fields = Path(p).with_name("stat").read_text().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return float("nan")


class _Cpu:
    """Wall and CPU time (this process + X server) over a block of frames."""

    def __enter__(self):
        self.x0, self.c0, self.t0 = _xserver_cpu_s(), time.process_time(), time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self.t0
        self.cpu = time.process_time() - self.c0
        self.xcpu = _xserver_cpu_s() - self.x0

    def per_frame(self, n: int) -> str:
        return f"CPU per frame {self.cpu / n * 1000:.1f} ms + X server {self.xcpu / n * 1000:.1f} ms"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path)
    p.add_argument("--audio", type=Path, help="clip for launch + playback (default: sample or synthetic 4 s)")
    p.add_argument("--seconds", type=float, default=5.0, help="playback measurement length")
    p.add_argument("--size", default="1600x1000")
    p.add_argument("--trials", type=int, default=8, help="style-slider moves")
    p.add_argument("--only-3d", action="store_true", help="hide every panel (3D view + transport only)")
    p.add_argument("--cases", default="main,compare,long",
                   help="comma-separated: main (one window), compare (4 panes), long (10-min clip)")
    p.add_argument("--compare-size", default="1500x900",
                   help="the compare window's size (WxH, over the main window's top-left corner); "
                        "the main window's size covers all of it")
    p.add_argument("--long-seconds", type=float, default=600.0, help="length of the long clip")
    p.add_argument("--screenshots", type=Path, default=None,
                   help="save window screenshots of the long clip (playhead in the middle) here")
    args = p.parse_args(argv)
    cases = {c.strip() for c in args.cases.split(",") if c.strip()}

    from memorytalker.utils.heap import return_large_frees_to_os

    return_large_frees_to_os()            # as the studio does at launch (memorytalker_studio.main)
    import pyvista as pv
    import soundfile as sf
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from memorytalker.paths import default_checkpoint, sample_audio
    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.session import Session
    from memorytalker_studio.plotkit import configure_pyqtgraph
    from memorytalker_studio.runner import QtRunner
    from memorytalker_studio.window import MainWindow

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
    configure_pyqtgraph()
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

    def spin(cond, timeout=900.0):
        t0 = time.perf_counter()
        while not cond():
            app.processEvents()
            if win.errors:
                raise SystemExit(f"benchmark failed: {win.errors[-1]}")
            if time.perf_counter() - t0 > timeout:
                raise TimeoutError("benchmark step timed out")
            time.sleep(0.0005)

    def settle(n=30):
        for _ in range(n):
            app.processEvents()

    spin(lambda: session.result is not None and win.view.frames_rendered > 0)
    app.processEvents()
    t_first = time.perf_counter() - T_START
    spin(lambda: runner.idle)
    e = session.engine
    load = os.getloadavg()[0]
    print(f"device: software GL under {os.environ.get('DISPLAY', '?')}, window {w}x{h}, "
          f"3D view {win.view.plotter.width()}x{win.view.plotter.height()} px; "
          f"{os.cpu_count()} cores, load average {load:.1f} at start")
    print(f"model: {Path(ckpt).name} ({e.config.backbone.name}, {e.config.n_slots} slots, "
          f"{e.config.n_vertices} vertices); clip {session.n_frames} frames")
    print(f"launch -> first frame: {t_first:.2f} s (imports, checkpoint, backbone, encode, decode)")
    settle()

    def every_frame_stepping(n: int, what: str, views, clock=None) -> None:
        clock = clock if clock is not None else session     # what is stepped: a playhead
        for f in range(5):   # warm
            clock.seek(f)
            app.processEvents()
        r0 = [v.frames_rendered for v in views]
        with _Cpu() as c:
            for f in range(n):
                clock.seek(f)
                app.processEvents()
        drawn = min(v.frames_rendered - r for v, r in zip(views, r0, strict=True))
        print(f"every-frame stepping, {what}: {n / c.wall:.1f} fps ({drawn} of {n} frames drawn "
              f"in every 3D view); {c.per_frame(n)}")

    if "main" in cases:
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
        every_frame_stepping(min(session.n_frames, 150), what, [win.view])
        per = []
        for f in range(20):
            t1 = time.perf_counter()
            session.seek((f * 7) % session.n_frames)
            per.append(time.perf_counter() - t1)
        print(f"  per-frame session+panel update (without Qt repaint): {statistics.median(per) * 1000:.1f} ms "
              f"(the 3D view's render call {win.view.last_render_s * 1000:.1f} ms; llvmpipe "
              f"rasterises it while the panels update, its pixels are read at paint)")

        # 3. style slider -> updated mesh, on a 10 s clip
        session.open_audio(ten)
        spin(lambda: session.result is not None and session.audio_path == ten and runner.idle)
        print(f"10 s clip: {session.n_frames} frames")
        slider_latency("10 s clip", session, win, spin, args.trials)
        # while playing: does the playhead keep moving during a re-decode?
        session.play()
        f0 = session.frame
        win.style_panel.set_slider_scale(2.0)
        spin(lambda: not session.decode_pending)
        t0 = time.perf_counter()
        spin(lambda: time.perf_counter() - t0 > 0.3)
        session.pause()
        print(f"playhead moved {session.frame - f0} frames across a re-decode while playing")
        session.reset_overrides()
        spin(lambda: runner.idle and not session.decode_pending)

    if "compare" in cases:
        compare_case(app, session, win, spin, settle, args, every_frame_stepping)

    if "long" in cases:
        long_case(app, session, win, spin, settle, args, tmp, runner)
    print(f"peak RSS of the studio process: {_peak_rss_mb():.0f} MB; load average now "
          f"{os.getloadavg()[0]:.1f}")
    win.close()
    shutil.rmtree(tmp, ignore_errors=True)      # the clips written for the benchmark
    return 0


def slider_latency(what, session, win, spin, trials, *, seek_to=None) -> None:
    """Median/max time from a style-slider move to the new mesh drawn at the playhead."""
    lat = []
    for i in range(trials):
        scale = 0.5 + 0.25 * (i % 6)
        if session.result.style_scale == scale:
            scale += 0.125
        before = win.view.frames_rendered
        t0 = time.perf_counter()
        win.style_panel.set_slider_scale(scale)
        target = win.style_panel.slider_scale()
        spin(lambda target=target, before=before: session.result is not None
             and session.result.overrides.style_scale == target and win.view.frames_rendered > before)
        lat.append(time.perf_counter() - t0)
        spin(lambda: not session.decode_pending, timeout=120)
    dec = session.timings.get("decode", float("nan"))
    print(f"style slider -> updated mesh at the playhead ({what}): median "
          f"{statistics.median(lat) * 1000:.0f} ms, max {max(lat) * 1000:.0f} ms over {len(lat)} "
          f"moves (last Engine.decode {dec * 1000:.0f} ms)")


def compare_case(app, session, win, spin, settle, args, every_frame_stepping) -> None:
    """4 panes (main + generic + two style scales) in real time and every frame, on the
    comparison window's own clock (the main window's stays where it is)."""
    from memorytalker.model.inference import Overrides
    from memorytalker_studio.tools import COMPARE

    cw = win.tools.open(COMPARE)
    cw.resize(*(int(x) for x in args.compare_size.split("x")))
    cw.move(win.pos())
    for ov, name in ((Overrides(generic=True), "generic"), (Overrides(style_scale=0.5), "x0.5"),
                     (Overrides(style_scale=2.0), "x2")):
        cw.add_overrides(ov, name)
    spin(lambda: len(cw.panes) == 4 and cw.idle)
    settle(60)
    views = [w.view for w in cw.widgets]
    print(f"compare window {cw.width()}x{cw.height()}: {len(views)} panes of "
          f"{views[0].plotter.width()}x{views[0].plotter.height()} px, main window open behind it")
    m = cw.model
    m.set_loop(True)
    m.seek(0)
    r0 = [v.frames_rendered for v in views]
    m.play()
    with _Cpu() as c:
        t0 = time.perf_counter()
        spin(lambda: time.perf_counter() - t0 >= args.seconds)
    m.pause()
    fps = [(v.frames_rendered - r) / c.wall for v, r in zip(views, r0, strict=True)]
    frames = sum(v.frames_rendered - r for v, r in zip(views, r0, strict=True)) / len(views)
    print(f"compare, real time, 4 panes: {min(fps):.1f} fps in the slowest pane "
          f"(mean {statistics.mean(fps):.1f}; clip is {session.fps:.0f} fps); "
          f"{c.per_frame(max(1.0, frames))}")
    main_drawn, main_skipped = win.view.frames_rendered, win.view.frames_skipped
    panels = {"transport": win.transport, "waveform": win.waveform,
              "overview": win.waveform.overview, "key addresses": win.keys,
              "style": win.style_panel, "retrieved": win.retrieved, "arkit": win.arkit_panel}
    panels = {k: p for k, p in panels.items() if hasattr(p, "frame_gate")}   # (older trees)
    panel_skipped = {k: p.frame_gate.skipped for k, p in panels.items()}
    n = min(m.n_frames, 90)
    every_frame_stepping(n, "compare window (4 panes) + main window", views, m)
    print(f"  the main window's 3D view behind it: {win.view.frames_rendered - main_drawn} "
          f"frames drawn, {win.view.frames_skipped - main_skipped} skipped (covered by the "
          f"compare window)")
    if panels:
        print(f"  the main window's panels, frame updates skipped of {n}: " + ", ".join(
            f"{k} {p.frame_gate.skipped - panel_skipped[k]}" for k, p in panels.items())
            + " (skipped: covered by the compare window or tabbed away)")
    cw.close()
    settle()


def long_case(app, session, win, spin, settle, args, tmp, runner) -> None:
    """A long clip (default 10 min): first frame, whole clip ready, seek and slider latency
    with the playhead in the middle, screenshots, peak memory."""
    import numpy as np
    import soundfile as sf

    long = tmp / "long.wav"
    sf.write(str(long), _speech_like(args.long_seconds), 16000)
    before_rss = _peak_rss_mb()
    drawn0 = win.view.frames_rendered
    t0 = time.perf_counter()
    session.open_audio(long)
    spin(lambda: session.audio_path == long and session.result is not None
         and win.view.frames_rendered > drawn0, timeout=1800)
    first = time.perf_counter() - t0
    shown = session.n_frames
    spin(lambda: runner.idle and not getattr(session, "encode_pending", False), timeout=1800)
    ready = time.perf_counter() - t0
    n = session.n_frames
    print(f"long clip {args.long_seconds:g} s ({n} frames): open -> first frame drawn {first:.2f} s "
          f"({shown} frames shown then), whole clip encoded and decoded {ready:.2f} s")
    mid = n // 2
    session.seek(mid)
    settle()
    # scrub: seek to far-apart frames, time until that frame's mesh is drawn
    lat = []
    rng = np.random.default_rng(0)
    for f in rng.integers(0, n, size=12):
        before = win.view.frames_rendered
        t1 = time.perf_counter()
        win.transport.slider.setValue(int(f))
        spin(lambda f=f, before=before: win.view.frames_rendered > before or session.frame == int(f) and
             win.view._shown is not None and win.view._shown[1] == int(f))
        lat.append(time.perf_counter() - t1)
    print(f"scrub (transport slider) -> mesh at that frame: median {statistics.median(lat) * 1000:.0f} ms, "
          f"max {max(lat) * 1000:.0f} ms over {len(lat)} jumps")
    session.seek(mid)
    settle()
    slider_latency(f"{args.long_seconds:g} s clip, playhead at frame {mid}", session, win, spin,
                   max(4, args.trials // 2))
    if args.screenshots is not None:
        args.screenshots.mkdir(parents=True, exist_ok=True)
        session.seek(mid)
        settle(60)
        path = args.screenshots / "long_clip_middle.png"
        win.grab().save(str(path))
        print(f"screenshot: {path}")
    print(f"peak RSS with the long clip open: {_peak_rss_mb():.0f} MB (before opening it "
          f"{before_rss:.0f} MB)")


if __name__ == "__main__":
    sys.exit(main())
