"""The studio window under Xvfb on a tiny real model: play, step, overrides, errors."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import Qt

from tests.gui.helpers import wait_idle

pytestmark = pytest.mark.gui


def test_window_shows_clip_and_plays(window, qtbot):
    s = window.session
    assert s.result is not None and s.n_frames > 20
    np.testing.assert_allclose(window.view.points(), s.result.vertices[0], atol=1e-6)
    assert window.transport.slider.maximum() == s.n_frames - 1
    s.play()
    qtbot.waitUntil(lambda: s.frame >= 5, timeout=10000)
    assert window.timer.isActive()
    window.commands.trigger("transport.play")        # toggles: pause
    assert not s.playing and not window.timer.isActive()
    f = s.frame
    qtbot.wait(150)
    assert s.frame == f
    np.testing.assert_allclose(window.view.points(), s.result.vertices[f], atol=1e-6)
    assert window.transport.slider.value() == f
    assert window.waveform.playhead.value() == pytest.approx(f / s.fps)
    assert window.keys.heat.playhead.value() == pytest.approx(f + 0.5)


def test_frame_steps_by_keys_and_actions(window, qtbot):
    s = window.session
    from PySide6.QtWidgets import QApplication

    window.activateWindow()
    qtbot.waitUntil(lambda: QApplication.activeWindow() is window, timeout=5000)
    s.seek(0)
    qtbot.keyClick(window, Qt.Key.Key_Right)
    assert s.frame == 1
    qtbot.keyClick(window, Qt.Key.Key_Period)
    assert s.frame == 2
    qtbot.keyClick(window, Qt.Key.Key_Right, Qt.KeyboardModifier.ShiftModifier)
    assert s.frame == 12
    qtbot.keyClick(window, Qt.Key.Key_Comma)
    qtbot.keyClick(window, Qt.Key.Key_Left)
    assert s.frame == 10
    qtbot.keyClick(window, Qt.Key.Key_End)
    assert s.frame == s.n_frames - 1
    qtbot.keyClick(window, Qt.Key.Key_Home)
    assert s.frame == 0
    window.commands.trigger("transport.forward10")
    window.commands.trigger("transport.back")
    assert s.frame == 9
    np.testing.assert_allclose(window.view.points(), s.result.vertices[9], atol=1e-6)
    # Space toggles playback even while a spin box has the focus
    window.style_panel.slot_weight.setFocus()
    qtbot.keyClick(window.style_panel.slot_weight, Qt.Key.Key_Space)
    assert s.playing
    qtbot.keyClick(window, Qt.Key.Key_Space)
    assert not s.playing
    # loop in/out and L
    s.seek(5)
    qtbot.keyClick(window, Qt.Key.Key_BracketLeft)
    s.seek(15)
    qtbot.keyClick(window, Qt.Key.Key_BracketRight)
    qtbot.keyClick(window, Qt.Key.Key_L)
    assert s.loop and s.loop_range == (5, 15)
    assert window.commands["transport.loop"].isChecked()
    qtbot.keyClick(window, "?")
    assert window._shortcut_dialog.isVisible()
    window._shortcut_dialog.close()


def test_style_slider_updates_mesh_while_playing(window, qtbot):
    s = window.session
    old = s.result
    s.play()
    qtbot.waitUntil(lambda: s.frame >= 2, timeout=10000)
    window.style_panel.set_slider_scale(2.5)
    qtbot.waitUntil(lambda: s.result is not old and not s.decode_pending, timeout=20000)
    assert s.result.overrides.style_scale == pytest.approx(2.5)
    assert s.playing
    f1 = s.frame
    qtbot.waitUntil(lambda: s.frame > f1 or not s.playing, timeout=10000)
    s.pause()
    f = s.frame
    shown = window.view.points()
    np.testing.assert_allclose(shown, s.result.vertices[f], atol=1e-6)
    assert np.abs(shown - old.vertices[f]).max() > 1e-6
    assert "2.50" in window.style_panel.scale_value.text()
    np.testing.assert_allclose(window.style_panel.used_bars.values, s.result.style_weights)


@pytest.mark.slow
def test_generic_toggle_and_slot_override_change_mesh(window, qtbot):
    s = window.session
    s.seek(10)
    before = window.view.points()
    window.commands.trigger("style.generic")
    qtbot.waitUntil(lambda: s.result.overrides.generic and not s.decode_pending, timeout=20000)
    after = window.view.points()
    assert np.abs(after - before).max() > 1e-6
    np.testing.assert_allclose(after, s.result.vertices[10], atol=1e-6)
    window.commands.trigger("style.reset")
    qtbot.waitUntil(lambda: not s.result.overrides.generic and not s.decode_pending, timeout=20000)
    assert not window.commands["style.generic"].isChecked()
    np.testing.assert_allclose(window.view.points(), before, atol=1e-5)
    window.style_panel.slot_combo.setCurrentIndex(2)
    window.style_panel.slot_weight.setValue(3.0)
    qtbot.waitUntil(lambda: s.result.overrides.slot_weights == ((2, 3.0),) and not s.decode_pending,
                    timeout=20000)
    assert s.result.style_weights[2] == pytest.approx(3.0)


@pytest.mark.parametrize("bad", ["empty", "text"])
def test_broken_audio_shows_dialog_and_keeps_clip(window, qtbot, gui_assets, errors, bad):
    s = window.session
    path, result = s.audio_path, s.result
    window.open_path(gui_assets[bad])
    qtbot.waitUntil(lambda: len(errors) == 1, timeout=30000)
    assert gui_assets[bad].name in errors[0]
    assert s.audio_path == path and s.result is result
    s.play()                                  # still working with the previous clip
    qtbot.waitUntil(lambda: s.frame >= 3, timeout=10000)
    s.pause()


def test_mismatched_template_shows_dialog_and_keeps_template(window, qtbot, gui_assets, errors):
    s = window.session
    tpl = s.engine.template.copy()
    window.open_path(gui_assets["bad_tpl"])
    qtbot.waitUntil(lambda: len(errors) == 1, timeout=20000)
    assert "(12, 3)" in errors[0]
    np.testing.assert_array_equal(s.engine.template, tpl)
    assert s.template_path is None


def test_view_options_and_panels(window, qtbot, tmp_path):
    s = window.session
    s.seek(8)
    for preset in ("three_quarter", "side", "mouth", "front"):
        window.commands.trigger(f"view.camera.{preset}")
        assert window.view.camera == preset
    window.commands.trigger("view.displacement")
    assert window.view.scene.scalars_enabled
    np.testing.assert_allclose(window.view.points(), s.result.vertices[8], atol=1e-6)
    window.commands.trigger("view.wireframe")
    assert window.view.scene.actor.prop.style.lower().startswith("wire")
    window.commands.trigger("view.lightkit")
    assert window.view.lighting == "light_kit"
    assert window.view.plotter.renderer.GetLights().GetNumberOfItems() >= 3
    window.commands.trigger("view.lightkit")
    assert window.view.lighting == "studio"     # the export's lights (the one scene setup)
    window.commands.trigger("view.mel")
    assert window.waveform.mel.isVisible() and window.waveform.mel.image.shape[0] == 80
    shot = window.save_screenshot(tmp_path / "view.png")
    assert shot.exists() and shot.stat().st_size > 1000
    whole = window.save_screenshot(tmp_path / "win.png", window=True)
    img = window.grab().toImage()
    assert whole.exists() and img.width() > 800
    window.commands.trigger("help.shortcuts")
    table = window._shortcut_dialog.findChild(__import__("PySide6.QtWidgets").QtWidgets.QTableWidget)
    assert table.rowCount() > 15
    qtbot.wait(50)
    assert table.columnWidth(0) + table.columnWidth(1) >= table.viewport().width() - 2  # filled
    window._shortcut_dialog.close()
    ids = set(window.commands)
    assert {"transport.play", "transport.loop_in", "file.screenshot", "file.export"} <= ids
    assert all(window.commands[i].text() for i in ids)


def test_settings_persist(window, qtbot, settings):
    window.set_camera("side")
    window.commands["transport.loop"].setChecked(True)
    window.close()
    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.jobs import SyncRunner
    from memorytalker.studio.session import Session
    from memorytalker_studio.window import MainWindow

    again = MainWindow(Session(SyncRunner(), TimerClock()), settings=settings)
    qtbot.addWidget(again)
    assert again.view.camera == "side" and again.session.loop
    assert again.commands["transport.loop"].isChecked()
    again.close()


@pytest.mark.slow
def test_export_dialog_writes_video(window, qtbot, tmp_path):
    if not window.commands["file.export"].isEnabled():
        pytest.skip("memorytalker.media.export not available")
    from memorytalker_studio.export_dialog import ExportDialog

    dlg = ExportDialog(window.session, window, folder=str(tmp_path))
    qtbot.addWidget(dlg)
    dlg.width_spin.setValue(128)
    dlg.height_spin.setValue(112)
    dlg.start()
    qtbot.waitUntil(lambda: not dlg.running, timeout=90000)
    assert dlg.error is None, dlg.error
    assert dlg.output_path is not None and dlg.output_path.stat().st_size > 1000
    assert dlg.output_path.with_suffix(".run.json").exists()
    # one provenance: audio_sha256 is the audio file's sha256, as `memorytalker export` writes it
    import json

    from memorytalker.utils.files import sha256_file

    doc = json.loads(dlg.output_path.with_suffix(".run.json").read_text())
    assert doc["audio_sha256"] == sha256_file(window.session.audio_path)
    assert doc["checkpoint_sha256"] == window.session.engine.checkpoint_sha256
    assert doc["extra"]["command"] == "studio export" and doc["extra"]["outputs"] == [str(dlg.output_path)]


def test_broken_checkpoint_keeps_engine_and_recent_menu(window, qtbot, gui_assets, errors):
    s = window.session
    engine = s.engine
    bad = gui_assets["dir"] / "broken.safetensors"
    bad.write_bytes(b"\x00" * 64)
    window.open_path(bad)
    qtbot.waitUntil(lambda: len(errors) == 1, timeout=20000)
    assert "broken.safetensors" in errors[0]
    assert s.engine is engine and s.result is not None
    recent = [a.text() for a in window.recent_menu.actions()]
    assert str(bad.resolve()) in recent


def test_drop_audio_file_opens_it(window, qtbot, gui_assets, tmp_path):
    import shutil

    from PySide6.QtCore import QMimeData, QPointF, QUrl
    from PySide6.QtGui import QDropEvent

    s = window.session
    other = tmp_path / "dropped.wav"
    shutil.copy(gui_assets["clip"], other)
    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(other))])
    ev = QDropEvent(QPointF(10, 10), Qt.DropAction.CopyAction, mime, Qt.MouseButton.LeftButton,
                    Qt.KeyboardModifier.NoModifier)
    window.dropEvent(ev)
    qtbot.waitUntil(lambda: s.audio_path == other and window.runner.idle, timeout=30000)
    assert s.result is not None and s.frame == 0


def test_another_checkpoint_leaves_nothing_of_the_last_one(window, qtbot, tmp_path):
    """After another checkpoint opened, the ARKit dock kept the last model's curves, their
    names and its fit error, and the Style dock's title bar the last model's read-out."""
    from memorytalker.testing import tiny_checkpoint, uv_sphere

    arkit = window.arkit_panel
    window.docks["arkit"].raise_()
    qtbot.waitUntil(lambda: arkit.fit is not None, timeout=60000)
    assert "lip fit error" in arkit.plot._mt_title[0] and arkit.legend.isVisible()
    bar = window.docks["style"].titleBarWidget()
    window.style_panel.readout.emit("slot 3   predicted w_s = 0.500")   # a hover read-out
    assert bar.readout.text()
    v, f = uv_sphere()
    other = tiny_checkpoint(tmp_path / "sphere", template=v, triangles=f, output_scale=0.0003)
    window.session.open_checkpoint(other)
    qtbot.waitUntil(lambda: window.session.engine.checkpoint_path == other
                    and window.session.result is not None
                    and window.session.result.template.shape[0] == len(v), timeout=60000)
    wait_idle(qtbot, window)
    assert bar.readout.text() == ""
    assert arkit.fit is None and "fit error" not in arkit.plot._mt_title[0]
    assert not arkit.legend.isVisible() and all(c.getData()[0] is None or len(c.getData()[0]) == 0
                                               for c in arkit.curves)
    assert "no ARKit basis" in arkit.note.text()


def test_log_records_reach_the_log_dock_and_warnings_the_status_bar(window, qtbot):
    """The core's and the GUI's loggers feed the log dock; a warning also shows in the status
    bar (through the handler's public ``signals``), an info record does not."""
    import logging

    logging.getLogger("memorytalker.studio").info("an info record for the dock")
    logging.getLogger("memorytalker_studio.window").warning("a warning for the status bar")
    qtbot.waitUntil(lambda: "a warning for the status bar" in window.log_panel.toPlainText(), timeout=5000)
    assert "an info record for the dock" in window.log_panel.toPlainText()
    assert window.statusBar().currentMessage() == "warning: a warning for the status bar"
