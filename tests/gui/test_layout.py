"""The layout never collapses: at 1280x800, 1600x1000 and 1920x1080, with every tool open,
the window keeps its size, every plot keeps a readable data area, nothing is clipped, and
a screenshot of every panel is written (to $MEMORYTALKER_SCREENSHOTS when set, else the
test's temporary folder) to be looked at."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.gui.helpers import open_window, wait_idle
from tests.helpers import write_tone

pytestmark = pytest.mark.gui

SIZES = [(1280, 800), (1600, 1000), (1920, 1080)]


VOICE = {"amp": 0.25, "envelope": (0.55, 0.45), "noise": 0.01}   # tests.helpers.tone's voice here


def plots_of(widget):
    """(name, PlotItem, GraphicsView) of every visible pyqtgraph plot inside ``widget``."""
    import pyqtgraph as pg

    out = []
    for view in widget.findChildren(pg.GraphicsView):
        if not view.isVisible() or view.viewport().visibleRegion().isEmpty():  # hidden, a tab behind
            continue
        for item in view.scene().items():
            if isinstance(item, pg.PlotItem) and not isinstance(item, pg.ColorBarItem) \
                    and item.isVisible():
                title = getattr(item, "_mt_title", (item.titleLabel.text,))[0]
                out.append((title or type(view).__name__, item, view))
    return out


def overprinted_ticks(plot) -> list[str]:
    """The tick labels of ``plot``'s visible axes that overlap a neighbour (e.g. "0.20.40.6"
    on a 50 px wide axis), as pyqtgraph lays them out."""
    from PySide6.QtGui import QImage, QPainter

    out = []
    image = QImage(8, 8, QImage.Format.Format_ARGB32)
    painter = QPainter(image)
    try:
        for side in ("bottom", "top", "left", "right"):
            axis = plot.getAxis(side)
            if not axis.isVisible() or not axis.style.get("showValues", True):
                continue
            specs = axis.generateDrawSpecs(painter)
            texts = [] if specs is None else [(r, t) for r, _flags, t in specs[2]]
            for i, (r, t) in enumerate(texts):
                for r2, t2 in texts[i + 1:]:
                    if r.intersects(r2):
                        out.append(f"{side}: {t!r} on {t2!r}")
    finally:
        painter.end()
    return out


def check_readable(widget, where: str) -> int:
    """Every plot's data area at least MIN_VIEW_HEIGHT x 60 px, every plot layout inside its
    view (nothing clipped), no tick label printed over another; returns the number of plots
    checked."""
    from memorytalker_studio.plotkit import MIN_VIEW_HEIGHT

    found = plots_of(widget)
    for name, plot, view in found:
        bad = overprinted_ticks(plot)
        assert not bad, f"{where}: {name!r} tick labels overprint: {bad}"
        vb = plot.getViewBox()
        assert vb.height() >= MIN_VIEW_HEIGHT, f"{where}: {name!r} data area {vb.height():.0f} px tall"
        assert vb.width() >= 60, f"{where}: {name!r} data area {vb.width():.0f} px wide"
        central = view.centralWidget if hasattr(view, "centralWidget") else None
        if central is not None:
            g = central.geometry()
            assert g.width() <= view.viewport().width() + 1 and g.height() <= view.viewport().height() + 1, \
                f"{where}: {name!r} clipped ({g.width():.0f}x{g.height():.0f} in " \
                f"{view.viewport().width()}x{view.viewport().height()})"
    return len(found)


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    d = os.environ.get("MEMORYTALKER_SCREENSHOTS")
    path = Path(d) if d else tmp_path_factory.mktemp("screenshots")
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.mark.parametrize("size", SIZES, ids=[f"{w}x{h}" for w, h in SIZES])
@pytest.mark.slow
def test_every_panel_readable_with_every_tool_open(qtbot, gui_assets, settings, errors, shots,
                                                   tmp_path, size):
    from PySide6.QtWidgets import QApplication

    from memorytalker_studio.tools import COMPARE, INSPECTOR, SPEAKER_MAP

    win = open_window(qtbot, gui_assets, settings, size)
    s = win.session
    w, h = size
    tag = f"{w}x{h}"
    try:
        s.seek(min(20, s.n_frames - 1))
        win.commands.trigger("tools.inspector")
        qtbot.waitUntil(lambda: win.tools[INSPECTOR].idle and win.tools[INSPECTOR].alone is not None, timeout=60000)
        win.commands.trigger("tools.compare")
        cw = win.tools[COMPARE]
        cw.add_audio(write_tone(tmp_path / "B_sentence01.wav", 1.2, 230.0, seed=2, **VOICE))
        qtbot.waitUntil(lambda: len(cw.panes) == 2 and cw.idle, timeout=60000)
        win.commands.trigger("tools.speaker_map")
        sm = win.tools[SPEAKER_MAP]
        clips = tmp_path / "clips"
        clips.mkdir()
        for i, name in enumerate(("A_sentence01", "A_sentence02", "B_sentence01", "B_sentence02")):
            write_tone(clips / f"{name}.wav", 0.6, 120.0 if name[0] == "A" else 260.0, seed=i, **VOICE)
        with qtbot.waitSignal(sm.finished, timeout=60000):
            sm.compute(clips)
        qtbot.wait(300)

        # the window keeps its size: no panel's minimum pushes it past the screen
        assert (win.width(), win.height()) == size
        assert win.view.width() >= 320 and win.view.height() >= 240
        # the tools fit the main window
        for tool in (cw, sm):
            assert tool.width() <= w and tool.height() <= h
        # every dock, each tab raised in turn: readable plots, a screenshot
        groups = [["waveform"], ["keys"], ["style"], ["retrieved", "log", "arkit", "lipsync", "inspector"]]
        assert {d for g in groups for d in g} == set(win.docks)
        for name in groups[-1]:
            win.docks[name].raise_()
            qtbot.wait(150)
            QApplication.processEvents()
            win.view.plotter.render()
            for dock_name, dock in win.docks.items():
                if not dock.visibleRegion().isEmpty():
                    assert dock.height() >= 60, (tag, dock_name)
            n = check_readable(win, f"{tag} main window, {name} tab")
            assert n >= 8 + {"inspector": 2, "retrieved": 3, "arkit": 1}.get(name, 0)
            win.grab().save(str(shots / f"main_{tag}_{name}.png"))
        assert check_readable(cw, f"{tag} compare") >= 3
        cw.grab().save(str(shots / f"compare_{tag}.png"))
        assert check_readable(sm, f"{tag} speaker map") == 2
        sm.grab().save(str(shots / f"speaker_map_{tag}.png"))
        for png in shots.glob(f"*_{tag}*.png"):
            assert png.stat().st_size > 10_000
    finally:
        win.close()


def test_a_saved_layout_too_tall_for_the_window_falls_back_to_the_default(qtbot, gui_assets,
                                                                            settings, errors):
    """A layout saved in a big window, or by a version whose bottom docks owned the
    bottom-right corner, with the log and ARKit docks stacked in the right column: reopened
    at 1280x800 it would need ~1070 px and grow the window past a laptop's screen. The
    studio keeps the window's size and lays the docks out as on a first start."""
    from PySide6.QtCore import Qt

    win = open_window(qtbot, gui_assets, settings, (1600, 1050))
    try:
        win.setCorner(Qt.Corner.BottomRightCorner, Qt.DockWidgetArea.BottomDockWidgetArea)
        for name in ("log", "arkit", "lipsync"):
            win.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, win.docks[name])
            win.docks[name].show()
        qtbot.wait(100)
        assert win.minimumSizeHint().height() > 800        # this layout cannot fit 1280x800
        win.save_settings()
    finally:
        win.close()

    win = open_window(qtbot, gui_assets, settings, (1280, 800))
    try:
        qtbot.wait(300)
        assert (win.width(), win.height()) == (1280, 800)
        assert win.corner(Qt.Corner.BottomRightCorner) == Qt.DockWidgetArea.RightDockWidgetArea
        assert set(win.tabifiedDockWidgets(win.docks["retrieved"])) >= {win.docks["log"],
                                                                         win.docks["arkit"]}
        assert check_readable(win, "1280x800 after a too-tall saved layout") >= 8
    finally:
        win.close()


@pytest.mark.slow
def test_a_layout_saved_at_another_size_is_sized_afresh(qtbot, gui_assets, settings, errors):
    """Docks keep their saved pixel sizes: a layout saved at 1280x800 and reopened at
    1600x1000 (``--size``) gave the waveform 640 px and the key addresses 280. The studio
    keeps the saved arrangement but sizes the docks for the new window."""
    from PySide6.QtCore import Qt

    win = open_window(qtbot, gui_assets, settings, (1280, 800))
    try:
        d = win.docks
        win.resizeDocks([d["waveform"], d["keys"]], [700, 200], Qt.Orientation.Horizontal)
        qtbot.wait(100)
        assert d["waveform"].width() > 2 * d["keys"].width()
        win.save_settings()
    finally:
        win.close()
    win = open_window(qtbot, gui_assets, settings, (1600, 1000))
    try:
        qtbot.wait(300)
        d = win.docks
        assert (win.width(), win.height()) == (1600, 1000)
        assert d["keys"].width() > d["waveform"].width()         # the default: keys 62 %
        assert check_readable(win, "1600x1000 after a layout saved at 1280x800") >= 8
    finally:
        win.close()

    win = open_window(qtbot, gui_assets, settings, (1600, 1000))   # saved at this size: kept
    try:
        d = win.docks
        win.resizeDocks([d["waveform"], d["keys"]], [900, 300], Qt.Orientation.Horizontal)
        qtbot.wait(100)
        wave = d["waveform"].width()
        win.save_settings()
    finally:
        win.close()
    win = open_window(qtbot, gui_assets, settings, (1600, 1000))
    try:
        qtbot.wait(300)
        assert abs(win.docks["waveform"].width() - wave) <= 8
    finally:
        win.close()


SCREENS = [(1024, 600), (1280, 800), (1920, 1080)]


@pytest.mark.parametrize("screen", SCREENS, ids=[f"{w}x{h}" for w, h in SCREENS])
def test_the_window_opens_inside_the_screen(qtbot, gui_assets, settings, errors, shots,
                                            monkeypatch, screen):
    """No size asked for: the window opens at 1600x1000 or the screen's free area, whichever
    is smaller (it opened at 1600x1000 on a 1024x600 screen: transport, panels and status bar
    off it); every control lies on the screen and is not cut, every plot stays readable, and
    the 3D view keeps 320x240 (the docks tab into the right column when they do not fit)."""
    import pyvista as pv
    from PySide6.QtCore import QRect
    from PySide6.QtGui import QScreen

    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.session import Session
    from memorytalker_studio.layout import off_screen_controls
    from memorytalker_studio.runner import QtRunner
    from memorytalker_studio.window import MainWindow

    w, h = screen
    monkeypatch.setattr(QScreen, "availableGeometry", lambda self: QRect(0, 0, w, h))
    pv.global_theme.multi_samples = 0
    runner = QtRunner()
    win = MainWindow(Session(runner, TimerClock()), settings=settings)
    win.runner = runner
    qtbot.addWidget(win)
    win.show()
    qtbot.waitExposed(win)
    try:
        win.session.open_checkpoint(gui_assets["ckpt"])
        win.session.open_audio(gui_assets["clip"])
        qtbot.waitUntil(lambda: win.session.result is not None, timeout=60000)
        wait_idle(qtbot, win)
        qtbot.wait(300)
        assert (win.width(), win.height()) == (min(1600, w), min(1000, h))
        assert QRect(0, 0, w, h).contains(win.frameGeometry())
        need = win.minimumSizeHint()
        assert need.width() <= w and need.height() <= h, need
        assert win.view.width() >= 320 and win.view.height() >= 240
        for name, dock in win.docks.items():               # each tab raised in turn
            dock.raise_()
            qtbot.wait(100)
            assert off_screen_controls(win) == [], name
            # no plots in the log and lip-sync docks
            assert check_readable(win, f"{w}x{h} screen, {name} raised") >= (name not in ("log", "lipsync"))
            win.grab().save(str(shots / f"screen_{w}x{h}_{name}.png"))
        tabbed = win.docks["style"] in win.tabifiedDockWidgets(win.docks["retrieved"])
        assert tabbed == (h < 800)                        # only where the column has no room
        assert win.transport.slider.width() >= win.transport.SLIDER_MIN
    finally:
        win.close()


def test_a_window_saved_on_a_larger_screen_is_kept_on_this_one(qtbot, gui_assets, settings,
                                                               errors, monkeypatch):
    from PySide6.QtCore import QRect
    from PySide6.QtGui import QScreen

    win = open_window(qtbot, gui_assets, settings, (1600, 1000))
    win.save_settings()
    win.close()
    monkeypatch.setattr(QScreen, "availableGeometry", lambda self: QRect(0, 0, 1280, 800))
    from memorytalker_studio.window import MainWindow

    win = MainWindow(settings=settings)
    qtbot.addWidget(win)
    win.show()
    qtbot.waitExposed(win)
    try:
        qtbot.wait(300)
        assert win.width() <= 1280 and win.height() <= 800
        assert QRect(0, 0, 1280, 800).contains(win.frameGeometry())
    finally:
        win.close()


def test_a_long_message_is_not_cut_and_loading_shows_progress(qtbot, gui_assets, settings,
                                                              errors, tmp_path):
    """The status bar's facts give way to a message ("loadi" was all of "loading ...");
    while a clip loads a bar shows how much of it is encoded."""
    from PySide6.QtWidgets import QStatusBar

    win = open_window(qtbot, gui_assets, settings, (1024, 600))
    try:
        bar: QStatusBar = win.statusBar()
        msg = "loading a_clip_with_a_long_name_of_a_researchers_folder_0123456789.wav..."
        bar.clearMessage()               # another message is not covered by a job's label
        win._on_busy((True, msg[:-3]))
        qtbot.wait(100)
        assert bar.currentMessage() == msg and win.load_bar.isVisible()
        room = bar.width() - sum(w.width() for w in (win.load_bar, win.status_label, win.fps_label,
                                                     win.live.label, win.motion_label) if w.isVisible())
        assert room >= bar.fontMetrics().horizontalAdvance(msg)
        win._on_busy((False, ""))
        qtbot.wait(50)
        assert not win.load_bar.isVisible()
        assert win.status_label.maximumWidth() > 10000            # the whole width again
    finally:
        win.close()


def _tab_stops(qtbot, win, limit: int = 400) -> list:
    """The widgets Tab visits from the 3D view, one cycle."""
    from PySide6.QtCore import Qt
    from PySide6.QtWidgets import QApplication

    win.activateWindow()
    win.view.setFocus(Qt.FocusReason.TabFocusReason)
    qtbot.waitUntil(lambda: QApplication.focusWidget() is not None, timeout=5000)
    first = QApplication.focusWidget()
    seen = []
    for _ in range(limit):
        qtbot.keyClick(QApplication.focusWidget(), Qt.Key.Key_Tab)
        w = QApplication.focusWidget()
        if w is first or w in seen:
            break
        seen.append(w)
    return seen


def test_tab_reaches_every_control_with_a_name(qtbot, window):
    """Tab cycled 12 stops and never reached a button or a combo box; now it reaches the
    transport buttons, slider, speed, the Style panel's slot selector and Generic / Reset
    buttons, the waveform's boxes and every panel's help, each with an accessible name;
    a click still leaves the focus where it was (the shortcuts keep working) and Space on a
    button that Tab reached presses it."""
    from PySide6.QtCore import Qt
    from PySide6.QtWidgets import QAbstractButton, QApplication, QComboBox

    stops = _tab_stops(qtbot, window)
    t, st, wf = window.transport, window.style_panel, window.waveform
    wanted = [b for b in t.findChildren(QAbstractButton)] + [t.slider, t.speed, st.slot_combo,
              st.generic_btn, st.reset_btn, st.predicted_btn, st.clear_slot_btn, st.scale_slider,
              wf.mel_box, wf.follow_box, wf.all_btn]
    missing = [f"{type(w).__name__} {w.accessibleName()!r}" for w in wanted if w not in stops]
    assert not missing, missing
    assert len(stops) > 40
    unnamed = [type(w).__name__ for w in stops
               if isinstance(w, (QAbstractButton, QComboBox)) and not (w.accessibleName() or w.text()
                                                                      if hasattr(w, "text") else w.accessibleName())]
    assert not unnamed, unnamed
    loop = next(b for b in t.findChildren(QAbstractButton) if b.defaultAction() is window.commands["transport.loop"])
    before = window.commands["transport.loop"].isChecked()
    qtbot.mouseClick(loop, Qt.MouseButton.LeftButton)                 # a click: no focus taken
    assert QApplication.focusWidget() is not loop
    assert window.commands["transport.loop"].isChecked() != before
    loop.setFocus(Qt.FocusReason.TabFocusReason)
    playing = window.session.playing
    qtbot.keyClick(loop, Qt.Key.Key_Space)                            # pressed, not play/pause
    assert window.commands["transport.loop"].isChecked() == before
    assert window.session.playing == playing
    window.view.setFocus()
    qtbot.keyClick(window.view, Qt.Key.Key_Space)                     # elsewhere: play/pause
    assert window.session.playing != playing
    window.session.pause()


@pytest.mark.slow
def test_the_real_studio_at_200_percent_scaling_fits_the_screen(gui_assets, tmp_path):
    """QT_SCALE_FACTOR=2 on the 1920x1080 test screen is a 960x540 screen to Qt: the real
    binary opens inside it (transport, panels and status bar were off screen) and names no
    control off screen in its --screenshot report."""
    import re
    import subprocess
    import sys

    from PIL import Image

    shot = tmp_path / "scaled.png"
    env = {**os.environ, "QT_QPA_PLATFORM": "xcb", "QT_SCALE_FACTOR": "2",
           "XDG_CONFIG_HOME": str(tmp_path / "xdg")}
    proc = subprocess.run([sys.executable, "-m", "memorytalker_studio.main", str(gui_assets["clip"]), "--checkpoint",
                           str(gui_assets["ckpt"]), "--screenshot", str(shot)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    m = re.search(r"window (\d+)x(\d+) on a (\d+)x(\d+) screen", proc.stderr)
    assert m, proc.stderr[-2000:]
    w, h, sw, sh = map(int, m.groups())
    assert (sw, sh) == (960, 540) and (w, h) == (960, 540)
    assert "off screen:" not in proc.stderr, proc.stderr[-3000:]
    assert Image.open(shot).size == (1920, 1080)                 # device pixels
