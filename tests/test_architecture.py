"""The architecture contracts in pyproject.toml (import-linter): the core never imports Qt, and
its modules import only from their own layer and the layers below (docs/ARCHITECTURE.md).

``lint-imports`` reads ``[tool.importlinter]``; these tests run it on the tree, and on a copy of
the core with one forbidden import added (a Qt import, an upward import), to show that each
contract really breaks then.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from tests.helpers import ROOT

LAYERS = "The core's layers (docs/ARCHITECTURE.md)"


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
    assert f"{LAYERS} KEPT" in proc.stdout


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


@pytest.mark.parametrize(("module", "line"), [
    ("media/face.py", "from memorytalker.data.faceformer import parse_sequence_name"),       # media.face -> data
    ("model/closure.py", "    from memorytalker.phonetics.visemes import PARTING_CHANNELS\n"
                         "    from memorytalker.studio.inspection import top_slots"),         # model -> studio, late
    ("evaluation/evaluate.py", "    from memorytalker.studio.speaker_map import pca_2d"),     # evaluation -> studio
    ("utils/events.py", "import memorytalker.media.audio"),                                    # utils -> media
    ("cli.py", "from memorytalker.testing import tiny_checkpoint"),                             # independent siblings
])
def test_layers_break_on_an_upward_import(tmp_path, module, line):
    shutil.copytree(ROOT / "memorytalker", tmp_path / "memorytalker",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / "memorytalker" / module
    code = line if not line.startswith(" ") else f"def _late():\n{line}\n"
    target.write_text(target.read_text() + "\n\n" + code + "\n")
    proc = _lint(tmp_path, tmp_path / "pyproject.toml")
    assert proc.returncode != 0 and f"{LAYERS} BROKEN" in proc.stdout, proc.stdout + proc.stderr
    assert "The core (memorytalker) is Qt-free KEPT" in proc.stdout
    assert "memorytalker." + module.removesuffix(".py").replace("/", ".") in proc.stdout


def test_every_module_has_a_layer():
    """Each module and package of the core is in a layer, itself or through its package (a
    module outside every layer may import anything): a new one is placed in pyproject.toml."""
    contracts = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    (layers,) = [c["layers"] for c in contracts if c["name"] == LAYERS]
    named = {m.strip() for layer in layers for m in layer.replace("|", ":").split(":")}

    def unplaced(folder: Path, dotted: str) -> list[str]:
        out = []
        for child in sorted(folder.iterdir()):
            if child.name == "__init__.py" or not (child.suffix == ".py" or (child / "__init__.py").is_file()):
                continue
            name = f"{dotted}.{child.name.removesuffix('.py')}"
            if name not in named:
                out += unplaced(child, name) if child.is_dir() else [name]
        return out

    assert unplaced(ROOT / "memorytalker", "memorytalker") == []
