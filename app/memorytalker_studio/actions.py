"""A small action registry: every command is a ``QAction`` with an id, a title and a key.

Menus, toolbar buttons, keyboard shortcuts and tests all go through the same actions
(``registry["transport.play"].trigger()``), so a command behaves the same wherever it is
invoked from.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

from PySide6.QtCore import Qt
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import QWidget


@dataclass(frozen=True)
class ActionSpec:
    """Description of one command (``keys``: default shortcuts, first is shown in menus)."""

    id: str
    title: str
    keys: tuple[str, ...] = ()
    checkable: bool = False
    tip: str = ""


class ActionRegistry:
    """Creates and owns the window's QActions, indexed by id."""

    def __init__(self, owner: QWidget) -> None:
        self.owner = owner
        self._actions: dict[str, QAction] = {}
        self._specs: dict[str, ActionSpec] = {}

    def add(self, id: str, title: str, callback: Callable[..., object] | None = None, *,
            keys: tuple[str, ...] | str = (), checkable: bool = False, tip: str = "",
            enabled: bool = True) -> QAction:
        """Register ``id``; ``callback`` gets ``checked`` for checkable actions."""
        if id in self._actions:
            raise ValueError(f"action {id!r} registered twice")
        keys = (keys,) if isinstance(keys, str) else tuple(keys)
        spec = ActionSpec(id, title, keys, checkable, tip)
        act = QAction(title, self.owner)
        act.setObjectName(id)
        act.setCheckable(checkable)
        if keys:
            act.setShortcuts([QKeySequence(k) for k in keys])
            act.setShortcutContext(Qt.ShortcutContext.WindowShortcut)
        if tip:
            act.setToolTip(tip)
            act.setStatusTip(tip)
        if callback is not None:
            if checkable:
                act.toggled.connect(callback)
            else:
                act.triggered.connect(lambda _checked=False: callback())
        act.setEnabled(enabled)
        self.owner.addAction(act)   # shortcuts work even when the action is in no menu
        self._actions[id] = act
        self._specs[id] = spec
        return act

    def __getitem__(self, id: str) -> QAction:
        return self._actions[id]

    def __contains__(self, id: str) -> bool:
        return id in self._actions

    def __iter__(self) -> Iterator[str]:
        return iter(self._actions)

    def spec(self, id: str) -> ActionSpec:
        return self._specs[id]

    def trigger(self, id: str) -> None:
        self._actions[id].trigger()

    def shortcut_table(self) -> list[tuple[str, str, str]]:
        """(id, title, keys) rows for the shortcut list, in registration order."""
        rows = []
        for id, spec in self._specs.items():
            keys = ", ".join(QKeySequence(k).toString(QKeySequence.SequenceFormat.NativeText)
                             for k in spec.keys)
            rows.append((id, spec.title.replace("&", ""), keys))
        return rows
