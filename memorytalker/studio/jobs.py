"""Where the studio's heavy work runs, and which result counts (Qt-free).

A *runner* runs ``fn()`` somewhere and calls ``on_done(value)`` / ``on_error(exc)`` on the
thread that owns the session: :class:`SyncRunner` at once (tests, scripts, benchmarks),
:class:`ThreadRunner` in daemon threads, the GUI's ``memorytalker_studio.runner.QtRunner`` on a thread pool
with the callbacks delivered on the GUI thread.

A :class:`LatestJob` is one kind of job (open a clip, decode with the overrides, ...) on a
runner where the latest request wins: the callbacks of a job that was superseded (or
dropped) never run, so a slow old job cannot overwrite a newer result. With ``coalesce=True``
at most one job runs; requests made meanwhile collapse into the latest, started when the
running one ends (a slider drag decodes a value whenever the previous decode is done, not
every step). As coalesced jobs run one after the other, a finished one is always newer than
anything shown before: its result is delivered even when a newer request waits (a drag on a
long clip shows the latest finished decode, not nothing until the release); its error is not.

A job may also report partial results while it runs (a long clip's first frames): submitted
with ``on_progress``, its function is called as ``fn(report)``; ``report(value)`` hands
``value`` to ``on_progress`` on the session's thread (through the runner's ``post``) and
returns False once the request is superseded, so the job can stop early.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Protocol

__all__ = ["Runner", "SyncRunner", "ThreadRunner", "LatestJob"]


class Runner(Protocol):
    """Runs ``fn()`` somewhere and calls ``on_done(value)`` or ``on_error(exc)`` on the
    thread that owns the session (the GUI thread); ``post(callback)`` runs a callback there."""

    def submit(self, fn: Callable[[], Any], on_done: Callable[[Any], None],
               on_error: Callable[[BaseException], None], label: str = "") -> None: ...

    def post(self, callback: Callable[[], object]) -> None: ...


class SyncRunner:
    """Runs the job immediately in the caller's thread (tests, scripts, benchmarks)."""

    def submit(self, fn: Callable[[], Any], on_done: Callable[[Any], None],
               on_error: Callable[[BaseException], None], label: str = "") -> None:
        try:
            value = fn()
        except BaseException as err:  # noqa: BLE001 - routed to the session's error handler
            on_error(err)
            return
        on_done(value)

    def post(self, callback: Callable[[], object]) -> None:
        callback()


class ThreadRunner:
    """Runs jobs in daemon threads and hands the callbacks to ``deliver`` (default: call them
    in the worker thread). A GUI toolkit passes its "call on the main thread" as ``deliver``."""

    def __init__(self, deliver: Callable[[Callable[[], object]], None] | None = None) -> None:
        self._deliver = deliver or (lambda f: f())

    def submit(self, fn: Callable[[], Any], on_done: Callable[[Any], None],
               on_error: Callable[[BaseException], None], label: str = "") -> None:
        def work() -> None:
            try:
                value = fn()
            except BaseException as err:  # noqa: BLE001
                def deliver(e: BaseException = err) -> None:
                    on_error(e)

                self._deliver(deliver)
                return
            self._deliver(lambda: on_done(value))

        threading.Thread(target=work, name=f"session-{label or 'job'}", daemon=True).start()

    def post(self, callback: Callable[[], object]) -> None:
        self._deliver(callback)


class _Request:
    __slots__ = ("fn", "on_done", "on_error", "on_settled", "label", "epoch", "on_progress")

    def __init__(self, fn: Callable[..., Any], on_done: Callable[[Any], None],
                 on_error: Callable[[BaseException], None], on_settled: Callable[[], None] | None,
                 label: str, epoch: int, on_progress: Callable[[Any], None] | None = None) -> None:
        self.fn, self.on_done, self.on_error = fn, on_done, on_error
        self.on_settled, self.label, self.epoch = on_settled, label, epoch
        self.on_progress = on_progress


class LatestJob:
    """One kind of job on ``runner`` where the latest request wins (see the module docstring).

    ``submit(fn, on_done, on_error, label=..., on_settled=...)``: ``on_done(value)`` or
    ``on_error(exc)`` run only for the latest request (with ``coalesce``, ``on_done`` also for
    a superseded one that finished: see the module docstring); ``on_settled()`` runs for every
    request that was started, when it ends (busy counters). :meth:`drop` makes every request
    made so far stale (a new clip replaces the one they were for).
    """

    def __init__(self, runner: Runner, *, coalesce: bool = False) -> None:
        self.runner = runner
        self.coalesce = bool(coalesce)
        self._latest: _Request | None = None
        self._running = 0
        self._queued: _Request | None = None
        self._epoch = 0                 # bumped by drop(): older requests are stale

    @property
    def busy(self) -> bool:
        """A job of this kind runs or waits to run."""
        return self._running > 0 or self._queued is not None

    def submit(self, fn: Callable[..., Any], on_done: Callable[[Any], None],
               on_error: Callable[[BaseException], None], *, label: str = "",
               on_settled: Callable[[], None] | None = None,
               on_progress: Callable[[Any], None] | None = None) -> None:
        req = _Request(fn, on_done, on_error, on_settled, label, self._epoch, on_progress)
        self._latest = req
        if self.coalesce and self._running:
            self._queued = req          # replaces an older queued request, never started
            return
        self._start(req)

    def drop(self) -> None:
        """Results of the requests made so far are not wanted any more."""
        self._latest = None
        self._queued = None
        self._epoch += 1

    def _start(self, req: _Request) -> None:
        self._running += 1
        fn = req.fn
        progress = req.on_progress
        if progress is not None:
            def report(value: Any) -> bool:
                if req is not self._latest:   # a racy read is fine: the post re-checks
                    return False
                self.runner.post(lambda: req is self._latest and progress(value))
                return True

            fn = lambda: req.fn(report)  # noqa: E731
        self.runner.submit(fn, lambda value: self._finish(req, req.on_done, value),
                           lambda err: self._finish(req, req.on_error, err), req.label)

    def _finish(self, req: _Request, callback: Callable[[Any], None], arg: Any) -> None:
        self._running -= 1
        if req.on_settled is not None:
            req.on_settled()
        queued, self._queued = self._queued, None
        if req is self._latest or (self.coalesce and callback is req.on_done
                                   and req.epoch == self._epoch):
            callback(arg)
        if queued is not None:
            self._start(queued)
