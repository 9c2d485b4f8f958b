"""A release checkpoint (.pth) opened in the studio: the import dialog, the converted model
in the window, index-labelled slots and the inspector's recognised phones (pytest-qt, Xvfb)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from tests.gui.helpers import wait_idle
from tests.helpers import release_template_obj

DATA = Path(__file__).resolve().parents[1] / "data" / "release_tiny"


@pytest.mark.slow
def test_open_release_pth_in_the_studio(qtbot, window, tmp_path, monkeypatch, errors):
    from memorytalker_studio.import_dialog import ImportReleaseDialog
    from memorytalker_studio.inspection import SlotInspector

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
    monkeypatch.setattr("memorytalker_studio.import_dialog.ImportReleaseDialog.values", lambda self: {
        "dataset": "vocaset", "template": str(release_template_obj(tmp_path)), "stage": "auto",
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


def test_release_pane_plays_and_exports_beside_the_default(qtbot, window, tmp_path, monkeypatch, errors):
    """Issue 22: the comparison window plays a release checkpoint of another mesh (100
    vertices) beside the default-like model (4706), each pane on its own mesh; its export is
    what the window shows (each mesh, the chosen pane's sound), and the command it shows
    writes the same frames."""
    import argparse
    import shlex

    from PIL import Image

    from memorytalker.commands import export as export_cmd
    from memorytalker.media import export
    from memorytalker_studio.tools import COMPARE

    monkeypatch.setenv("MEMORYTALKER_CACHE", str(tmp_path / "cache"))
    window.settings.setValue("folders/export", str(tmp_path))
    window.commands.trigger("tools.compare")
    cw = window.tools[COMPARE]
    cw.add_checkpoint(DATA / "vocaset" / "state_dict.pth",
                      {"dataset": "vocaset", "template": str(release_template_obj(tmp_path)),
                       "hubert_config": str(DATA / "hubert_config.json")})
    qtbot.waitUntil(lambda: len(cw.panes) == 2 and cw.idle, timeout=120000)
    assert not cw.errors and not errors, (cw.errors, errors)
    main, rel = cw.panes
    assert (main.n_vertices, rel.n_vertices) == (4706, 100)
    cw.model.seek(10)
    for w, p in zip(cw.widgets, cw.panes, strict=True):                     # each pane draws its own mesh
        assert w.view.points().shape == (p.n_vertices, 3)
        np.testing.assert_allclose(w.view.points(), p.result.vertices[10], atol=1e-6)
    assert len(cw.widgets[1].view.scene.triangles) == len(rel.triangles)
    assert "100 vertices" in cw.widgets[1].readout.text().replace("\u00a0", " ")
    cw.model.end()
    assert cw.model.frame == cw.model.n_frames - 1 == max(main.n_frames, rel.n_frames) - 1
    out = os.environ.get("MEMORYTALKER_SHOTS")
    if out:
        cw.grab().save(str(Path(out) / "release_compare.png"))

    dlg = cw.export_dialog()
    qtbot.waitExposed(dlg)
    dlg.set_format("png_dir")
    dlg.path_edit.setText(str(tmp_path / "gui" / "cmp.mp4"))
    (tmp_path / "gui").mkdir()
    dlg.width_spin.setValue(64)
    dlg.height_spin.setValue(64)
    assert dlg.audio_combo.currentIndex() == 0                # the window's sound: pane 1
    shown = dlg.command_edit.toPlainText()
    assert shown.count("--pane ") == 1 and ".safetensors" in shown.split("--pane ", 1)[1]
    dlg.start()
    qtbot.waitUntil(lambda: bool(dlg.written) or dlg.error is not None, timeout=180000)
    assert dlg.error is None, dlg.error
    dlg.message_box.close()
    gui_frames = sorted((tmp_path / "gui" / "cmp_png").glob("*.png"))
    assert len(gui_frames) == cw.model.n_frames
    # the command the dialog shows, run as the CLI would: the same frames
    args = export_cmd.add_arguments(argparse.ArgumentParser()).parse_args(shlex.split(shown)[2:])
    cli_dir = tmp_path / "cli"
    cli_dir.mkdir()
    args = argparse.Namespace(**{**vars(args), "png_dir": cli_dir / "png", "run_json": cli_dir / "run.json"})
    assert export.run_export(args) == 0
    cli_frames = sorted((cli_dir / "png").glob("*.png"))
    assert len(cli_frames) == len(gui_frames)
    for k in (0, len(gui_frames) // 2, len(gui_frames) - 1):
        a = np.asarray(Image.open(gui_frames[k])).astype(int)
        b = np.asarray(Image.open(cli_frames[k])).astype(int)
        assert a.shape == (64, 128, 3) and np.abs(a - b).mean() < 1.0, k
        bg = a[0, 0]
        for half in (a[:, :64], a[:, 64:]):                   # a face in each pane
            assert (np.abs(half - bg).sum(axis=2) > 30).sum() > 50
