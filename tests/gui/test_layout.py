"""The layout never collapses: at 1280x800, 1600x1000 and 1920x1080, with every tool open,
the window keeps its size, every plot keeps a readable data area, nothing is clipped, and
a screenshot of every panel is written (to $MEMORYTALKER_SCREENSHOTS when set, else the
test's temporary folder) to be looked at."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.gui

SIZES = [(1280, 800), (1600, 1000), (1920, 1080)]


def _tone(path, seconds, f0, seed):
    import soundfile as sf

    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * 16000)) / 16000
    wav = 0.25 * np.sin(2 * np.pi * f0 * t) * (0.55 + 0.45 * np.sin(2 * np.pi * 3 * t))
    sf.write(str(path), (wav + 0.01 * rng.standard_normal(t.size)).astype(np.float32), 16000)
    return path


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
    from app.panels import MIN_VIEW_HEIGHT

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

    from conftest import open_window

    win = open_window(qtbot, gui_assets, settings, size)
    s, runner = win.session, win.runner
    w, h = size
    tag = f"{w}x{h}"
    try:
        s.seek(min(20, s.n_frames - 1))
        win.actions.trigger("tools.inspector")
        qtbot.waitUntil(lambda: win.inspector.idle and win.inspector.alone is not None, timeout=60000)
        win.actions.trigger("tools.compare")
        cw = win.compare_window
        cw.add_audio(_tone(tmp_path / "B_sentence01.wav", 1.2, 230.0, 2))
        qtbot.waitUntil(lambda: len(cw.panes) == 2 and cw.idle, timeout=60000)
        win.actions.trigger("tools.speaker_map")
        sm = win.speaker_map
        clips = tmp_path / "clips"
        clips.mkdir()
        for i, name in enumerate(("A_sentence01", "A_sentence02", "B_sentence01", "B_sentence02")):
            _tone(clips / f"{name}.wav", 0.6, 120.0 if name[0] == "A" else 260.0, i)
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

    from conftest import open_window

    win = open_window(qtbot, gui_assets, settings, (1600, 1050))
    try:
        win.setCorner(Qt.Corner.BottomRightCorner, Qt.DockWidgetArea.BottomDockWidgetArea)
        for name in ("log", "arkit"):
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

    from conftest import open_window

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
