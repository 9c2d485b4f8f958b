"""The architecture contracts in pyproject.toml (import-linter): the core never imports Qt.

``lint-imports`` reads ``[tool.importlinter]``; this test runs it on the tree, and on a copy of
the core with one Qt import added, to show that the contract really breaks then.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _lint(cwd: Path, config: Path) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("lint-imports")
    if not exe.exists():
        pytest.fail("lint-imports is missing: pip install -e '.[dev]' installs import-linter")
    env = {**os.environ, "PYTHONPATH": str(cwd)}
    return subprocess.run([str(exe), "--no-cache", str(config)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_core_is_qt_free():
    proc = _lint(ROOT, ROOT / "pyproject.toml")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "The core (memorytalker) is Qt-free KEPT" in proc.stdout


@pytest.mark.parametrize("line", ["import pyqtgraph", "from PySide6.QtCore import QTimer",
                                  "    from pyvistaqt import QtInteractor"])
def test_contract_breaks_on_a_qt_import(tmp_path, line):
    shutil.copytree(ROOT / "memorytalker", tmp_path / "memorytalker",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / "memorytalker" / "studio" / "session.py"
    code = line if not line.startswith(" ") else f"def _late():\n{line}\n"
    target.write_text(target.read_text() + "\n\n" + code + "\n")
    proc = _lint(tmp_path, tmp_path / "pyproject.toml")
    assert proc.returncode != 0 and "BROKEN" in proc.stdout, proc.stdout + proc.stderr
    assert "memorytalker.studio.session" in proc.stdout
