"""A process pool that fails fast: :func:`process_map`.

``multiprocessing.Pool`` replaces a worker that dies (a segfault in a C extension, the OOM
killer, ``kill -9``) and then waits for ever for the result the dead worker never sends.
Here every worker has its own pipe and is given one item at a time, so the parent always
knows which item each worker holds; it waits on the pipes *and* the processes' sentinels, and
a worker that exits without answering ends the whole map at once with a
:class:`~memorytalker.errors.WorkerError` naming the item and how the worker died. The other
workers are stopped (SIGTERM, then SIGKILL after a grace period) on every way out: a result,
an exception, a dead worker, Ctrl-C or SIGTERM in the parent. Workers use the ``spawn`` start
method (no forked copies of the parent's threads or locks), ignore SIGINT (the parent handles
Ctrl-C) and exit when the parent's end of their pipe closes, so a killed parent leaves none.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import signal
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any, TypeVar

from memorytalker.errors import WorkerError
from memorytalker.utils.signals import signal_name

log = logging.getLogger(__name__)

__all__ = ["process_map", "describe_exit"]

T = TypeVar("T")
R = TypeVar("R")

#: Seconds a stopped worker gets to exit after SIGTERM before it is killed.
STOP_GRACE_S = 3.0


def describe_exit(exitcode: int | None) -> str:
    """How a process ended, in words: ``"killed by SIGSEGV"``, ``"exited with status 3"``."""
    if exitcode is None:
        return "is still running"
    if exitcode < 0:
        return f"was killed by {signal_name(-exitcode)}"
    return f"exited with status {exitcode}"


def _serve(conn: Connection, fn: Callable[[Any], Any]) -> None:  # runs in the worker
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):      # the parent is gone
            return
        if msg is None:
            return
        index, item = msg
        try:
            reply = (index, True, fn(item))
        except BaseException as err:  # noqa: BLE001 - every failure goes back to the parent
            reply = (index, False, err)
        try:
            conn.send(reply)
        except Exception as err:  # noqa: BLE001 - e.g. an exception that cannot be pickled
            conn.send((index, False, RuntimeError(f"{type(reply[2]).__name__}: {reply[2]} ({err})")))


class _Worker:
    def __init__(self, ctx: Any, fn: Callable[[Any], Any]) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(target=_serve, args=(child, fn), daemon=True)
        self.process.start()
        child.close()
        self.index: int | None = None     # the item it holds

    def give(self, index: int, item: Any) -> None:
        self.index = index
        self.conn.send((index, item))


def _stop(workers: list[_Worker]) -> None:
    for w in workers:
        try:
            w.conn.close()            # an idle worker exits on EOF
        except OSError:
            pass
        if w.process.is_alive():
            w.process.terminate()
    for w in workers:
        w.process.join(STOP_GRACE_S)
        if w.process.is_alive():
            w.process.kill()
            w.process.join(STOP_GRACE_S)


def process_map(fn: Callable[[T], R], items: Sequence[T], workers: int, *,
                describe: Callable[[T], str] = repr,
                on_result: Callable[[int, R], None] | None = None) -> list[R]:
    """``[fn(item) for item in items]`` in up to ``workers`` processes, results in item order.

    ``fn`` must be importable by name (a module-level function: workers are spawned).
    ``describe(item)`` names an item in errors (e.g. ``"speaker S003"``); ``on_result(i, r)``
    is called in the parent as each result arrives (progress). An exception raised by ``fn``
    is raised again in the parent, unchanged; a worker that dies raises ``WorkerError``.
    With ``workers <= 1`` (or one item) everything runs in this process.
    """
    out: list[Any] = [None] * len(items)
    if workers <= 1 or len(items) <= 1:
        for i, item in enumerate(items):
            out[i] = fn(item)
            if on_result is not None:
                on_result(i, out[i])
        return out
    ctx = mp.get_context("spawn")
    pool: list[_Worker] = []
    try:
        pool = [_Worker(ctx, fn) for _ in range(min(workers, len(items)))]
        todo = iter(range(len(items)))
        for w in pool:
            first = next(todo, None)
            if first is not None:
                w.give(first, items[first])
        remaining = len(items)
        while remaining:
            busy = [w for w in pool if w.index is not None]
            ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy]))
            for w in busy:
                if w.conn in ready:
                    try:
                        index, ok, value = w.conn.recv()
                    except (EOFError, OSError):
                        _raise_died(w, items, describe)
                    if not ok:
                        raise value
                    out[index] = value
                    remaining -= 1
                    if on_result is not None:
                        on_result(index, value)
                    w.index = None
                    nxt = next(todo, None)
                    if nxt is not None:
                        w.give(nxt, items[nxt])
                elif w.process.sentinel in ready:
                    _raise_died(w, items, describe)
        return out
    finally:
        _stop(pool)


def _raise_died(w: _Worker, items: Sequence[Any], describe: Callable[[Any], str]) -> None:
    w.process.join(STOP_GRACE_S)
    what = describe(items[w.index]) if w.index is not None else "an item"
    raise WorkerError(f"the worker process on {what} {describe_exit(w.process.exitcode)}; "
                      f"the other workers were stopped")
