"""Where the studio's panels go, for any window size from a 1280x800 laptop up.

The main window's layout: the 3D view in the centre with the waveform and key addresses
under it; the right dock column runs the full window height (the right dock area owns the
bottom-right corner) with the Style panel on top and a tab group below it (retrieved
memory, log, and the tools that open there: the slot inspector). Every panel asks for a
minimum readable size (plots at least ``memorytalker_studio.plotkit.MIN_PLOT_HEIGHT``), and a tool dock
opens split below the column only when every dock of the column keeps its minimum
height; otherwise it opens as a tab of the column's tab group. Tool windows (compare,
speaker map) open no larger than the main window, on its screen.

The window opens at :data:`PREFERRED_SIZE` or its screen's available geometry, whichever
is smaller (:func:`initial_size`; a restored geometry is kept inside it too:
:func:`keep_on_screen`). On a small screen (1024x600, a 1920x1080 screen at 200 %) the
docks do not fit side by side: :func:`fit_docks` moves the Style panel, then the bottom
docks into the right column's tab group until every dock keeps its minimum and the 3D
view its own (View > Reset Layout does it again for the window's size).
:func:`off_screen_controls` names every control that is not wholly on screen (tests, the
``--screenshot`` run).
"""

from __future__ import annotations

import logging
from typing import Any, Protocol, runtime_checkable

from PySide6.QtCore import QRect, QSize, Qt
from PySide6.QtWidgets import (
    QAbstractButton,
    QAbstractSlider,
    QAbstractSpinBox,
    QComboBox,
    QDockWidget,
    QMainWindow,
    QStackedWidget,
    QTabBar,
    QToolBar,
    QWidget,
)

log = logging.getLogger(__name__)

__all__ = ["RIGHT_DOCKS", "BOTTOM_DOCKS", "PREFERRED_SIZE", "NamedDocks", "apply_default_layout",
           "place_tool_dock", "fit_tool_window", "min_height", "column_height", "initial_size",
           "keep_on_screen", "screen_room", "fit_to_screen", "fit_docks", "unelide_tabs",
           "off_screen_controls"]

RIGHT_DOCKS = ("style", "retrieved", "log")      # column order; retrieved + log are tabs
BOTTOM_DOCKS = ("waveform", "keys")              # left to right
PREFERRED_SIZE = (1600, 1000)
"""The main window's first size on a screen that has room for it (pixels)."""


@runtime_checkable
class NamedDocks(Protocol):
    """What this module reads of the studio's main window besides ``QMainWindow``'s API: its
    dock widgets by name (``"style"``, ``"retrieved"``, ``"waveform"``, ...)."""

    docks: dict[str, QDockWidget]


def _docks(win: QMainWindow) -> dict[str, QDockWidget]:
    """``win.docks``: the main window's dock widgets by name (:class:`NamedDocks`)."""
    if not isinstance(win, NamedDocks):
        raise TypeError(f"{type(win).__name__} names no docks (no 'docks' attribute)")
    return win.docks


def initial_size(screen_area: QRect | None) -> QSize:
    """The first size of the main window: :data:`PREFERRED_SIZE`, no larger than
    ``screen_area`` (the screen's available geometry; None: the preferred size)."""
    w, h = PREFERRED_SIZE
    if screen_area is not None and screen_area.isValid():
        w, h = min(w, screen_area.width()), min(h, screen_area.height())
    return QSize(w, h)


def keep_on_screen(win: QWidget) -> bool:
    """Move and shrink ``win`` (frame included: a window manager's title bar) into its
    screen's available geometry; True when it had to. A window too large for its screen
    put the transport, panels and status bar off screen (1600x1000 on a 1280x800 laptop)."""
    room = screen_room(win)
    if room is None:
        return False
    free = win.screen().availableGeometry()
    w, h = min(win.width(), room.width()), min(win.height(), room.height())
    changed = (w, h) != (win.width(), win.height())
    if changed:
        log.info("window %dx%d does not fit the screen's %dx%d: %dx%d", win.width(),
                 win.height(), free.width(), free.height(), w, h)
        win.resize(w, h)
    frame = win.frameGeometry()
    x = min(max(frame.x(), free.x()), free.x() + free.width() - frame.width())
    y = min(max(frame.y(), free.y()), free.y() + free.height() - frame.height())
    if (x, y) != (frame.x(), frame.y()):
        win.move(x, y)
        changed = True
    return changed


def screen_room(win: QWidget) -> QSize | None:
    """The largest size of ``win`` (less its frame) inside its screen's available geometry,
    or None without a screen."""
    screen = win.screen()
    if screen is None:
        return None
    free = screen.availableGeometry()
    frame, inner = win.frameGeometry(), win.geometry()
    return QSize(free.width() - (frame.width() - inner.width()),
                 free.height() - (frame.height() - inner.height()))


def fit_to_screen(win: QMainWindow) -> bool:
    """Keep the main window on its screen when its docks' minimums grow (a model with more
    slot names opened, a tool dock added): tab docks (:func:`fit_docks`) for the screen's
    room, then shrink and move the window into it. True when something changed."""
    room = screen_room(win)
    if room is None:
        return False
    need = win.minimumSizeHint()
    if need.width() <= room.width() and need.height() <= room.height() \
            and win.width() <= room.width() and win.height() <= room.height():
        return False
    target = win.size().boundedTo(room)
    moved = fit_docks(win, target)
    layout = win.layout()
    if layout is not None:
        layout.invalidate()
        layout.activate()
    keep_on_screen(win)
    return bool(moved) or win.size() != target


def _fits(win: QMainWindow, size: QSize) -> bool:
    """The window's layout (every dock's minimum, the 3D view's) fits in
    ``size``: Qt's own minimum of the main window, also before it is first shown."""
    layout = win.layout()
    if layout is not None:
        layout.invalidate()
    need = win.minimumSizeHint()
    return need.width() <= size.width() and need.height() <= size.height()


def fit_docks(win: QMainWindow, size: QSize | None = None, anchor: str = "retrieved") -> list[str]:
    """Tab docks into the right column's tab group (beside ``win.docks[anchor]``) until the
    layout fits a window of ``size`` (default the window's; every dock's minimum and the 3D
    view's): the Style panel first, then the bottom docks, the rightmost
    first. Returns the docks moved, in order (none on a screen with room). Before the window
    is shown, so that the docks' minimums never grow it past the screen."""
    size = win.size() if size is None else size
    moved: list[str] = []
    docks = _docks(win)
    base = docks.get(anchor)
    if base is None or base.isFloating():
        return moved
    bottom = [d for g in _groups(win, Qt.DockWidgetArea.BottomDockWidgetArea) for d in g]
    order = [name for name, d in docks.items() if d in bottom]
    order.sort(key=lambda n: -BOTTOM_DOCKS.index(n) if n in BOTTOM_DOCKS else -len(BOTTOM_DOCKS))
    for name in ["style"] + order:
        if _fits(win, size):
            break
        dock = docks.get(name)
        if dock is None or dock in win.tabifiedDockWidgets(base) or dock.isHidden():
            continue
        win.tabifyDockWidget(base, dock)
        moved.append(name)
    if moved:
        docks.get("style", base).raise_()       # the Style panel is the tab on top
        log.info("window %dx%d: %s tabbed into the right column", size.width(), size.height(),
                 ", ".join(moved))
    return moved


def unelide_tabs(win: QMainWindow) -> None:
    """Dock tab groups show whole titles and scroll (their arrows) when they do not fit,
    instead of eliding every title ("St...", "Retrieved ...")."""
    for bar in win.findChildren(QTabBar):
        if bar.parentWidget() is win and bar.elideMode() != Qt.TextElideMode.ElideNone:
            bar.setElideMode(Qt.TextElideMode.ElideNone)
            bar.setUsesScrollButtons(True)


def off_screen_controls(win: QWidget) -> list[str]:
    """Every shown control of ``win`` (buttons, combo and spin boxes, sliders, tab bars)
    that is not wholly inside its screen's available geometry or is cut by a parent:
    ``["QToolButton 'loop' at 1540,960 20x22", ...]`` (empty when all are on screen; a
    control in a dock tab behind another is not shown, not off screen)."""
    screen = win.screen()
    free = screen.availableGeometry() if screen is not None else None
    kinds = (QAbstractButton, QAbstractSlider, QAbstractSpinBox, QComboBox, QTabBar)
    out = []
    for w in win.findChildren(QWidget):
        if not isinstance(w, kinds) or isinstance(w.parentWidget(), QAbstractSpinBox) \
                or not w.isVisible():
            continue
        if w.window() is not win:          # a popup, a floating dock
            continue
        r = QRect(w.mapToGlobal(w.rect().topLeft()), w.size())
        visible = w.visibleRegion().boundingRect()
        if not visible.isEmpty() and visible.size() == w.size() and (free is None or free.contains(r)):
            continue
        if visible.isEmpty() and w.visibleRegion().isEmpty() and _behind_a_tab(w):
            continue
        text = w.text() if hasattr(w, "text") and callable(w.text) else w.accessibleName()
        out.append(f"{type(w).__name__} {text!r} at {r.x()},{r.y()} {r.width()}x{r.height()}")
    return out


def _behind_a_tab(w: QWidget) -> bool:
    """True when ``w`` lies in a dock that is a tab behind another (not shown, not lost)."""
    p = w.parentWidget()
    while p is not None:
        if isinstance(p, QDockWidget) and p.visibleRegion().isEmpty():
            return True
        parent = p.parentWidget()
        if isinstance(parent, QStackedWidget) and parent.currentWidget() is not p:
            return True
        p = parent
    return False


def min_height(dock: QDockWidget) -> int:
    """The height ``dock`` needs: its widget's minimum plus the title bar (pixels)."""
    w = dock.widget()
    title = dock.titleBarWidget()
    t = title.sizeHint().height() if title is not None else 22
    return max(w.minimumHeight(), w.minimumSizeHint().height()) + t


def column_height(win: QMainWindow, height: int | None = None) -> int:
    """The height of the right dock column: the window (or ``height``) less menu, tool and
    status bars."""
    h = (win.height() if height is None else int(height)) - win.menuBar().sizeHint().height() \
        - win.statusBar().sizeHint().height()
    for bar in win.findChildren(QToolBar):
        if not bar.isHidden() and not bar.isFloating():
            h -= bar.sizeHint().height()
    return h


def _groups(win: QMainWindow, area: Qt.DockWidgetArea) -> list[list[QDockWidget]]:
    """The open, docked docks of ``area`` grouped by tab group (a lone dock is a group);
    also before the window is first shown."""
    out: list[list[QDockWidget]] = []
    seen: set[int] = set()
    for dock in win.findChildren(QDockWidget):
        if (id(dock) in seen or dock.isFloating() or dock.isHidden()
                or win.dockWidgetArea(dock) != area):
            continue
        group = [dock] + [d for d in win.tabifiedDockWidgets(dock) if not d.isHidden()]
        seen |= {id(d) for d in group}
        out.append(group)
    return out


def _group_height(group: list[QDockWidget]) -> int:
    return max(min_height(d) for d in group) + (30 if len(group) > 1 else 0)


def apply_default_layout(win: QMainWindow) -> list[str]:
    """Dock sizes for a first start or View > Reset Layout (needs the real window size),
    after :func:`fit_docks` (returns the docks it tabbed into the right column)."""
    moved = fit_docks(win)
    docks = _docks(win)
    w, h = win.width(), win.height()
    right = int(min(680, max(440, 0.36 * w)))
    win.resizeDocks([docks["retrieved"]], [right], Qt.Orientation.Horizontal)
    col = column_height(win)
    if "style" not in moved:
        style_h = max(min_height(docks["style"]), int(0.42 * col))
        win.resizeDocks([docks["style"], docks["retrieved"]], [style_h, col - style_h],
                        Qt.Orientation.Vertical)
    centre = w - right
    below = [n for n in BOTTOM_DOCKS if n not in moved]
    if len(below) == 2:
        win.resizeDocks([docks["waveform"], docks["keys"]], [int(0.38 * centre), int(0.62 * centre)],
                        Qt.Orientation.Horizontal)
    if below:
        need = max(min_height(docks[n]) for n in below)
        central = win.centralWidget()
        view_h = central.minimumSize().height() if central else 0
        bottom = int(min(max(need, 0.36 * h), 420, max(need, col - view_h - 6)))
        win.resizeDocks([docks[below[0]]], [bottom], Qt.Orientation.Vertical)
    return moved


def place_tool_dock(win: QMainWindow, dock: QDockWidget, *, tab_with: str = "retrieved") -> str:
    """Dock a tool (e.g. the slot inspector) in the right column: split below it when the
    column keeps every dock's minimum height, else as a tab beside ``win.docks[tab_with]``.
    Returns "split" or "tabbed"."""
    area = Qt.DockWidgetArea.RightDockWidgetArea
    groups = [g for g in _groups(win, area) if dock not in g]
    have = column_height(win)
    need = sum(_group_height(g) for g in groups) + min_height(dock) + 6 * (len(groups) + 1)
    log.info("tool dock %s: the right column needs %d of %d px", dock.objectName(), need, have)
    anchor = _docks(win).get(tab_with)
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
