"""``memorytalker-studio [AUDIO] [--checkpoint CKPT] [--template FILE] [--style-scale X]
[--slot K=W] [--generic] [--device cpu|cuda] [--live [--input-device N] | --live-file WAV]``:
the visual debugger (the decode options mean what they mean for ``memorytalker infer``/``export``:
:mod:`memorytalker.model.decode_options`). ``--checkpoint X.pth`` (a checkpoint of the authors'
release code) asks for its dataset and template (``--template`` pre-fills it), then converts it
in a worker. ``--live`` starts in live mode on an audio input (with none, the studio says so and
keeps running), ``--live-file`` on a wav streamed like one.

With no arguments it opens the bundled default checkpoint and sample clip; when those are
missing it starts empty with a status-bar message. ``--screenshot PNG`` (for docs and CI)
grabs the whole window once the clip is shown (after ``--play-frames N`` played frames) and
exits: with status 0, or 2 (each error on stderr) when loading failed. Ctrl+C in the terminal
and SIGTERM quit cleanly (running exports are cancelled, their partial files removed; exit
status 128 + the signal number).

The module imports only the Qt-free core at its top. Qt, VTK and the window (and with them
torch: seconds) load in :func:`main` once the arguments are parsed, so that ``--help``,
``--version`` and a bad argument answer at once, and under the early Ctrl+C handler.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path
from typing import Any

from memorytalker import __version__
from memorytalker.errors import MemoryTalkerError
from memorytalker.model.decode_options import add_decode_arguments, decode_options
from memorytalker.paths import default_checkpoint, sample_audio
from memorytalker.utils.files import atomic_output, check_output_path, output_path_arg
from memorytalker.utils.heap import return_large_frees_to_os
from memorytalker.utils.signals import Terminated, exit_status, on_signals

log = logging.getLogger("memorytalker_studio")
report = logging.getLogger("studio.cli")   # scripted-run figures: stderr, not the log dock


def window_size(text: str) -> tuple[int, int]:
    """argparse ``type=`` for ``--size WxH`` (e.g. ``1600x1000``, 200..16384 pixels each)."""
    w, sep, h = str(text).lower().partition("x")
    try:
        size = (int(w), int(h))
    except ValueError:
        size = None
    if not sep or size is None or not all(200 <= v <= 16384 for v in size):
        raise argparse.ArgumentTypeError(f"{text!r} is not a window size WxH of 200..16384 "
                                         "pixels each, e.g. 1600x1000")
    return size


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="memorytalker-studio",
        description="MemoryTalker Studio, the visual debugger: plays the animated face in sync "
                    "with the audio and shows what happens inside the model. With no arguments "
                    "it opens the bundled default checkpoint and sample clip. The decode options "
                    "mean what they mean for memorytalker infer and export.",
        epilog="Help > Panel Guide in the app explains every panel; Ctrl+E exports what you "
               "see and shows the equivalent memorytalker export command.")
    p.add_argument("audio", nargs="?", type=Path, help="audio clip (wav/flac/mp3/ogg); default: the sample")
    add_decode_arguments(p)
    p.add_argument("--camera", help="camera preset: front, three_quarter, side, mouth")
    p.add_argument("--screenshot", type=output_path_arg, metavar="PNG",
                   help="save a window screenshot once the clip is shown, then exit")
    p.add_argument("--play-frames", type=int, default=0, metavar="N",
                   help="with --screenshot: play N frames first")
    p.add_argument("--timeout", type=float, default=300.0,
                   help="with --screenshot: give up after this many seconds")
    p.add_argument("--size", type=window_size, default=None, metavar="WxH",
                   help="window size, e.g. 1600x1000, even larger than the screen (default: "
                        "1600x1000 or the screen's free area, whichever is smaller)")
    p.add_argument("--panel", action="append", default=[], metavar="NAME",
                   help="bring panel NAME to the front (a tab behind another): lipsync, "
                        "retrieved, log, arkit; repeatable")
    p.add_argument("--live", action="store_true",
                   help="start in live mode on the default audio input (see --input-device)")
    p.add_argument("--input-device", type=int, default=None, metavar="N",
                   help="with --live: the PortAudio input device index")
    p.add_argument("--live-file", type=Path, default=None, metavar="WAV",
                   help="start in live mode on this audio file, streamed like a microphone")
    p.add_argument("-v", "--verbose", action="count", default=0)
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        options = decode_options(args)
        if args.screenshot is not None:    # before the window opens: a bad path fails at once
            check_output_path(args.screenshot, create=True)
    except MemoryTalkerError as err:
        print(f"memorytalker-studio: error: {err}", file=sys.stderr)
        return 2
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    for h in logging.getLogger().handlers:   # the log dock lowers some loggers to INFO:
        h.setLevel(level)                    # the terminal keeps the -v level
    t_launch = time.perf_counter()
    return_large_frees_to_os()        # a long clip's transient buffers leave the process
    raised: list[int] = []

    def quit_now(signum: int) -> None:    # Ctrl+C / SIGTERM before the window exists
        if not raised:
            raised.append(signum)
            raise Terminated(signum)

    restore = on_signals(quit_now)
    try:
        import pyvista as pv  # lazy: see the module docstring
        from PySide6.QtCore import QTimer  # lazy: see the module docstring
        from PySide6.QtWidgets import QApplication  # lazy: see the module docstring

        from memorytalker_studio.plotkit import configure_pyqtgraph  # lazy: see the module docstring
        from memorytalker_studio.window import MainWindow  # lazy: see the module docstring

        pv.global_theme.multi_samples = 0
        configure_pyqtgraph()
        app = QApplication.instance() or QApplication(sys.argv[:1])
        app.setApplicationName("MemoryTalker Studio")
        app.setOrganizationName("MemoryTalker")
        win = MainWindow()
    except KeyboardInterrupt as err:
        restore()
        print(f"memorytalker-studio: {str(err) or 'interrupted'}: quitting", file=sys.stderr)
        return exit_status(err)
    # from here Ctrl+C in the terminal and SIGTERM quit through the window (exports cancelled,
    # partial files removed, settings saved); a timer hands control to Python now and then so
    # that the handlers run. The window's handler replaces the early one in one step: there is
    # no moment with the default action (a SIGTERM then ended the process at once).
    on_signals(lambda signum: QTimer.singleShot(0, lambda: win.request_quit(signum)))
    if raised:                            # swallowed by Qt inside the window's construction
        QTimer.singleShot(0, lambda: win.request_quit(raised[0]))
    win.dialogs_enabled = args.screenshot is None
    if args.size:
        win.fit_screen = False          # as asked, even larger than the screen (a screenshot)
        win.resize(*args.size)
    if args.camera:
        try:
            win.set_camera(args.camera)
        except ValueError as err:
            log.warning("%s", err)
    bad = [name for name in args.panel if name not in win.docks]
    if bad:
        print(f"memorytalker-studio: error: --panel {bad[0]}: no such panel (one of "
              f"{', '.join(win.docks)})", file=sys.stderr)
        return 2
    win.show()
    for name in args.panel:     # after the layout is applied (a timer of the first show)
        QTimer.singleShot(0, lambda d=win.docks[name]: (d.show(), d.raise_()))
    s = win.session
    s.set_overrides(options.overrides)
    s.device = options.device

    ckpt = args.checkpoint or default_checkpoint()
    live = args.live or args.live_file is not None
    audio = args.audio or (sample_audio() if args.audio is None and not live else None)
    missing = []
    if args.checkpoint is not None and Path(ckpt).suffix.lower() == ".pth":
        win.open_release_checkpoint(ckpt, template=args.template)   # asks for dataset and template
        args.template = None
    elif args.checkpoint is not None or Path(ckpt).exists():
        s.open_checkpoint(ckpt)
    else:
        missing.append(f"no bundled checkpoint at {ckpt}: use File > Open Checkpoint")
    if audio is not None and (args.audio is not None or Path(audio).exists()):
        s.open_audio(audio)
    elif args.audio is None and not live:
        missing.append(f"no sample clip at {audio}: use File > Open Audio")
    if missing:
        msg = "; ".join(missing)
        log.warning(msg)
        win.statusBar().showMessage(msg, 20000)
    if args.template is not None:
        def _template_once(_engine, _done=[]):  # noqa: B006 - one-shot flag
            if not _done:
                _done.append(True)
                s.open_template(args.template)
        s.subscribe("engine", _template_once)

    if live:
        def _live_once(_engine, _done=[]):  # noqa: B006 - one-shot flag
            if not _done:
                _done.append(True)
                if args.live_file is not None:
                    win.live.start_file(args.live_file)
                else:
                    win.live.start_microphone(args.input_device)
        s.subscribe("engine", _live_once)

    wake = QTimer(win)
    wake.timeout.connect(lambda: None)
    wake.start(200)
    if args.screenshot is not None:
        _schedule_screenshot(app, win, args, t_launch)
    try:
        rc = app.exec()
    finally:
        restore()
    status = int(win.exit_status if win.exit_status is not None else rc)
    runner = getattr(win, "runner", None)
    if runner is not None and getattr(runner, "running", False):
        # a worker is still inside torch (a checkpoint load, a long encode): tearing the
        # interpreter down under it ends in torch's "INTERNAL ASSERT FAILED" and Qt's "Signal
        # source has been deleted". Everything is saved and closed: end the process here.
        log.info("a background job was still running at quit: not waiting for it")
        logging.shutdown()
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        os._exit(status)
    return status


def _schedule_screenshot(app, win, args, t_launch: float) -> None:
    from PySide6.QtCore import QTimer  # lazy: Qt (module docstring)

    s = win.session
    state: dict[str, Any] = {"phase": "wait", "start_frame": 0, "t0": time.perf_counter()}

    def poll() -> None:
        now = time.perf_counter()
        if now - state["t0"] > args.timeout:
            log.error("screenshot: timed out after %.0f s (errors: %s)", args.timeout, win.errors)
            win.grab().save(str(args.screenshot))
            app.exit(3)
            return
        live_run = win.live.run
        if state["phase"] == "wait" and (live_run is not None or state.get("live")):
            state["live"] = True   # live mode: grab once N frames (default 60) were shown
            if live_run is None or len(live_run.stats.shown) >= max(args.play_frames, 60):
                state["phase"] = "grab"
            return
        if state["phase"] == "wait":
            busy = win.runner is not None and not win.runner.idle
            if s.result is not None and not busy:
                report.warning("first frame %.2f s after launch", (win._first_frame_t or now) - t_launch)
                if args.play_frames > 0:
                    state["phase"] = "play"
                    s.play()
                else:
                    state["phase"] = "grab"
            elif not busy and s.engine is None and win.errors:
                state["phase"] = "grab"
            elif not busy and (s.engine is None or s.audio is None) and now - state["t0"] > 3:
                state["phase"] = "grab"
        elif state["phase"] == "play":
            if s.frame >= args.play_frames or not s.playing:
                s.pause()
                state["phase"] = "grab"
        elif state["phase"] == "grab":
            state["phase"] = "done"
            app.processEvents()
            win.view.plotter.render()
            image = win.grab()
            try:
                args.screenshot.parent.mkdir(parents=True, exist_ok=True)
                with atomic_output(args.screenshot) as tmp:   # an existing file: replaced whole
                    if not image.save(str(tmp), args.screenshot.suffix.lstrip(".") or None):
                        raise OSError("not saved")
                saved = True
            except (OSError, MemoryTalkerError):
                saved = False
            if saved:
                from memorytalker_studio.layout import off_screen_controls  # lazy: Qt (module docstring)

                free = win.screen().availableGeometry()
                report.warning("saved %s (%.0f fps while playing); window %dx%d on a %dx%d screen",
                               args.screenshot, win.measured_fps, win.width(), win.height(),
                               free.width(), free.height())
                for control in off_screen_controls(win):
                    report.warning("off screen: %s", control)
            else:
                win.errors.append(f"{args.screenshot}: cannot save the screenshot (is the "
                                  "folder writable and the suffix an image format such as .png?)")
            win.close()
            for err in win.errors:       # loading or saving failed: say so, not with status 0
                print(f"memorytalker-studio: error: {err}", file=sys.stderr)
            app.exit(2 if win.errors else 0)

    timer = QTimer(win)
    timer.timeout.connect(poll)
    timer.start(100)
    win._screenshot_timer = timer


if __name__ == "__main__":
    sys.exit(main())
