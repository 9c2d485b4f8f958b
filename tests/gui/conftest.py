"""pytest-qt fixtures for the studio under Xvfb (pytest-xvfb starts the X server).

Everything here is marked ``gui`` (deselect with ``-m "not gui"``). Settings go to a
temporary INI file, never the user's.
"""

from __future__ import annotations

import os

os.environ["QT_QPA_PLATFORM"] = "xcb"          # before Qt is imported: the 3D view needs X

import shutil
import subprocess

import numpy as np
import pytest

from tests.gui.helpers import open_window, record_errors
from tests.helpers import write_tone


@pytest.fixture(scope="session", autouse=True)
def pyqtgraph_options():
    """pyqtgraph's options as the studio sets them at start, before any test makes a plot."""
    from memorytalker_studio.plotkit import configure_pyqtgraph

    configure_pyqtgraph()


def pytest_collection_modifyitems(config, items):
    no_x = None if os.environ.get("DISPLAY") else pytest.mark.skip(
        reason="no X server: install xvfb (pytest-xvfb starts it) to run the GUI tests")
    for item in items:
        if "tests/gui" in str(item.fspath).replace(os.sep, "/"):
            item.add_marker(pytest.mark.gui)
            if no_x is not None:
                item.add_marker(no_x)


@pytest.fixture(scope="session")
def gui_assets(tmp_path_factory):
    """A tiny real checkpoint, a short speech (espeak-ng) or tone clip, broken inputs."""
    from memorytalker.testing import tiny_checkpoint

    d = tmp_path_factory.mktemp("studio")
    ckpt = tiny_checkpoint(d / "model", output_scale=0.0003)   # small, smooth motion: cheap renders
    clip = d / "clip.wav"
    espeak = shutil.which("espeak-ng")
    ok = False
    if espeak:
        ok = subprocess.run([espeak, "-w", str(clip), "-s", "170", "Hello, the studio plays this."],
                            capture_output=True).returncode == 0
    if not ok:
        write_tone(clip, 2.0, 180.0, env_hz=4.0)
    empty = d / "empty.wav"
    empty.write_bytes(b"")
    text = d / "notes.wav"
    text.write_text("definitely not audio\n" * 50)
    bad_tpl = d / "small_template.npy"
    np.save(bad_tpl, np.zeros((12, 3), np.float32))
    return {"ckpt": ckpt, "clip": clip, "empty": empty, "text": text, "bad_tpl": bad_tpl, "dir": d}


@pytest.fixture
def settings(tmp_path):
    from PySide6.QtCore import QSettings

    QSettings.setPath(QSettings.Format.IniFormat, QSettings.Scope.UserScope, str(tmp_path / "user"))
    return QSettings(str(tmp_path / "studio.ini"), QSettings.Format.IniFormat)


@pytest.fixture
def errors(monkeypatch):
    """Replaces the error dialog: records messages instead of blocking."""
    return record_errors(monkeypatch, "memorytalker_studio.window")


@pytest.fixture
def sync_session(gui_assets):
    """A Session on the tiny model + clip, computed synchronously (no window)."""
    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.jobs import SyncRunner
    from memorytalker.studio.session import Session

    s = Session(SyncRunner(), TimerClock())
    s.open_checkpoint(gui_assets["ckpt"])
    s.open_audio(gui_assets["clip"])
    assert s.result is not None and s.last_error is None
    yield s
    s.close()


@pytest.fixture
def window(qtbot, gui_assets, settings, errors):
    """The studio window on the tiny model + clip, loaded through the Qt thread-pool runner."""
    win = open_window(qtbot, gui_assets, settings)
    yield win
    win.close()
