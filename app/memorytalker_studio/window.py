"""The main window of MemoryTalker Studio: 3D view + transport in the centre, dockable panels.

All commands are registered in an :class:`~memorytalker_studio.actions.ActionRegistry`, ``window.commands``
(menus, shortcuts and tests use the same QActions); the tool windows (compare, slot
inspector, speaker map) are made and kept by the :class:`~memorytalker_studio.tools.ToolRegistry`
``window.tools``. The window observes a :class:`memorytalker.studio.session.Session`;
errors become dialogs (nothing loaded before is lost), warnings the status bar. Layout,
last folders, loop, camera preset and a few view options persist in ``QSettings``.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import shiboken6
from PySide6.QtCore import QCoreApplication, QEvent, QObject, QSettings, Qt, QTimer
from PySide6.QtGui import QActionGroup, QKeySequence, QPainter
from PySide6.QtWidgets import (
    QAbstractButton,
    QApplication,
    QComboBox,
    QDialog,
    QDockWidget,
    QFileDialog,
    QInputDialog,
    QLabel,
    QMainWindow,
    QMessageBox,
    QProgressBar,
    QTableWidget,
    QTableWidgetItem,
    QToolBar,
    QVBoxLayout,
    QWhatsThis,
    QWidget,
)

from memorytalker.media.audio import AUDIO_SUFFIXES, FALLBACK_AUDIO_SUFFIXES
from memorytalker.media.face import TEMPLATE_SUFFIXES
from memorytalker.media.render import CAMERA_PRESETS, DEFAULT_LIGHTING
from memorytalker.model.checkpoint import CHECKPOINT_SUFFIX
from memorytalker.model.release_import import RELEASE_SUFFIX
from memorytalker.studio.clock import make_clock
from memorytalker.studio.lipsync import LipSync
from memorytalker.studio.session import Session
from memorytalker.utils.signals import signal_name
from memorytalker_studio.actions import ActionRegistry
from memorytalker_studio.arkit_dock import ArkitPanel
from memorytalker_studio.checkpoint_info import CheckpointInfoDialog
from memorytalker_studio.export_dialog import ExportDialog
from memorytalker_studio.file_types import ALIGNMENT_FILTER, AUDIO_FILTER, CHECKPOINT_FILTER, TEMPLATE_FILTER
from memorytalker_studio.help import DockTitleBar, PanelGuide, install_help
from memorytalker_studio.import_dialog import ImportReleaseDialog
from memorytalker_studio.layout import (
    apply_default_layout,
    fit_docks,
    fit_to_screen,
    initial_size,
    keep_on_screen,
    place_tool_dock,
    unelide_tabs,
)
from memorytalker_studio.lipsync import LipSyncPanel
from memorytalker_studio.live import LiveController
from memorytalker_studio.panels.heatmaps import KeyAddressPanel, RetrievedPanel
from memorytalker_studio.panels.log import LogPanel
from memorytalker_studio.panels.style import StylePanel
from memorytalker_studio.panels.transport import TransportBar
from memorytalker_studio.panels.waveform import WaveformPanel
from memorytalker_studio.runner import QtRunner
from memorytalker_studio.settings import folder_setting, read_setting
from memorytalker_studio.tools import INSPECTOR, TOOLS, ToolRegistry
from memorytalker_studio.view3d import FaceView

if TYPE_CHECKING:
    from memorytalker.studio.jobs import Runner

log = logging.getLogger(__name__)

MAX_RECENT = 8
TICK_MS = 8     # the playback timer; frames change at the clip's fps, renders only then


def _application() -> QCoreApplication:
    """The running application (a window exists only inside one)."""
    app = QApplication.instance()
    if app is None:
        raise RuntimeError("the studio window needs a running QApplication")
    return app


def default_settings() -> QSettings:
    """The user's settings file (INI, per user)."""
    return QSettings(QSettings.Format.IniFormat, QSettings.Scope.UserScope, "MemoryTalker", "Studio")


class _ElidedLabel(QLabel):
    """A one-line label that ends in "..." where the window is too narrow for its text
    (the status bar's facts: they clipped mid-word at 1280 px); the whole text is its
    tooltip."""

    def minimumSizeHint(self):  # noqa: N802
        hint = super().minimumSizeHint()
        hint.setWidth(min(hint.width(), 120))
        return hint

    def setText(self, text: str) -> None:  # noqa: N802
        super().setText(text)
        self.setToolTip(text)

    def paintEvent(self, ev) -> None:  # noqa: N802
        painter = QPainter(self)
        fm = self.fontMetrics()
        text = fm.elidedText(self.text(), Qt.TextElideMode.ElideRight, self.width())
        painter.drawText(self.rect(), int(Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignVCenter),
                         text)


class _SpaceFilter(QObject):
    """Space toggles playback, even when a spin box or the 3D view has focus: the main
    window's (also in tool windows that follow its clock: ``studio_keys = True``), and in a
    tool window with a clock of its own (the comparison) that window's ``space_action``; a
    button, check box or combo box that Tab gave the focus (a click never does) takes Space
    as a press."""

    def __init__(self, window: MainWindow) -> None:
        super().__init__(window)
        self.window = window

    def eventFilter(self, obj, ev) -> bool:  # noqa: N802
        if ev.type() in (QEvent.Type.ShortcutOverride, QEvent.Type.KeyPress):
            if ev.key() == Qt.Key.Key_Space and ev.modifiers() == Qt.KeyboardModifier.NoModifier:
                w = obj if isinstance(obj, QWidget) else None
                if isinstance(w, (QAbstractButton, QComboBox)) and w.hasFocus():
                    if ev.type() == QEvent.Type.ShortcutOverride:
                        ev.accept()          # the focused control's key, not the shortcut's
                        return True
                    return False
                top = w.window() if w is not None else None
                act = (self.window.commands["transport.play"]
                       if top is self.window or getattr(top, "studio_keys", False)
                       else getattr(top, "space_action", None))
                if act is not None:
                    if ev.type() == QEvent.Type.KeyPress and not ev.isAutoRepeat():
                        act.trigger()
                    ev.accept()
                    return True
        return False


class MainWindow(QMainWindow):
    """The studio window.

    Args:
        session: the Session to show; default a new one with a Qt thread-pool runner and
            the audio-device clock (silent timer without a device).
        settings: where to persist layout and options (tests pass a temporary file).
    """

    def __init__(self, session: Session | None = None, settings: QSettings | None = None) -> None:
        super().__init__()
        self.setWindowTitle("MemoryTalker Studio")
        self.setAcceptDrops(True)
        self.setDockOptions(QMainWindow.DockOption.AllowTabbedDocks
                            | QMainWindow.DockOption.AnimatedDocks)
        self._set_corners()
        self.settings = settings if settings is not None else default_settings()
        if session is None:
            clock, note = make_clock()
            session = Session(QtRunner(), clock)
            session.clock_status = note
        self.runner: Runner = session.runner        # where the window's tools run their jobs
        self.session = session
        self.commands = ActionRegistry(self)
        self.tools = ToolRegistry(self)        # the tool windows, made on first use
        self.errors: list[str] = []            # every error shown (tests, log)
        self.exit_status: int | None = None    # set by request_quit (128 + signal number)
        self._quitting = False                 # request_quit: close without asking
        self.dialogs_enabled = True            # False: errors only logged (scripted screenshots)
        self._busy_message = ""                # the status-bar text of the running job
        self.fit_screen = True                 # False: keep a size larger than the screen (--size)
        self._shown_once = False
        self._fit_pending = False
        self._fps_frames = 0
        self._fps_t0 = time.perf_counter()
        self.measured_fps = 0.0
        self._first_frame_t: float | None = None

        self.lipsync = LipSync(session)          # the clip's phones and lip-sync check
        self._build_actions()
        self.view = FaceView(session, self, camera=self._setting("view/camera"),
                             lighting="light_kit" if self._setting("view/lightkit")
                             else DEFAULT_LIGHTING)
        self.transport = TransportBar(session, self.commands, self)
        install_help(self.view, "view")
        self.setCentralWidget(self.view)
        bar = QToolBar("Transport", self)
        bar.setObjectName("toolbar.transport")
        bar.setMovable(False)
        bar.setFloatable(False)
        bar.addWidget(self.transport)
        self.addToolBar(Qt.ToolBarArea.BottomToolBarArea, bar)
        self.transport_bar = bar

        self.waveform = WaveformPanel(session, self, lipsync=self.lipsync)
        self.time_navigator = self.waveform.navigator     # one time range for the time panels
        self.keys = KeyAddressPanel(session, self, on_slot=self.inspect_slot,
                                    navigator=self.time_navigator)
        self.style_panel = StylePanel(session, self.commands, self, on_slot=self.inspect_slot)
        self.retrieved = RetrievedPanel(session, self, navigator=self.time_navigator)
        self.log_panel = LogPanel(self)
        install_help(self.waveform, "waveform")
        install_help(self.log_panel, "log")
        self.arkit_panel = ArkitPanel(session, self)
        install_help(self.arkit_panel, "arkit")
        self.lipsync_panel = LipSyncPanel(session, self.lipsync, self.commands, self)
        self.docks: dict[str, QDockWidget] = {}
        self._add_dock("waveform", "Waveform", self.waveform, Qt.DockWidgetArea.BottomDockWidgetArea)
        self._add_dock("keys", "Key addresses", self.keys, Qt.DockWidgetArea.BottomDockWidgetArea)
        self._add_dock("style", "Style", self.style_panel, Qt.DockWidgetArea.RightDockWidgetArea)
        self._add_dock("retrieved", "Retrieved memory", self.retrieved, Qt.DockWidgetArea.RightDockWidgetArea)
        self._add_dock("log", "Log", self.log_panel, Qt.DockWidgetArea.RightDockWidgetArea)
        self._add_dock("arkit", "ARKit curves", self.arkit_panel, Qt.DockWidgetArea.RightDockWidgetArea)
        self._add_dock("lipsync", "Lip sync", self.lipsync_panel, Qt.DockWidgetArea.RightDockWidgetArea)
        self.tabifyDockWidget(self.docks["retrieved"], self.docks["log"])
        self.tabifyDockWidget(self.docks["retrieved"], self.docks["arkit"])
        self.tabifyDockWidget(self.docks["retrieved"], self.docks["lipsync"])
        self.docks["retrieved"].raise_()
        self.docks["arkit"].visibilityChanged.connect(self.arkit_panel.set_shown)
        self.live = LiveController(self)
        self._build_menus()

        self.log_panel.handler.signals.warning.connect(
            lambda m: self.statusBar().showMessage(f"warning: {m}", 8000))   # warnings -> status bar
        self.status_label = _ElidedLabel("", self)
        self.fps_label = QLabel("", self)
        self.load_bar = QProgressBar(self)        # a clip loading: how much is encoded
        self.load_bar.setFixedWidth(170)
        self.load_bar.setMaximumHeight(16)
        self.load_bar.setTextVisible(True)
        self.load_bar.setVisible(False)
        self._busy_label = ""
        self.statusBar().addPermanentWidget(self.load_bar)
        self.statusBar().messageChanged.connect(lambda _m: self._fit_status())
        self.statusBar().addPermanentWidget(self.live.label)
        self.motion_label = QLabel("", self)      # the implausible-motion warning stays shown
        self.motion_label.setStyleSheet("color: #b00000; font-weight: bold;")
        self.motion_label.setVisible(False)
        self.statusBar().addPermanentWidget(self.motion_label)
        self.statusBar().addPermanentWidget(self.status_label)
        self.statusBar().addPermanentWidget(self.fps_label)

        self.timer = QTimer(self)
        self.timer.setTimerType(Qt.TimerType.PreciseTimer)
        self.timer.setInterval(TICK_MS)
        self.timer.timeout.connect(self._tick)
        self._space = _SpaceFilter(self)
        _application().installEventFilter(self._space)

        for ev, fn in (("error", self._on_error), ("status", self._on_status),
                       ("playing", self._on_playing), ("engine", self._on_engine),
                       ("result", self._on_result), ("loop", self._on_loop),
                       ("busy", self._on_busy), ("frame", self._on_frame),
                       ("audio", lambda p: self._refresh_status()),
                       ("overrides", lambda o: self._refresh_status())):
            session.subscribe(ev, fn)
        self._restore_settings()
        fit_docks(self)          # before the first show: the docks' minimums fit this size
        self._refresh_status()
        problem = self.settings_problem()
        if problem:
            log.warning("%s", problem)
            self.statusBar().showMessage(f"warning: {problem}", 20000)
        if session.clock_status:
            self.statusBar().showMessage(session.clock_status, 10000)
            log.warning(session.clock_status)

    # -- construction ----------------------------------------------------------------------
    def _add_dock(self, name: str, title: str, widget: QWidget, area=None, *,
                  help_key: str | None = None) -> QDockWidget:
        """Wrap ``widget`` in dock ``name`` with a title bar ("?" help, hover read-out);
        ``area`` None: the caller places it (:func:`memorytalker_studio.layout.place_tool_dock`)."""
        dock = QDockWidget(title, self)
        dock.setObjectName(f"dock.{name}")
        dock.setWidget(widget)
        bar = DockTitleBar(dock, help_key or name)
        dock.setTitleBarWidget(bar)
        if hasattr(widget, "readout"):
            widget.readout.connect(bar.set_readout)
        if area is not None:
            self.addDockWidget(area, dock)
        self.docks[name] = dock
        if getattr(self, "panels_menu", None) is not None:     # a tool dock, added later
            self.panels_menu.addAction(dock.toggleViewAction())
        return dock

    def inspect_slot(self, slot: int) -> None:
        """Select memory slot ``slot`` and open it in the slot inspector (clicks on a
        key-address row or a style bar)."""
        self.session.select_slot(int(slot))
        self.tools.open(INSPECTOR)

    def place_tool_dock(self, dock: QDockWidget) -> str:
        """Dock a tool in the right column, split or tabbed as room allows."""
        return place_tool_dock(self, dock)

    def add_tool_dock(self, name: str, title: str, widget: QWidget) -> QDockWidget:
        """A tool's widget in dock ``name`` (title bar, help entry ``name``, an entry in
        View > Panels), placed by :meth:`place_tool_dock` (the :mod:`memorytalker_studio.tools` registry
        docks its dock tools here, as napari's ``add_dock_widget``)."""
        dock = self._add_dock(name, title, widget, help_key=name)
        self.place_tool_dock(dock)
        return dock

    def _build_actions(self) -> None:
        a, s = self.commands, self.session
        a.add("file.open_audio", "Open &Audio...", self.open_audio_dialog, keys="Ctrl+O")
        a.add("file.open_checkpoint", "Open &Checkpoint...", self.open_checkpoint_dialog,
              keys="Ctrl+Shift+O")
        a.add("file.open_template", "Open &Template...", self.open_template_dialog, keys="Ctrl+T")
        a.add("lipsync.open_alignment", "Open &Alignment...", self.open_alignment_dialog,
              tip="the clip's phone alignment (CLIP.phones.json, TextGrid, .lab) for the phone "
              "strip and the lip-sync check; one beside the clip opens with it")
        a.add("lipsync.align_transcript", "Align &Transcript...", self.align_transcript_dialog,
              tip="type what the clip says: pocketsphinx aligns it into phones with times")
        a.add("lipsync.content_head", "Phones from the &Content Head", self.lipsync.use_content_head,
              tip="forget the alignment or transcript: the model's own phone per frame")
        a["lipsync.open_alignment"].setIconText("alignment...")
        a["lipsync.align_transcript"].setIconText("transcript...")
        a["lipsync.content_head"].setIconText("content head")
        a.add("file.export", "&Export...", self.export_dialog, keys="Ctrl+E",
              tip="write the clip as shown: mp4, PNG frames, FaceFormer .npy, OBJ/PLY, "
              "internals .npz, ARKit curves (Live Link Face CSV, JSON), glTF .glb, run.json")
        a.add("file.screenshot", "Save 3D &Screenshot", self.save_screenshot, keys="P")
        a.add("file.window_screenshot", "Save &Window Screenshot", lambda: self.save_screenshot(window=True),
              keys="Ctrl+Shift+P")
        a.add("file.quit", "&Quit", self.close, keys="Ctrl+Q")
        a.add("transport.play", "Play/Pause", s.toggle_play, keys="Space")
        a.add("transport.stop", "Stop", s.stop)
        a.add("transport.back", "Step Back", lambda: s.step(-1), keys=("Left", ","))
        a.add("transport.forward", "Step Forward", lambda: s.step(1), keys=("Right", "."))
        a.add("transport.back10", "Back 10 Frames", lambda: s.step(-10), keys="Shift+Left")
        a.add("transport.forward10", "Forward 10 Frames", lambda: s.step(10), keys="Shift+Right")
        a.add("transport.home", "First Frame", s.home, keys="Home")
        a.add("transport.end", "Last Frame", s.end, keys="End")
        a.add("transport.loop", "Loop", s.set_loop, keys="L", checkable=True)
        a.add("transport.every_frame", "Play Every Frame", s.set_every_frame, keys="E",
              checkable=True, tip="show every frame (silent, may run slower than real time) "
              "instead of dropping frames to stay in real time")
        a.add("transport.loop_in", "Set Loop In", lambda: s.set_loop_in(), keys="[")
        a.add("transport.loop_out", "Set Loop Out", lambda: s.set_loop_out(), keys="]")
        a.add("style.generic", "Generic Memory", s.set_generic, keys="G", checkable=True,
              tip="stage-1 generic memory, no stylisation")
        a.add("style.closure", "Bilabial Closure", s.set_closure, keys="C", checkable=True,
              tip="seal the lips where the content head hears /m b p/ (the decode's closure step; "
              "off: the decoder's output as it is)")
        a["style.closure"].setChecked(True)
        a.add("style.reset", "Reset Overrides", s.reset_overrides, keys="R")
        group = QActionGroup(self)
        for i, (preset, title) in enumerate(((k, p.title) for k, p in CAMERA_PRESETS.items()), start=1):
            act = a.add(f"view.camera.{preset}", f"Camera: {title}",
                        lambda p=preset: self.set_camera(p), keys=str(i), checkable=False)
            act.setCheckable(True)
            group.addAction(act)
        a.add("view.wireframe", "Wireframe", lambda on: self.view.set_wireframe(on), keys="W",
              checkable=True)
        a.add("view.flat", "Flat Shading", lambda on: self.view.set_flat_shading(on), checkable=True)
        a.add("view.displacement", "Colour by Displacement", self.set_displacement, keys="D",
              checkable=True, tip="per-vertex |v - template| in mm")
        a.add("view.difference", "Colour by Difference to Predicted", self.set_difference,
              keys="F", checkable=True, tip="per-vertex |v - v_predicted| in mm: what the "
              "style overrides change")
        a["view.difference"].setIconText("difference on face")
        a.add("view.reset_layout", "Reset Layout", self.reset_layout,
              tip="put every panel back where it starts, sized for this window")
        a.add("view.lightkit", "Light Kit (5 lights, slower)",
              lambda on: self.view.set_lighting("light_kit" if on else DEFAULT_LIGHTING),
              checkable=True, tip="pyvista's five-light kit; the default is the export's "
              "two-light studio setup, faster in software GL")
        a.add("view.mel", "Mel Spectrogram", lambda on: self.waveform.set_mel(on), keys="M",
              checkable=True)
        for tool in TOOLS:                   # Tools > Compare, Slot Inspector, Speaker Map
            a.add(tool.action_id, tool.title, lambda t=tool: self.tools.open(t), keys=tool.keys,
                  tip=tool.tip)
        a.add("help.shortcuts", "Keyboard Shortcuts", self.show_shortcuts, keys=("?", "F1"))
        a.add("help.guide", "Panel &Guide", self.show_guide,
              tip="what every panel shows: the quantity in the model, its shape, how to read it")
        a.add("help.whats_this", "What's &This?", QWhatsThis.enterWhatsThisMode, keys="Shift+F1",
              tip="then click a panel to see what it shows")
        a.add("help.checkpoint", "&Checkpoint Info", self.show_checkpoint_info, keys="Ctrl+Shift+I",
              tip="variant, stage, epochs, validation LVE, training data of the loaded model")
        for aid, text in (("transport.home", "|\u25c0"), ("transport.back", "\u25c0 1"),
                          ("transport.play", "\u25b6"), ("transport.stop", "\u25a0"),
                          ("transport.forward", "1 \u25b6"), ("transport.end", "\u25b6|"),
                          ("transport.loop", "loop"), ("transport.every_frame", "every frame")):
            act = a[aid]
            act.setIconText(text)
            keys = ", ".join(k.toString(QKeySequence.SequenceFormat.NativeText) for k in act.shortcuts())
            act.setToolTip(f"{act.text()} ({keys})" if keys else act.text())

    def _build_menus(self) -> None:
        a = self.commands
        mb = self.menuBar()
        m = mb.addMenu("&File")
        for aid in ("file.open_audio", "file.open_checkpoint", "file.open_template",
                    "lipsync.open_alignment"):
            m.addAction(a[aid])
        self.recent_menu = m.addMenu("Open &Recent")
        m.addSeparator()
        for aid in self.live.menu_actions():
            m.addAction(a[aid])
        m.addSeparator()
        for aid in ("file.export", "file.screenshot", "file.window_screenshot"):
            m.addAction(a[aid])
        m.addSeparator()
        m.addAction(a["file.quit"])
        m = mb.addMenu("&Playback")
        for aid in ("transport.play", "transport.stop", "transport.back", "transport.forward",
                    "transport.back10", "transport.forward10", "transport.home", "transport.end"):
            m.addAction(a[aid])
        m.addSeparator()
        for aid in ("transport.loop", "transport.loop_in", "transport.loop_out",
                    "transport.every_frame"):
            m.addAction(a[aid])
        m = mb.addMenu("&Style")
        m.addAction(a["style.generic"])
        m.addAction(a["style.closure"])
        m.addAction(a["style.reset"])
        m = mb.addMenu("&View")
        for aid in a:
            if aid.startswith("view.camera."):
                m.addAction(a[aid])
        m.addSeparator()
        for aid in ("view.wireframe", "view.flat", "view.displacement", "view.difference",
                    "view.lightkit", "view.mel"):
            m.addAction(a[aid])
        m.addSeparator()
        panels = m.addMenu("Panels")
        for dock in self.docks.values():
            panels.addAction(dock.toggleViewAction())
        self.panels_menu = panels
        m.addAction(a["view.reset_layout"])
        m = mb.addMenu("&Tools")
        for tool in TOOLS:
            m.addAction(a[tool.action_id])
        m.addSeparator()
        for aid in ("lipsync.align_transcript", "lipsync.content_head"):
            m.addAction(a[aid])
        m = mb.addMenu("&Help")
        for aid in ("help.guide", "help.whats_this", "help.checkpoint", "help.shortcuts"):
            m.addAction(a[aid])
        self._rebuild_recent()

    # -- settings --------------------------------------------------------------------------
    def _setting(self, key: str, default: Any = None) -> Any:
        """A persisted setting, checked (:mod:`memorytalker_studio.settings`: a bad value -> default + log)."""
        return read_setting(self.settings, key, default)

    def _restore_settings(self) -> None:
        geo = self._setting("window/geometry")
        self._saved_size = None          # the size the saved layout was made for
        if geo is None or not self.restoreGeometry(geo):
            if geo is not None:
                log.warning("settings: window/geometry cannot be restored; using the default size")
            screen = self.screen() or QApplication.primaryScreen()
            free = screen.availableGeometry() if screen is not None else None
            self.resize(initial_size(free))           # the screen's size on a small screen
            if free is not None:
                self.move(free.topLeft())
        else:
            self._saved_size = self.size()
        # dock sizes are applied once the window has its real size (after show): restoring
        # them into the not yet shown window squeezes the 3D view
        self._pending_state = self._setting("window/state")
        self._default_layout_pending = True

        loop = self._setting("transport/loop")
        self.commands["transport.loop"].setChecked(loop)
        self.session.set_loop(loop)
        self.commands[f"view.camera.{self._setting('view/camera')}"].setChecked(True)
        if self._setting("view/mel"):
            self.commands["view.mel"].setChecked(True)
        if self._setting("view/displacement"):
            self.commands["view.displacement"].setChecked(True)
        if self.view.lighting == "light_kit":
            self.commands["view.lightkit"].setChecked(True)
        if self._setting("transport/every_frame"):
            self.commands["transport.every_frame"].setChecked(True)
        off = self._setting("transport/av_offset_ms")
        if off:
            self.session.set_av_offset(off)

    def _apply_default_layout(self) -> None:
        """Dock sizes for a first start (needs the real window size, so after show)."""
        apply_default_layout(self)

    def _set_corners(self) -> None:
        """The right column runs the full height: room for Style and its tab group (a saved
        layout carries its own corners, so a reset sets them again)."""
        self.setCorner(Qt.Corner.BottomRightCorner, Qt.DockWidgetArea.RightDockWidgetArea)
        self.setCorner(Qt.Corner.TopRightCorner, Qt.DockWidgetArea.RightDockWidgetArea)

    def reset_layout(self) -> None:
        """View > Reset Layout: every dock back in its place, sized for this window."""
        self._set_corners()
        areas = {"waveform": Qt.DockWidgetArea.BottomDockWidgetArea,
                 "keys": Qt.DockWidgetArea.BottomDockWidgetArea}
        for name in ("waveform", "keys", "style", "retrieved", "log"):
            dock = self.docks[name]
            dock.setFloating(False)
            self.addDockWidget(areas.get(name, Qt.DockWidgetArea.RightDockWidgetArea), dock)
            dock.show()
        self.splitDockWidget(self.docks["waveform"], self.docks["keys"], Qt.Orientation.Horizontal)
        self.tabifyDockWidget(self.docks["retrieved"], self.docks["log"])
        extra = [d for n, d in self.docks.items() if n not in ("waveform", "keys", "style",
                                                                "retrieved", "log")]
        for dock in extra:
            dock.setFloating(False)
            if dock.isVisible():
                self.tabifyDockWidget(self.docks["retrieved"], dock)
        self.docks["retrieved"].raise_()
        apply_default_layout(self)

    def showEvent(self, ev) -> None:  # noqa: N802
        super().showEvent(ev)
        if self._default_layout_pending:
            self._default_layout_pending = False
            if self.fit_screen:
                keep_on_screen(self)          # e.g. a geometry saved on a larger screen
            self._apply_layout()
            QTimer.singleShot(0, self._on_first_shown)

    def _on_first_shown(self) -> None:
        """After the first show, with the frame a window manager adds: inside the screen, and
        the layout again at the final size."""
        if self.fit_screen:
            keep_on_screen(self)
        self._apply_layout()
        self._shown_once = True

    def event(self, ev) -> bool:
        """A layout change (a model with more slot names, a tool dock) may raise the docks'
        minimums past the screen: fit the window again (:func:`memorytalker_studio.layout.fit_to_screen`)."""
        done = super().event(ev)
        if ev.type() == QEvent.Type.LayoutRequest and self._shown_once and not self._fit_pending:
            self._fit_pending = True
            QTimer.singleShot(0, self._fit_screen)
        return done

    def _fit_screen(self) -> None:
        self._fit_pending = False
        if shiboken6.isValid(self) and self.isVisible():
            unelide_tabs(self)
            if self.fit_screen:
                fit_to_screen(self)

    def _apply_layout(self) -> None:
        state = self._pending_state
        size = self.size()
        if state is not None and self.restoreState(state):
            need = self.minimumSizeHint()
            if need.width() <= size.width() and need.height() <= size.height():
                if size != self._saved_size:
                    # the docks keep their saved pixel sizes: in a window of another size
                    # (--size, another screen) that starves some panel; size them afresh
                    apply_default_layout(self)
                return
            # a layout saved in a larger window (or before a dock was added) whose docks
            # stack past this window: it would grow the window beyond the screen
            log.warning("settings: the saved layout needs %dx%d px, more than this %dx%d "
                        "window; using the default layout", need.width(), need.height(),
                        size.width(), size.height())
            self._pending_state = None
            self.reset_layout()
            lay = self.layout()
            if lay is not None:
                lay.activate()
            self.resize(size)
            return
        if state is not None:
            log.warning("settings: window/state is not a layout of this version; "
                        "using the default layout")
            self._pending_state = None
        self._apply_default_layout()

    def save_settings(self) -> None:
        s = self.settings
        s.setValue("window/geometry", self.saveGeometry())
        s.setValue("window/state", self.saveState())
        s.setValue("transport/loop", bool(self.session.loop))
        s.setValue("transport/av_offset_ms", float(self.session.av_offset_ms))
        s.setValue("transport/every_frame", bool(self.session.every_frame))
        s.setValue("view/camera", self.view.camera)
        s.setValue("view/mel", self.commands["view.mel"].isChecked())
        s.setValue("view/displacement", self.commands["view.displacement"].isChecked())
        s.setValue("view/lightkit", self.view.lighting == "light_kit")
        s.sync()
        if s.status() != QSettings.Status.NoError or not s.isWritable():
            log.warning("%s", self.settings_problem())

    def settings_problem(self) -> str | None:
        """Why the settings cannot be saved (a read-only file or folder, a folder where the
        file goes), or None when they can."""
        s = self.settings
        if s.isWritable() and s.status() == QSettings.Status.NoError:
            return None
        where = s.fileName()
        why = "a folder is in its place" if Path(where).is_dir() else "it is read-only"
        return (f"settings cannot be saved to {where} ({why}): the window layout, folders and "
                "options set now are lost when the studio closes")

    def _last_dir(self, kind: str) -> str:
        return folder_setting(self.settings, kind)

    def _remember(self, kind: str, path: Path) -> None:
        self.settings.setValue(f"folders/{kind}", str(Path(path).resolve().parent))
        recent = [p for p in self._recent() if p != str(Path(path).resolve())]
        recent.insert(0, str(Path(path).resolve()))
        self.settings.setValue("recent", recent[:MAX_RECENT])
        self._rebuild_recent()

    def _recent(self) -> list[str]:
        return self._setting("recent")

    def _rebuild_recent(self) -> None:
        self.recent_menu.clear()
        items = self._recent()
        for p in items:
            act = self.recent_menu.addAction(p)
            act.triggered.connect(lambda _c=False, p=p: self.open_path(p))
        self.recent_menu.setEnabled(bool(items))

    # -- opening files ---------------------------------------------------------------------
    @staticmethod
    def file_kind(path: str | Path) -> str | None:
        """"checkpoint", "release" (.pth), "template", "audio" or None, by the suffix."""
        suffix = Path(path).suffix.lower()
        if suffix == CHECKPOINT_SUFFIX:
            return "checkpoint"
        if suffix == RELEASE_SUFFIX:
            return "release"
        if suffix in TEMPLATE_SUFFIXES:
            return "template"
        if suffix in AUDIO_SUFFIXES or suffix in FALLBACK_AUDIO_SUFFIXES:
            return "audio"
        return None

    def open_path(self, path: str | Path) -> None:
        """Open a file by its kind: audio, checkpoint (.safetensors), release checkpoint (.pth,
        asks for its dataset and template) or template; anything else is tried as audio."""
        p = Path(path)
        kind = self.file_kind(p)
        if kind == "checkpoint":
            self._remember("checkpoint", p)
            self.session.open_checkpoint(p)
        elif kind == "release":
            self._remember("checkpoint", p)
            self.open_release_checkpoint(p)
        elif kind == "template":
            self._remember("template", p)
            self.session.open_template(p)
        else:
            if kind == "audio":
                self._remember("audio", p)
            self.session.open_audio(p)

    def open_audio_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open audio", self._last_dir("audio"), AUDIO_FILTER)
        if path:
            self._remember("audio", Path(path))
            self.session.open_audio(path)

    def open_checkpoint_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open checkpoint", self._last_dir("checkpoint"),
                                              CHECKPOINT_FILTER)
        if path:
            self.open_path(path)

    def open_release_checkpoint(self, path: str | Path, template: str | Path | None = None) -> bool:
        """Ask for the dataset and template of a release ``.pth`` (:class:`ImportReleaseDialog`),
        then convert and open it in the worker. Returns False when the dialog was cancelled."""
        dlg = ImportReleaseDialog(path, self, template=template, start_dir=self._last_dir("template"))
        self.import_dialog = dlg                 # tests drive it
        if self.dialogs_enabled and dlg.exec() != QDialog.DialogCode.Accepted:
            return False
        self.session.import_release(path, **dlg.values())
        return True

    def open_alignment_dialog(self) -> None:
        """File > Open Alignment: the phones of the open clip from an aligner's file."""
        if self.session.audio is None:
            self._on_error("open an audio clip before its alignment")
            return
        path, _ = QFileDialog.getOpenFileName(self, "Open phone alignment", self._last_dir("audio"),
                                              ALIGNMENT_FILTER)
        if path:
            self.lipsync.open_alignment(path)

    def align_transcript_dialog(self) -> None:
        """Tools > Align Transcript: what the clip says, aligned into phones by pocketsphinx."""
        if self.session.audio is None:
            self._on_error("open an audio clip before aligning its transcript")
            return
        text, ok = QInputDialog.getMultiLineText(self, "Align transcript",
                                                 "What the clip says (words; numbers as words):")
        if ok and text.strip():
            self.lipsync.align_transcript(text)

    def open_template_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open template", self._last_dir("template"),
                                              TEMPLATE_FILTER)
        if path:
            self._remember("template", Path(path))
            self.session.open_template(path)

    def dragEnterEvent(self, ev) -> None:  # noqa: N802
        if ev.mimeData().hasUrls() and any(u.isLocalFile() for u in ev.mimeData().urls()):
            ev.acceptProposedAction()

    def dropEvent(self, ev) -> None:  # noqa: N802
        self.open_paths([u.toLocalFile() for u in ev.mimeData().urls() if u.isLocalFile()])
        ev.acceptProposedAction()

    def open_paths(self, paths: list[str | Path]) -> None:
        """Open several files at once (a drop): at most one checkpoint (or release .pth),
        template and audio clip, in that order. A file of no known kind is refused by name (it never replaces
        the good ones), extra files of a kind are named in the status bar."""
        kinds: dict[str, list[Path]] = {"model": [], "template": [], "audio": []}
        unknown: list[Path] = []
        folders: list[Path] = []
        for p in map(Path, paths):
            if p.is_dir():
                folders.append(p)
                continue
            kind = self.file_kind(p)
            kind = "model" if kind in ("checkpoint", "release") else kind
            (kinds[kind] if kind else unknown).append(p)
        ignored = [p.name for group in kinds.values() for p in group[1:]]
        for group in kinds.values():
            if group:
                self.open_path(group[0])
        if folders:
            self._on_error(f"cannot open {', '.join(p.name for p in folders)}: "
                           f"{'it is a folder' if len(folders) == 1 else 'they are folders'}; "
                           "open the files in it (an audio clip, a checkpoint or a template)")
        if unknown:
            self._on_error(f"cannot open {', '.join(p.name for p in unknown)}: not an audio file "
                           f"({', '.join(AUDIO_SUFFIXES)}), checkpoint ({CHECKPOINT_SUFFIX}) or "
                           f"template ({', '.join(TEMPLATE_SUFFIXES)})")
        if ignored:
            self.statusBar().showMessage(f"one file of each kind at a time: ignored "
                                         f"{', '.join(ignored)}", 10000)
            log.warning("drop: ignored %s (one file of each kind at a time)", ", ".join(ignored))

    # -- view commands ---------------------------------------------------------------------
    def set_camera(self, preset: str) -> None:
        self.view.set_camera(preset)
        self.commands[f"view.camera.{preset}"].setChecked(True)
        self.settings.setValue("view/camera", preset)

    def set_displacement(self, on: bool) -> None:
        if on:
            self._uncheck("view.difference")
        self.view.set_displacement(on)

    def set_difference(self, on: bool) -> None:
        """F: colour the face by its distance to the model's prediction (mm)."""
        if on:
            self._uncheck("view.displacement")
        self.view.set_difference(on)

    def _uncheck(self, aid: str) -> None:
        act = self.commands[aid]
        if act.isChecked():
            act.blockSignals(True)
            act.setChecked(False)
            act.blockSignals(False)

    def save_screenshot(self, path: str | Path | None = None, window: bool = False) -> Path:
        """P: the 3D view as PNG (``window``: the whole window) into the screenshot folder."""
        if path is None:
            folder = Path(self._setting("folders/screenshot", str(Path.cwd())))
            stem = Path(self.session.audio_path).stem if self.session.audio_path else "studio"
            path = folder / f"{stem}_f{self.session.frame:04d}{'_window' if window else ''}.png"
        path = Path(path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            if window:
                ok = self.grab().save(str(path))
                if not ok:
                    raise OSError("could not write the image")
            else:
                self.view.screenshot(str(path))
        except OSError as err:
            self._on_error(f"{path}: cannot save the screenshot ({err})")
            return path
        self.statusBar().showMessage(f"saved {path}", 6000)
        log.info("screenshot %s", path)
        return path

    def export_dialog(self) -> None:
        if self.session.result is None:
            self._on_error("nothing to export: open a checkpoint and an audio clip first")
            return
        dlg = ExportDialog(self.session, self, folder=self._last_dir("export"),
                           camera=self.view.camera)
        dlg.exec()
        if dlg.output_path is not None:
            self.settings.setValue("folders/export", str(Path(dlg.output_path).parent))

    def show_guide(self) -> None:
        """Help > Panel Guide: every panel's help text."""
        dlg = PanelGuide(self)
        self._guide_dialog = dlg
        dlg.show()

    def show_checkpoint_info(self) -> None:
        """Help > Checkpoint Info: the loaded checkpoint's facts and this clip's motion check."""
        if self.session.engine is None:
            self._on_error("no checkpoint loaded: use File > Open Checkpoint")
            return
        dlg = CheckpointInfoDialog(self.session, self)
        self._checkpoint_dialog = dlg
        dlg.show()

    def show_shortcuts(self) -> None:
        dlg = QDialog(self)
        dlg.setWindowTitle("Keyboard shortcuts")
        rows = [r for r in self.commands.shortcut_table() if r[2]]
        table = QTableWidget(len(rows), 2, dlg)
        table.setHorizontalHeaderLabels(["command", "keys"])
        for i, (_id, title, keys) in enumerate(rows):
            table.setItem(i, 0, QTableWidgetItem(title))
            table.setItem(i, 1, QTableWidgetItem(keys))
        table.resizeColumnsToContents()
        table.horizontalHeader().setStretchLastSection(True)     # no empty third of the table
        table.verticalHeader().setVisible(False)
        lay = QVBoxLayout(dlg)
        lay.addWidget(table)
        dlg.resize(420, 560)
        self._shortcut_dialog = dlg
        dlg.show()

    # -- session events --------------------------------------------------------------------
    def _tick(self) -> None:
        self.session.tick()

    def _on_frame(self, frame: int) -> None:
        if self._first_frame_t is None and self.session.result is not None:
            self._first_frame_t = time.perf_counter()
        if self.session.playing:
            self._fps_frames += 1
            now = time.perf_counter()
            if now - self._fps_t0 >= 1.0:
                self.measured_fps = self._fps_frames / (now - self._fps_t0)
                self.fps_label.setText(f"{self.measured_fps:.0f} fps")
                self._fps_frames, self._fps_t0 = 0, now

    def _on_playing(self, playing: bool) -> None:
        self.commands["transport.play"].setIconText("\u275a\u275a" if playing else "\u25b6")
        if playing:
            self._fps_frames, self._fps_t0 = 0, time.perf_counter()
            self.timer.start()
        else:
            self.timer.stop()
            self.fps_label.setText("")

    def _on_loop(self, state) -> None:
        loop = bool(state[0])
        act = self.commands["transport.loop"]
        if act.isChecked() != loop:
            act.blockSignals(True)
            act.setChecked(loop)
            act.blockSignals(False)

    def _on_busy(self, state) -> None:
        """The job's label ("opening the checkpoint...") while the status bar has nothing
        else to say; a message shown meanwhile ("ignored 3 files", "take opened as a clip")
        is neither covered by it nor cleared when the job ends."""
        busy, label = state
        bar = self.statusBar()
        if busy and label:
            self._busy_label = label
            if not bar.currentMessage() or bar.currentMessage() == self._busy_message:
                self._busy_message = label + "..."
                bar.showMessage(self._busy_message)
        elif not busy:
            if self._busy_message and bar.currentMessage() == self._busy_message:
                bar.clearMessage()
            self._busy_message = ""
            self._busy_label = ""
            self._refresh_status()
        self._show_load_progress()

    def _on_engine(self, _engine) -> None:
        """Another model: no panel keeps a read-out of the last one in its title bar."""
        for dock in self.docks.values():
            bar = dock.titleBarWidget()
            if hasattr(bar, "set_readout"):
                bar.set_readout("")
        self._refresh_status()

    def _on_result(self, _result) -> None:
        self._refresh_status()
        self._show_load_progress()

    def _show_load_progress(self) -> None:
        """While a job runs, a bar in the status bar: how much of a long clip is encoded
        (its first frames play while the rest loads), else a busy bar."""
        s = self.session
        feats = s.features
        if not self._busy_label:
            self.load_bar.setVisible(False)
            self._fit_status()
            return
        if feats is not None and not feats.complete and feats.total_frames:
            fps = float(s.fps)
            self.load_bar.setRange(0, int(feats.total_frames))
            self.load_bar.setValue(int(feats.n_frames))
            self.load_bar.setFormat(f"{feats.n_frames / fps:.0f} of {feats.total_frames / fps:.0f} s encoded")
            self.load_bar.setToolTip(f"{self._busy_label}: the first {feats.n_frames / fps:.0f} s "
                                     "play while the rest encodes")
        else:
            self.load_bar.setRange(0, 0)                     # busy, no fraction known
            self.load_bar.setToolTip(self._busy_label)
        self.load_bar.setVisible(True)
        self._fit_status()

    def _fit_status(self) -> None:
        """The status bar's message is never cut ("loadi"): the model/clip facts beside it
        (elided, whole in their tooltip) give way to it."""
        bar = self.statusBar()
        msg = bar.currentMessage()
        if not msg:
            self.status_label.setMaximumWidth(16777215)
            return
        others = sum(w.width() + 6 for w in (self.load_bar, self.live.label, self.motion_label,
                                              self.fps_label) if w.isVisible())
        room = bar.width() - bar.fontMetrics().horizontalAdvance(msg) - others - 40
        self.status_label.setMaximumWidth(max(self.status_label.minimumSizeHint().width(), room))

    def resizeEvent(self, ev) -> None:  # noqa: N802
        super().resizeEvent(ev)
        self._fit_status()

    def _on_status(self, msg: str) -> None:
        self.statusBar().showMessage(str(msg), 8000)

    def _on_error(self, msg: str) -> None:
        self.errors.append(str(msg))
        self.statusBar().showMessage(f"error: {msg}", 10000)
        if self.dialogs_enabled:
            QMessageBox.critical(self, "MemoryTalker Studio", str(msg))
        else:
            log.error("%s", msg)

    def _refresh_status(self) -> None:
        ov = self.session.overrides
        g = self.commands["style.generic"]
        if g.isChecked() != ov.generic:
            g.blockSignals(True)
            g.setChecked(ov.generic)
            g.blockSignals(False)
        c = self.commands["style.closure"]
        if c.isChecked() != (ov.closure == "auto"):
            c.blockSignals(True)
            c.setChecked(ov.closure == "auto")
            c.blockSignals(False)
        engine = self.session.engine
        c.setEnabled(engine is None or engine.closure("auto") is not None)
        self.status_label.setText(self.session.status_text())
        warning = getattr(self.session, "motion_warning", None)
        # its first clause, less the bracket (the whole line is the tooltip and in Help >
        # Checkpoint Info): the full line pushed the status bar's own text off the window
        self.motion_label.setText(warning.split(";")[0].split(" (")[0] if warning else "")
        self.motion_label.setToolTip((warning + "  (Help > Checkpoint Info)") if warning else "")
        self.motion_label.setVisible(bool(warning))

    # -- shutdown --------------------------------------------------------------------------
    def running_exports(self) -> list:
        """The export dialogs (main window's and comparison's) whose export is still running."""
        return [d for d in self.findChildren(ExportDialog) if d.running]

    def request_quit(self, signum: int | None = None) -> None:
        """Quit without asking (SIGTERM, Ctrl+C in the terminal): running exports are
        cancelled and their partial output removed, settings are saved; the process exits
        with 128 + the signal number."""
        self._quitting = True
        self.exit_status = 128 + int(signum) if signum else 0
        log.warning("%s: quitting", signal_name(signum) if signum else "quit requested")
        self.close()
        app = QApplication.instance()
        if app is not None:
            app.exit(self.exit_status)

    def closeEvent(self, ev) -> None:  # noqa: N802
        exports = self.running_exports()
        if exports and self.dialogs_enabled and not self._quitting:
            answer = QMessageBox.question(
                self, "MemoryTalker Studio",
                f"{len(exports)} export(s) still running: {', '.join(d.target for d in exports)}.\n"
                "Cancel them and quit? (the partial files are removed)",
                QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
                QMessageBox.StandardButton.No)
            if answer != QMessageBox.StandardButton.Yes:
                ev.ignore()
                return
        self.hide()                          # gone at once; the waits below are not a freeze
        for dlg in exports:
            dlg.cancel_and_wait()
        self.tools.shutdown()                # a tool window must not paint closed views
        self.timer.stop()
        self.live.shutdown()
        self.arkit_panel.detach()
        self.lipsync.detach()
        self.save_settings()
        self.session.close()
        _application().removeEventFilter(self._space)
        self.log_panel.detach()
        self.view.close_view()
        if hasattr(self.runner, "shutdown"):     # QtRunner: its threads end before the window
            self.runner.shutdown(2000)
        super().closeEvent(ev)
