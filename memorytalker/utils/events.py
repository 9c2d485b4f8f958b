"""A minimal Qt-free observer: named events, callbacks, unsubscribe handles.

The session and the comparison panes publish their changes through it; Qt widgets subscribe.
"""

from __future__ import annotations

import logging
from collections import defaultdict
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)


class Observable:
    """Subclasses set ``EVENT_NAMES`` (the events they emit) and call ``super().__init__()``."""

    EVENT_NAMES: tuple[str, ...] = ()

    def __init__(self) -> None:
        self._listeners: dict[str, list[Callable[[Any], None]]] = defaultdict(list)

    def subscribe(self, event: str, callback: Callable[[Any], None]) -> Callable[[], None]:
        """Call ``callback(arg)`` on ``event``; returns a function that unsubscribes."""
        if event not in self.EVENT_NAMES:
            raise ValueError(f"unknown {type(self).__name__} event {event!r}; one of "
                             f"{', '.join(self.EVENT_NAMES)}")
        listeners = self._listeners[event]
        listeners.append(callback)
        return lambda: listeners.remove(callback) if callback in listeners else None

    def emit(self, event: str, arg: Any = None) -> None:
        """Notify every listener; one broken listener is logged and does not stop the others."""
        for cb in list(self._listeners.get(event, ())):
            try:
                cb(arg)
            except Exception:
                log.exception("%s listener for %r failed", type(self).__name__, event)
