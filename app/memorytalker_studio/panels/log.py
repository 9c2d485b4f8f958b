"""The log panel: a read-only view of the ``memorytalker`` and ``memorytalker_studio`` loggers' records
(:class:`QtLogHandler` hands them to the GUI thread through a signal)."""

from __future__ import annotations

import logging

from PySide6.QtCore import QObject, Signal
from PySide6.QtGui import QFont
from PySide6.QtWidgets import QPlainTextEdit, QWidget


class LogSignals(QObject):
    """What a :class:`QtLogHandler` emits on the GUI thread: every formatted record
    (``message``) and the text of each warning or error (``warning``)."""

    message = Signal(str)
    warning = Signal(str)


class QtLogHandler(logging.Handler):
    """A logging handler that appends records to a QPlainTextEdit (thread-safe via a signal);
    ``signals.warning`` tells others of warnings (the main window's status bar)."""

    def __init__(self, view: QPlainTextEdit, level: int = logging.INFO) -> None:
        super().__init__(level)
        self.signals = LogSignals()
        self.signals.message.connect(view.appendPlainText)
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)-7s %(name)s: %(message)s",
                                            "%H:%M:%S"))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.signals.message.emit(self.format(record))
            if record.levelno >= logging.WARNING:
                self.signals.warning.emit(record.getMessage())
        except RuntimeError:  # the view was deleted
            pass


class LogPanel(QPlainTextEdit):
    """Read-only log view fed by :class:`QtLogHandler` on the ``memorytalker`` and
    ``memorytalker_studio`` loggers."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setReadOnly(True)
        self.setMaximumBlockCount(2000)
        self.setFont(QFont("DejaVu Sans Mono", 8))
        self.handler = QtLogHandler(self)
        self._loggers = [logging.getLogger("memorytalker"), logging.getLogger("memorytalker_studio")]
        for lg in self._loggers:
            lg.addHandler(self.handler)
            if lg.level == logging.NOTSET or lg.level > logging.INFO:
                lg.setLevel(logging.INFO)

    def detach(self) -> None:
        for lg in self._loggers:
            lg.removeHandler(self.handler)
