"""The studio's tool windows in one registry: what each tool is, its Tools-menu entry and
shortcut, how it is made and where it goes (a window of its own or a dock).

Modelled on napari's ``Window.add_dock_widget`` and its widget registry: a :class:`Tool`
describes one tool (name, menu title, keys, tip, widget class, factory, placement);
:data:`TOOLS` lists them in menu order. The main window builds its ``tools.*`` actions from
:data:`TOOLS` and holds a :class:`ToolRegistry` (``window.tools``): it makes a tool on first
use, keeps it keyed by its :class:`Tool`, typed (``window.tools.get(COMPARE)`` is a
``CompareWindow | None``), shows and raises it on every :meth:`ToolRegistry.open`, and shuts
every tool down with the window. The menu entries, their shortcuts, the slot clicks (Key
addresses, Style) and the tests all call :meth:`ToolRegistry.open`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, Protocol, TypeVar

import shiboken6
from PySide6.QtWidgets import QWidget

from memorytalker_studio.compare import CompareWindow
from memorytalker_studio.inspection import SlotInspector
from memorytalker_studio.layout import fit_tool_window
from memorytalker_studio.speaker_map import SpeakerMapWindow

if TYPE_CHECKING:
    from memorytalker.model.inference import InferenceResult
    from memorytalker_studio.window import MainWindow


class ToolWidget(Protocol):
    """What the registry asks of a tool's widget (each one is a ``QWidget``)."""

    @property
    def closed(self) -> bool:
        """Shut down for good: the next :meth:`ToolRegistry.open` makes a new one."""
        ...

    def shutdown(self) -> None:
        """Stop following the session and release views and jobs (idempotent)."""
        ...


def _qt(w: ToolWidget) -> QWidget:
    """The tool's widget as the QWidget it is (every tool widget is one)."""
    if not isinstance(w, QWidget):
        raise TypeError(f"a tool's widget must be a QWidget, not {type(w).__name__}")
    return w


W = TypeVar("W", bound=ToolWidget)


@dataclass(frozen=True)
class Tool(Generic[W]):
    """One tool of the Tools menu.

    Attributes:
        name: its key; ``tools.NAME`` is its action, ``dock.NAME`` its dock (a saved layout
            names it) and ``NAME`` its help entry (:mod:`memorytalker_studio.help`).
        title: the menu text (``&`` marks the mnemonic).
        keys: its shortcuts (the first one shown in the menu).
        tip: the menu's tooltip and status-bar tip.
        widget: the widget class it makes.
        create: makes the widget for a main window (it wires it to the other open tools).
        dock_title: a dock of the main window with this title (placed by
            :func:`memorytalker_studio.layout.place_tool_dock`); None: a window of its own.
        size: a window of its own: the size it asks for (px), at most the main window's.
    """

    name: str
    title: str
    keys: tuple[str, ...]
    tip: str
    widget: type[W]
    create: Callable[[MainWindow], W]
    dock_title: str | None = None
    size: tuple[int, int] = (1200, 800)

    @property
    def action_id(self) -> str:
        return f"tools.{self.name}"


def _compare_results(window: MainWindow) -> dict[str, InferenceResult]:
    """``{pane name: InferenceResult}`` of the open comparison's panes ({} without one)."""
    cw = window.tools.get(COMPARE)
    return cw.results() if cw is not None else {}


def _create_compare(window: MainWindow) -> CompareWindow:
    """The comparison window; the slot inspector's style-weight chart follows its panes."""
    cw = CompareWindow(window.session, window, runner=window.runner, camera=window.view.camera)
    insp = window.tools.get(INSPECTOR)
    if insp is not None:
        cw.panesChanged.connect(insp.refresh)
    return cw


def _create_inspector(window: MainWindow) -> SlotInspector:
    """The slot inspector on the session's selected slot, the comparison's panes in its
    style-weight chart."""
    insp = SlotInspector(window.session, window, runner=window.runner,
                         results_provider=lambda: _compare_results(window))
    insp.show_slot(window.session.slot)
    cw = window.tools.get(COMPARE)
    if cw is not None:
        cw.panesChanged.connect(insp.refresh)
    return insp


def _create_speaker_map(window: MainWindow) -> SpeakerMapWindow:
    return SpeakerMapWindow(window.session, window, runner=window.runner)


COMPARE: Tool[CompareWindow] = Tool(
    "compare", "&Compare...", ("Ctrl+K",),
    "2-4 panes side by side on this clip's clock (other clip, style, checkpoint, ground truth)",
    CompareWindow, _create_compare, size=(1500, 900))
INSPECTOR: Tool[SlotInspector] = Tool(
    "inspector", "Slot &Inspector", ("I",),
    "what one memory slot means: activation, phones, style weight, the mesh it makes alone",
    SlotInspector, _create_inspector, dock_title="Slot inspector")
SPEAKER_MAP: Tool[SpeakerMapWindow] = Tool(
    "speaker_map", "Speaker &Map...", ("Ctrl+Shift+M",),
    "2-D map of style features per utterance, coloured by speaker",
    SpeakerMapWindow, _create_speaker_map, size=(1100, 600))

TOOLS: tuple[Tool[Any], ...] = (COMPARE, INSPECTOR, SPEAKER_MAP)
"""Every tool, in the Tools menu's order."""


class ToolRegistry:
    """The tools of one main window, made on first use and kept by their :class:`Tool`."""

    def __init__(self, window: MainWindow) -> None:
        self.window = window
        self._open: dict[str, ToolWidget] = {}

    def get(self, tool: Tool[W]) -> W | None:
        """The tool's widget while it is open (made and not shut down; a window closed by the
        user may be deleted), else None."""
        w = self._open.get(tool.name)
        if isinstance(w, tool.widget) and shiboken6.isValid(w) and not w.closed:
            return w
        return None

    def __getitem__(self, tool: Tool[W]) -> W:
        w = self.get(tool)
        if w is None:
            raise KeyError(f"the {tool.name} tool is not open")
        return w

    def __contains__(self, tool: Tool[Any]) -> bool:
        return self.get(tool) is not None

    def open(self, tool: Tool[W]) -> W:
        """Show ``tool`` (made on first use, or again after it was shut down) and bring it to
        the front: a window is raised and activated, a dock shown and raised."""
        w = self.get(tool)
        if w is None:
            w = tool.create(self.window)
            self._open[tool.name] = w
            if tool.dock_title is not None:
                self.window.add_tool_dock(tool.name, tool.dock_title, _qt(w))
            else:
                fit_tool_window(_qt(w), self.window, tool.size)
        dock = self.window.docks.get(tool.name) if tool.dock_title is not None else None
        if dock is not None:
            dock.show()
            dock.raise_()
        else:
            qw = _qt(w)
            qw.show()
            qw.raise_()
            qw.activateWindow()
        return w

    def shutdown(self) -> None:
        """Shut every open tool down (the main window closes); the windows of their own are
        closed too (a window left open would paint closed views)."""
        for tool in TOOLS:
            w = self.get(tool)
            if w is not None:
                w.shutdown()
                if tool.dock_title is None:
                    _qt(w).close()
