"""The studio's live mode: *File > Live Microphone*, *Live from File*, *Record Take*, *Stop Live*.

:class:`LiveController` drives a Qt-free :class:`memorytalker.studio.live.LiveMode` over the
window's session: a precise timer polls it on the GUI thread; the newest frame goes straight
to the 3D view (:meth:`memorytalker_studio.view3d.FaceView.show_vertices`, then ``mark_shown`` for the
on-screen latency) and every few frames the session shows the stream's last seconds, so the
waveform, key-address, style, retrieved-memory and ARKit panels scroll with it. Style
overrides reach the stream through the session's commands as for any clip.

With no capture device the *Live Microphone* menu entry says so and is disabled (this
machine has no microphone); *Live from File* streams a wav through the same path, paced in
real time (what tests, screenshots and ``bench/live.py --gui`` use).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

from PySide6.QtCore import QObject, Qt, QTimer
from PySide6.QtWidgets import QFileDialog, QLabel

from memorytalker.errors import MemoryTalkerError
from memorytalker.media.audio_input import FileSource, MicrophoneSource, input_devices
from memorytalker.model.streaming import StreamConfig
from memorytalker.studio.live import BEHIND_S, LiveMode
from memorytalker_studio.file_types import AUDIO_FILTER

log = logging.getLogger(__name__)

POLL_MS = 4


class LiveController(QObject):
    """Live-mode actions, the stream poll and the live status label of one MainWindow."""

    def __init__(self, window: Any) -> None:
        super().__init__(window)
        self.window = window
        self.session = window.session
        self.mode = LiveMode(self.session)
        self.timer = QTimer(self)
        self.timer.setTimerType(Qt.TimerType.PreciseTimer)
        self.timer.setInterval(POLL_MS)
        self.timer.timeout.connect(self.poll)
        self.label = QLabel("", window)
        self._label_t = 0.0
        self.devices = input_devices()
        a = window.commands
        a.add("live.microphone", "Live &Microphone", self.start_microphone, keys="Ctrl+L",
              tip="animate the face from the default audio input in real time")
        a.add("live.file", "Live from Audio &File...", self.start_file_dialog,
              tip="stream a wav through the live path, paced like a microphone")
        a.add("live.record", "&Record Take", self.toggle_recording, keys="Ctrl+R", checkable=True,
              tip="keep the audio and frames from now on; stopping opens the take as a clip")
        a.add("live.stop", "Stop &Live", self.stop, keys="Ctrl+Shift+L",
              tip="end live mode: the whole run's audio opens as a clip, decoded offline")
        self._unsub = [self.mode.subscribe("frame", self._on_frame),
                       self.mode.subscribe("running", self._on_running),
                       self.mode.subscribe("recording", self._on_recording),
                       self.mode.subscribe("take", self._on_take)]
        self.refresh_devices()
        self._on_running(False)

    @property
    def run(self):
        """The running LiveRun (None when live mode is off)."""
        return self.mode.run

    def menu_actions(self) -> list[str]:
        return ["live.microphone", "live.file", "live.record", "live.stop"]

    def refresh_devices(self) -> None:
        """Re-read the capture devices; the menu entry says when there is none."""
        self.devices = input_devices()
        act = self.window.commands["live.microphone"]
        if self.devices:
            act.setText("Live &Microphone")
            act.setToolTip(f"animate the face from {self.devices[0].name} in real time")
        else:
            act.setText("Live Microphone (no input device)")
            act.setToolTip("no audio input device was found: use Live from Audio File")
        act.setEnabled(bool(self.devices) and not self.mode.running)

    # -- commands --------------------------------------------------------------------------
    def start_microphone(self, device: int | None = None) -> bool:
        """Live mode on an input device (None: the default); False with a message if none."""
        try:
            source = MicrophoneSource(device)
        except MemoryTalkerError as err:
            self.window._on_error(str(err))
            self.refresh_devices()
            return False
        return self._start(source)

    def start_file(self, path: str | Path, *, realtime: bool = True, loop: bool = False,
                   threads: int | None = 1, config: StreamConfig | None = None) -> bool:
        """Live mode on a file-fed source (a wav streamed like a microphone)."""
        try:
            source = FileSource(path, realtime=realtime, loop=loop)
        except MemoryTalkerError as err:
            self.window._on_error(str(err))
            return False
        return self._start(source, threads=threads, config=config)

    def start_file_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self.window, "Stream an audio file live",
                                              self.window._last_dir("audio"), AUDIO_FILTER)
        if path:
            self.start_file(path)

    def _start(self, source, *, threads: int | None = 1, config: StreamConfig | None = None) -> bool:
        if self.session.engine is None:
            self.window._on_error("open a checkpoint before starting live mode")
            return False
        ok = self.mode.start(source, config, threads=threads)
        if ok:
            self.timer.start()
        return ok

    def toggle_recording(self, on: bool) -> None:
        if on and not self.mode.recording:
            if not self.mode.running:
                self._set_checked("live.record", False)
                self.window._on_error("start live mode first (File > Live Microphone or Live from Audio File)")
                return
            self.mode.start_recording()
        elif not on and self.mode.recording:
            self.mode.stop_recording()

    def stop(self) -> None:
        self.mode.stop()

    def poll(self) -> None:
        self.mode.poll()
        if not self.mode.running:
            self.timer.stop()

    # -- mode events -----------------------------------------------------------------------
    def _on_frame(self, frame) -> None:
        view = self.window.view
        view.show_vertices(frame.vertices)
        run = self.mode.run
        if run is not None:
            run.mark_shown(frame.index)
            s = run.stats
            now = time.monotonic()
            if now - self._label_t >= 0.5 and s.shown:
                self._label_t = now
                lat = sorted(s.shown)[len(s.shown) // 2] * 1000
                behind = run.behind_s >= BEHIND_S
                self.label.setStyleSheet("color: #b00000; font-weight: bold;" if behind else "")
                self.label.setText(
                    f"live {frame.index / run.fps:5.1f} s | audio -> screen {lat:.0f} ms (median) "
                    f"| compute {frame.compute_s * 1000:.0f} ms"
                    + (f" | BEHIND {run.behind_s:.1f} s" if behind else "")
                    + (f" | {s.dropped} frames dropped to keep up" if s.dropped else "")
                    + (" | REC" if run.recording else ""))

    def _on_running(self, running: bool) -> None:
        a = self.window.commands
        self.window.view.live = bool(running)
        self.window.arkit_panel.set_live(self.mode if running else None)
        self.window.lipsync.set_live(running)
        a["live.stop"].setEnabled(running)
        a["live.record"].setEnabled(running)
        a["live.file"].setEnabled(not running)
        a["live.microphone"].setEnabled(bool(self.devices) and not running)
        for aid in ("transport.play", "file.open_audio", "file.open_checkpoint", "file.open_template"):
            if aid in a:
                a[aid].setEnabled(not running)
        if not running:
            self.label.setText("")
            self._set_checked("live.record", False)
            self.window.view.redraw()

    def _on_recording(self, on: bool) -> None:
        self._set_checked("live.record", on)

    def _on_take(self, take) -> None:
        saved = f"saved as {take.path} and " if take.path is not None else "(not saved) "
        lost = f" ({take.missing / take.fps:.1f} s at its end were never computed)" if take.missing else ""
        held = (f" ({take.dropped} frames were dropped live to keep up: each holds the frame "
                "before it; a style change decodes the take offline)") if take.dropped else ""
        self.window.statusBar().showMessage(
            f"take of {take.n_frames / take.fps:.1f} s {saved}opened as a clip{lost}{held}: play, "
            "compare or export it (the log has the command that decodes it offline)", 15000)

    def _set_checked(self, aid: str, on: bool) -> None:
        act = self.window.commands[aid]
        if act.isChecked() != on:
            act.blockSignals(True)
            act.setChecked(on)
            act.blockSignals(False)

    def shutdown(self) -> None:
        self.timer.stop()
        self.mode.close()
        for unsub in self._unsub:
            unsub()
        self._unsub = []
