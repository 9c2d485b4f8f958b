"""One progress abstraction for long jobs, shared by the terminal (tqdm) and the GUI (callback).

A job calls ``progress.start(total, label)`` once per stage, ``progress.advance(n)`` as work
completes and ``progress.check()`` at safe points; ``check()`` raises :class:`Cancelled` when
the user asked to stop (GUI cancel button -> ``threading.Event``). The job cleans up and the
caller turns :class:`Cancelled` into whatever its layer needs (export: ``ExportCancelled``).

    >>> p = NullProgress()
    >>> p.start(3, "work"); p.advance(); p.check(); p.close()
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import TextIO

from tqdm.auto import tqdm

__all__ = ["Cancelled", "Progress", "NullProgress", "TqdmProgress", "CallbackProgress",
           "terminal_progress"]


class Cancelled(Exception):
    """Raised by :meth:`Progress.check` when the job was cancelled by the user."""


class Progress:
    """Base class (and protocol) of progress reporters. Every method is cheap and optional.

    Attributes ``total``, ``done`` and ``label`` describe the current stage.
    """

    def __init__(self) -> None:
        self.total: int = 0
        self.done: int = 0
        self.label: str = ""

    # -- reporting ---------------------------------------------------------------------------
    def start(self, total: int, label: str = "") -> None:
        """Begin a stage of ``total`` units (frames, files...) named ``label``."""
        self.total = max(0, int(total))
        self.done = 0
        self.label = str(label)

    def advance(self, n: int = 1) -> None:
        """Mark ``n`` more units done."""
        self.done += int(n)

    def note(self, text: str) -> None:
        """A short status of the current stage (e.g. the last loss), shown beside the bar."""

    def write(self, text: str) -> bool:
        """Print ``text`` as a line above a bar on the terminal; False when there is no bar
        shown (the caller logs the line instead)."""
        return False

    def close(self) -> None:
        """End reporting (closes a tqdm bar); safe to call twice."""

    # -- cancellation ------------------------------------------------------------------------
    @property
    def cancelled(self) -> bool:
        """True once the user asked the job to stop."""
        return False

    def check(self) -> None:
        """Raise :class:`Cancelled` if the job was cancelled; call it between units of work."""
        if self.cancelled:
            raise Cancelled(f"{self.label or 'job'} cancelled")

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class NullProgress(Progress):
    """Reports nothing and is never cancelled."""


class TqdmProgress(Progress):
    """A tqdm bar in the terminal; a new bar per :meth:`start` (one per stage).

    ``cancel_event`` (optional) lets a signal handler or another thread cancel the job.
    """

    def __init__(self, *, leave: bool = True, disable: bool | None = None, file: TextIO | None = None,
                 unit: str = "frame", cancel_event: threading.Event | None = None) -> None:
        super().__init__()
        self._leave = leave
        self._disable = disable
        self._file = file
        self._unit = unit
        self._bar = None
        self._cancel = cancel_event

    def start(self, total: int, label: str = "") -> None:
        super().start(total, label)
        self.close()
        self._bar = tqdm(total=self.total, desc=self.label or None, unit=self._unit,
                         leave=self._leave, disable=self._disable, file=self._file,
                         dynamic_ncols=True)

    def advance(self, n: int = 1) -> None:
        super().advance(n)
        if self._bar is not None:
            self._bar.update(int(n))

    def note(self, text: str) -> None:
        if self._bar is not None:
            self._bar.set_postfix_str(str(text))

    def write(self, text: str) -> bool:
        if self._bar is None or self._bar.disable:    # no bar (not a terminal: tqdm's default)
            return False
        self._bar.write(str(text), file=self._file or sys.stderr)   # stdout stays the result's
        return True

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    @property
    def cancelled(self) -> bool:
        return self._cancel is not None and self._cancel.is_set()


def terminal_progress(enabled: bool = True, *, unit: str = "frame", leave: bool = True) -> Progress:
    """A :class:`TqdmProgress` when ``enabled`` (command-line jobs), else a :class:`NullProgress`."""
    return TqdmProgress(unit=unit, leave=leave) if enabled else NullProgress()


class CallbackProgress(Progress):
    """Calls ``fn(done, total, label)`` (e.g. a Qt signal's ``emit`` from a worker thread).

    ``cancel_event`` is set by the GUI's cancel button; :meth:`check` then raises
    :class:`Cancelled`. ``min_interval`` (seconds) throttles calls; the first and the last
    call of a stage always go through.
    """

    def __init__(self, fn: Callable[[int, int, str], None],
                 cancel_event: threading.Event | None = None, *, min_interval: float = 0.0) -> None:
        super().__init__()
        self._fn = fn
        self._cancel = cancel_event if cancel_event is not None else threading.Event()
        self._min_interval = float(min_interval)
        self._last = 0.0

    @property
    def cancel_event(self) -> threading.Event:
        return self._cancel

    def cancel(self) -> None:
        """Ask the job to stop (same as setting ``cancel_event``)."""
        self._cancel.set()

    def start(self, total: int, label: str = "") -> None:
        super().start(total, label)
        self._last = time.monotonic()
        self._fn(self.done, self.total, self.label)

    def advance(self, n: int = 1) -> None:
        super().advance(n)
        now = time.monotonic()
        if (self._min_interval <= 0 or now - self._last >= self._min_interval
                or self.done >= self.total):
            self._last = now
            self._fn(self.done, self.total, self.label)

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()
