"""Termination signals as exceptions, so that every exit path cleans up (CLI and studio).

Python turns SIGINT (Ctrl-C) into ``KeyboardInterrupt``, but SIGTERM (``kill``, a job
scheduler, ``timeout``) and SIGHUP (a closed terminal) end the process at once by default:
not one ``finally`` block runs and temporary output stays behind. Two entry points:

* :func:`signals_as_exceptions` (the ``memorytalker`` CLI): while inside, SIGINT, SIGTERM and
  SIGHUP raise :class:`Terminated` (a ``KeyboardInterrupt``) in the main thread, so the
  writers of :mod:`memorytalker.utils.files`, :mod:`memorytalker.media.video` and ``writers`` remove their
  temporaries and the CLI exits with ``128 + signal number`` (130 for Ctrl-C, 143 for SIGTERM).
  Only the first signal raises: a second one while the cleanup runs is ignored, so the
  cleanup itself cannot be cut short.
* :func:`on_signals` (the studio's event loop): calls ``callback(signum)`` instead, e.g. to
  close the window cleanly; the GUI wakes the interpreter so that the handler runs.

:func:`signals_deferred` holds the signals back for a step that must not be cut in half
(closing a member of a zip archive) and delivers them when it is done.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
from collections.abc import Callable, Iterator

log = logging.getLogger(__name__)

__all__ = ["Terminated", "TERMINATION_SIGNALS", "signals_as_exceptions", "signals_deferred",
           "on_signals", "exit_status", "signal_name"]

#: The signals that end a run cleanly: Ctrl-C, ``kill``, a closed terminal.
TERMINATION_SIGNALS: tuple[int, ...] = tuple(
    int(s) for s in (signal.SIGINT, getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None))
    if s is not None)


def signal_name(signum: int) -> str:
    """``"SIGTERM"`` for 15 (the number as text when the platform has no name for it)."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class Terminated(KeyboardInterrupt):
    """A termination signal (``signum``) raised as an exception in the main thread."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"interrupted by {signal_name(signum)}")
        self.signum = int(signum)


def exit_status(err: BaseException) -> int:
    """The shell's exit status for an interruption: ``128 + signum`` (130 for a plain
    ``KeyboardInterrupt``)."""
    return 128 + int(getattr(err, "signum", signal.SIGINT))


def on_signals(callback: Callable[[int], None],
               signums: tuple[int, ...] = TERMINATION_SIGNALS) -> Callable[[], None]:
    """Call ``callback(signum)`` on each of ``signums``; returns a function that restores the
    previous handlers. Outside the main thread (where Python cannot install handlers) it
    installs nothing and the returned function does nothing."""
    if threading.current_thread() is not threading.main_thread():
        log.debug("not the main thread: signal handlers left as they are")
        return lambda: None
    previous = {}
    for s in signums:
        try:
            previous[s] = signal.signal(s, lambda num, _frame: callback(num))
        except (OSError, ValueError) as err:  # pragma: no cover - platform without that signal
            log.debug("cannot handle %s: %s", signal_name(s), err)

    def restore() -> None:
        for s, handler in previous.items():
            with contextlib.suppress(OSError, ValueError, TypeError):
                signal.signal(s, handler)

    return restore


@contextlib.contextmanager
def signals_as_exceptions(signums: tuple[int, ...] = TERMINATION_SIGNALS) -> Iterator[None]:
    """While inside, the first of ``signums`` raises :class:`Terminated`; later ones are
    ignored (the cleanup runs to its end). The previous handlers come back on exit."""
    raised: list[int] = []

    def handler(signum: int) -> None:
        if raised:
            log.warning("%s ignored: cleaning up after %s", signal_name(signum),
                        signal_name(raised[0]))
            return
        raised.append(signum)
        raise Terminated(signum)

    restore = on_signals(handler, signums)
    try:
        yield
    finally:
        restore()


@contextlib.contextmanager
def signals_deferred(signums: tuple[int, ...] = TERMINATION_SIGNALS) -> Iterator[None]:
    """While inside, ``signums`` are held back; on exit each one that came is raised again
    (:func:`signal.raise_signal`, once per signal, in order) to the handler that was in place:
    :class:`Terminated` under :func:`signals_as_exceptions`, ``KeyboardInterrupt`` for a plain
    Ctrl-C, the default action (the process ends) where nothing handles it.

    For a short step that leaves its object unusable when an exception cuts it in half, such
    as zipfile's close of an archive member (the archive could then not be closed). Python
    runs signal handlers in the main thread only, whichever thread the kernel delivered the
    signal to, so this swaps the Python-level handlers (blocking with ``pthread_sigmask`` in
    one thread would not keep a handler from running); in another thread, where no handler
    can interrupt, it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    restore = on_signals(held.append, signums)
    try:
        yield
    finally:
        restore()
        for signum in dict.fromkeys(held):
            log.debug("%s came during a deferred step: raised now", signal_name(signum))
            signal.raise_signal(signum)
