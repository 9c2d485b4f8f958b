"""A release checkpoint (.pth) opened in the studio: the import dialog, the converted model
in the window, index-labelled slots and the inspector's recognised phones (pytest-qt, Xvfb)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from tests.gui.conftest import wait_idle

DATA = Path(__file__).resolve().parents[1] / "data" / "release_tiny"


def _obj(tmp_path: Path) -> Path:
    from scipy.spatial import ConvexHull

    v = np.load(DATA / "template.npy")
    path = tmp_path / "head.obj"
    path.write_text("".join(f"v {x:.7f} {y:.7f} {z:.7f}\n" for x, y, z in v) +
                    "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in ConvexHull(v).simplices))
    return path


@pytest.mark.slow
def test_open_release_pth_in_the_studio(qtbot, window, tmp_path, monkeypatch, errors):
    from app.import_dialog import ImportReleaseDialog
    from app.inspector import SlotInspector

    monkeypatch.setenv("MEMORYTALKER_CACHE", str(tmp_path / "cache"))
    pth = DATA / "vocaset" / "state_dict.pth"
    # the dialog: dataset read from the file, subjects of a templates.pkl offered
    dlg = ImportReleaseDialog(pth, window, template=DATA / "templates.pkl")
    qtbot.addWidget(dlg)
    assert dlg.dataset.currentText() == "vocaset"
    assert dlg.subject.isEnabled() and dlg.subject.currentText() == "SUBJ"
    assert dlg.values()["template"].endswith("templates.pkl:SUBJ") and dlg.values()["stage"] == "auto"
    dlg.hubert.setText(str(DATA / "hubert_config.json"))

    window.dialogs_enabled = False           # the dialog's values as given, no modal loop
    monkeypatch.setattr("app.import_dialog.ImportReleaseDialog.values", lambda self: {
        "dataset": "vocaset", "template": str(_obj(tmp_path)), "stage": "auto",
        "hubert_config": str(DATA / "hubert_config.json")})
    window.open_path(pth)
    s = window.session
    qtbot.waitUntil(lambda: s.engine is not None and s.engine.config.variant == "release", timeout=120000)
    wait_idle(qtbot, window, timeout=120000)
    assert not errors, errors
    assert s.result is not None and s.result.vertices.shape[1] == 100
    assert s.engine.triangles is not None                     # the OBJ's faces came along
    assert s.engine.slot_labels[:3] == ["slot 0", "slot 1", "slot 2"]

    insp = SlotInspector(s)
    qtbot.addWidget(insp)
    insp.resize(900, 500)
    insp.show()
    try:
        insp.show_slot(int(np.asarray(s.result.key_address).mean(0).argmax()))
        qtbot.waitUntil(lambda: "bundled phone recogniser" in insp.text.toPlainText(), timeout=120000)
        qtbot.waitUntil(lambda: insp.idle, timeout=120000)
        text = insp.text.toPlainText()
        assert "what slot" in text and "fires on" in text and "not ground truth" in text
        out = Path(os.environ.get("MEMORYTALKER_SHOTS", tmp_path))
        window.grab().save(str(out / "release_window.png"))
        insp.grab().save(str(out / "release_inspector.png"))
    finally:
        insp.shutdown()
