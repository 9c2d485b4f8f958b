"""Where the studio's panels go, for any window size from a 1280x800 laptop up.

The main window's layout: the 3D view in the centre with the waveform and key addresses
under it; the right dock column runs the full window height (the right dock area owns the
bottom-right corner) with the Style panel on top and a tab group below it (retrieved
memory, log, and the tools that open there: the slot inspector). Every panel asks for a
minimum readable size (plots at least ``app.panels.MIN_PLOT_HEIGHT``), and a tool dock
opens split below the column only when every dock of the column keeps its minimum
height; otherwise it opens as a tab of the column's tab group. Tool windows (compare,
speaker map) open no larger than the main window, on its screen.
"""

from __future__ import annotations

import logging
from typing import Any

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QDockWidget, QMainWindow, QWidget

log = logging.getLogger(__name__)

__all__ = ["RIGHT_DOCKS", "BOTTOM_DOCKS", "apply_default_layout", "place_tool_dock",
           "fit_tool_window", "min_height", "column_height"]

RIGHT_DOCKS = ("style", "retrieved", "log")      # column order; retrieved + log are tabs
BOTTOM_DOCKS = ("waveform", "keys")              # left to right


def min_height(dock: QDockWidget) -> int:
    """The height ``dock`` needs: its widget's minimum plus the title bar (pixels)."""
    w = dock.widget()
    title = dock.titleBarWidget()
    t = title.sizeHint().height() if title is not None else 22
    return max(w.minimumHeight(), w.minimumSizeHint().height()) + t


def column_height(win: QMainWindow) -> int:
    """The height of the right dock column: the window less menu, tool and status bars."""
    from PySide6.QtWidgets import QToolBar

    h = win.height() - win.menuBar().sizeHint().height() - win.statusBar().sizeHint().height()
    for bar in win.findChildren(QToolBar):
        if bar.isVisible() and not bar.isFloating():
            h -= bar.sizeHint().height()
    return h


def _groups(win: QMainWindow, area) -> list[list[QDockWidget]]:
    """The open, docked docks of ``area`` grouped by tab group (a lone dock is a group)."""
    out: list[list[QDockWidget]] = []
    seen: set[int] = set()
    for dock in win.findChildren(QDockWidget):
        if (id(dock) in seen or dock.isFloating() or not dock.toggleViewAction().isChecked()
                or win.dockWidgetArea(dock) != area):
            continue
        group = [dock] + [d for d in win.tabifiedDockWidgets(dock)
                          if d.toggleViewAction().isChecked()]
        seen |= {id(d) for d in group}
        out.append(group)
    return out


def _group_height(group: list[QDockWidget]) -> int:
    return max(min_height(d) for d in group) + (30 if len(group) > 1 else 0)


def apply_default_layout(win: QMainWindow) -> None:
    """Dock sizes for a first start or View > Reset Layout (needs the real window size)."""
    docks = win.docks
    w, h = win.width(), win.height()
    right = int(min(680, max(440, 0.36 * w)))
    need = max(min_height(docks["keys"]), min_height(docks["waveform"]))
    bottom = int(min(max(need, 0.40 * h), max(460, need)))
    win.resizeDocks([docks["style"]], [right], Qt.Orientation.Horizontal)
    col = column_height(win)
    style_h = max(min_height(docks["style"]), int(0.42 * col))
    win.resizeDocks([docks["style"], docks["retrieved"]], [style_h, col - style_h],
                    Qt.Orientation.Vertical)
    centre = w - right
    win.resizeDocks([docks["waveform"], docks["keys"]], [int(0.45 * centre), int(0.55 * centre)],
                    Qt.Orientation.Horizontal)
    win.resizeDocks([docks["waveform"]], [bottom], Qt.Orientation.Vertical)


def place_tool_dock(win: QMainWindow, dock: QDockWidget, *, tab_with: str = "retrieved") -> str:
    """Dock a tool (e.g. the slot inspector) in the right column: split below it when the
    column keeps every dock's minimum height, else as a tab beside ``win.docks[tab_with]``.
    Returns "split" or "tabbed"."""
    area = Qt.DockWidgetArea.RightDockWidgetArea
    groups = [g for g in _groups(win, area) if dock not in g]
    have = column_height(win)
    need = sum(_group_height(g) for g in groups) + min_height(dock) + 6 * (len(groups) + 1)
    log.info("tool dock %s: the right column needs %d of %d px", dock.objectName(), need, have)
    anchor = win.docks.get(tab_with)
    if anchor is not None and anchor.isVisible() and not anchor.isFloating() and need > have:
        win.tabifyDockWidget(anchor, dock)
        how = "tabbed"
    else:
        win.addDockWidget(area, dock)
        how = "split"
    dock.show()
    dock.raise_()
    return how


def fit_tool_window(tool: QWidget, owner: Any, preferred: tuple[int, int]) -> None:
    """Size a tool window to ``preferred`` but no larger than the main window ``owner`` and
    its screen's free area, so it never opens off screen on a laptop."""
    w, h = preferred
    if isinstance(owner, QWidget) and owner.isVisible():
        w, h = min(w, owner.width()), min(h, owner.height())
        screen = owner.screen()
        if screen is not None:
            free = screen.availableGeometry()
            w, h = min(w, free.width()), min(h, free.height())
    tool.resize(max(w, tool.minimumSizeHint().width()), max(h, tool.minimumSizeHint().height()))
