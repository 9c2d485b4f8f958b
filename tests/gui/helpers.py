"""Plain helpers shared by the studio's tests: ``from tests.gui.helpers import wait_idle, ...``.

Its fixtures (``gui_assets``, ``settings``, ``errors``, ``sync_session``, ``window``) are in
``tests/gui/conftest.py``, which also sets ``QT_QPA_PLATFORM`` before Qt is imported; these
helpers import Qt only when called.
"""

from __future__ import annotations


def wait_idle(qtbot, win, timeout=30000):
    """Wait until no session job runs and no override decode is pending."""
    qtbot.waitUntil(lambda: win.runner.idle and not win.session.decode_pending, timeout=timeout)


def open_window(qtbot, gui_assets, settings, size=(1400, 900)):
    """The studio window at ``size`` (width, height px) on the tiny model + clip, loaded through
    the Qt thread-pool runner (the caller closes it)."""
    import pyvista as pv

    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.session import Session
    from memorytalker_studio.runner import QtRunner
    from memorytalker_studio.window import MainWindow

    pv.global_theme.multi_samples = 0
    runner = QtRunner()
    session = Session(runner, TimerClock())
    win = MainWindow(session, settings=settings)
    win.runner = runner
    qtbot.addWidget(win)
    win.resize(*size)
    win.show()
    qtbot.waitExposed(win)
    session.open_checkpoint(gui_assets["ckpt"])
    session.open_audio(gui_assets["clip"])
    qtbot.waitUntil(lambda: session.result is not None, timeout=60000)
    wait_idle(qtbot, win)
    return win


def record_errors(monkeypatch, *modules: str) -> list[str]:
    """Replace ``QMessageBox.critical`` as each of ``modules`` (e.g. ``"memorytalker_studio.window"``) calls it:
    the messages are recorded in the returned list instead of blocking the test."""
    from PySide6.QtWidgets import QMessageBox

    shown: list[str] = []

    def critical(parent, title, text, *a, **k):
        shown.append(text)
        return QMessageBox.StandardButton.Ok

    for mod in modules:
        monkeypatch.setattr(f"{mod}.QMessageBox.critical", critical)
    return shown


def hover(plot, x: float, y: float) -> None:
    """Move the mouse to data point (x, y) of pyqtgraph ``plot`` (what the scene reports)."""
    from PySide6.QtCore import QPointF

    vb = plot.getViewBox()
    plot.scene().sigMouseMoved.emit(vb.mapViewToScene(QPointF(x, y)))
