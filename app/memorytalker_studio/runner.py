"""A Qt thread-pool runner for :class:`memorytalker.studio.session.Session`.

Jobs run in ``QThreadPool`` worker threads; their ``on_done``/``on_error`` callbacks are
delivered on the GUI thread through a queued signal, so the session and every widget are only
touched from the GUI thread (rendering included). The workers and the GUI thread run torch with
:data:`memorytalker.utils.device.STUDIO_TORCH_THREADS` intra-op threads.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from PySide6.QtCore import QObject, QRunnable, QThreadPool, Signal, Slot

from memorytalker.utils.device import STUDIO_TORCH_THREADS, limit_torch_threads

log = logging.getLogger(__name__)


class _Bridge(QObject):
    """Lives in the GUI thread; a signal emitted from a worker runs the callable here."""

    call = Signal(object)

    def __init__(self) -> None:
        super().__init__()
        self.call.connect(self._run)

    @Slot(object)
    def _run(self, fn: Callable[[], None]) -> None:
        fn()


class _Job(QRunnable):
    def __init__(self, fn, on_done, on_error, bridge: _Bridge, runner: QtRunner) -> None:
        super().__init__()
        self.fn, self.on_done, self.on_error = fn, on_done, on_error
        self.bridge, self.runner = bridge, runner
        self.setAutoDelete(True)

    def run(self) -> None:  # worker thread
        try:
            limit_torch_threads(self.runner.torch_threads)
            value = self.fn()
        except BaseException as err:  # noqa: BLE001 - handed to the session
            on_error = self.on_error

            def deliver(e: BaseException = err) -> None:
                self.runner._finish(on_error, e)

            self._deliver(deliver)
            return
        on_done = self.on_done
        self._deliver(lambda: self.runner._finish(on_done, value))

    def _deliver(self, fn: Callable[[], None]) -> None:
        if self.runner.closed:           # the studio is closing: nobody left to tell
            return
        try:
            self.bridge.call.emit(fn)
        except RuntimeError:             # the bridge went with the window ("source deleted")
            log.debug("a job finished after the studio closed; its result is dropped")


class QtRunner:
    """Session runner on a private ``QThreadPool`` (``max_threads`` workers, default 2);
    ``torch_threads``: intra-op threads of torch in the workers and in the GUI thread that
    makes the runner (see :data:`~memorytalker.utils.device.STUDIO_TORCH_THREADS`)."""

    def __init__(self, max_threads: int = 2, torch_threads: int = STUDIO_TORCH_THREADS) -> None:
        self.torch_threads = int(torch_threads)
        limit_torch_threads(self.torch_threads)       # the GUI thread computes frames too
        self.pool = QThreadPool()
        self.pool.setMaxThreadCount(max_threads)
        self._bridge = _Bridge()
        self.pending = 0   # jobs submitted whose callbacks have not run yet
        self.closed = False  # shut down: finished jobs deliver nothing

    def submit(self, fn: Callable[[], Any], on_done: Callable[[Any], None],
               on_error: Callable[[BaseException], None], label: str = "") -> None:
        self.pending += 1
        self.pool.start(_Job(fn, on_done, on_error, self._bridge, self))

    def post(self, callback: Callable[[], object]) -> None:
        """Run ``callback`` on the GUI thread (from any thread; nothing once shut down)."""
        if self.closed:
            return
        try:
            self._bridge.call.emit(callback)
        except RuntimeError:
            log.debug("a job reported after the studio closed; dropped")

    def _finish(self, callback: Callable[[Any], None], value: Any) -> None:
        self.pending -= 1
        callback(value)

    @property
    def idle(self) -> bool:
        """True when no job is running or waiting for its callback."""
        return self.pending == 0

    def shutdown(self, timeout_ms: int = 5000) -> bool:
        """Deliver no more callbacks and wait up to ``timeout_ms`` for the running jobs;
        True when none runs any more (a backbone load or a long encode cannot be stopped
        from outside: the studio then ends the process without waiting for it)."""
        self.closed = True
        return bool(self.pool.waitForDone(timeout_ms))

    @property
    def running(self) -> bool:
        """True while a worker still runs a job."""
        return self.pool.activeThreadCount() > 0
