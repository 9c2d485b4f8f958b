"""Export from the GUI like from the CLI: every format with the current overrides and
template, the command the dialog shows writes the same files, and the comparison export
takes the sound of the pane chosen, a labelled strip, and says where it wrote."""

from __future__ import annotations

import json
import shlex
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests.gui.helpers import wait_idle

pytestmark = pytest.mark.gui


def _obj_vertices(path: Path) -> np.ndarray:
    return np.array([[float(x) for x in ln.split()[1:4]] for ln in path.read_text().splitlines()
                     if ln.startswith("v ")], dtype=np.float64)


def _decode_audio(mp4: Path) -> np.ndarray:
    from memorytalker.media.ffmpeg import ffmpeg_exe

    out = subprocess.run([ffmpeg_exe(), "-v", "error", "-i", str(mp4), "-f", "f32le", "-ac", "1",
                          "-ar", "16000", "pipe:1"], capture_output=True, check=True)
    return np.frombuffer(out.stdout, dtype="<f4")


def _first_frame(mp4: Path, width: int, height: int) -> np.ndarray:
    from memorytalker.media.ffmpeg import ffmpeg_exe

    out = subprocess.run([ffmpeg_exe(), "-v", "error", "-i", str(mp4), "-frames:v", "1", "-f",
                          "rawvideo", "-pix_fmt", "rgb24", "pipe:1"], capture_output=True, check=True)
    return np.frombuffer(out.stdout, np.uint8).reshape(height, width, 3)


@pytest.fixture
def overridden(window, qtbot, gui_assets, tmp_path):
    """The window with a style scale, a slot override and another template."""
    s = window.session
    tpl = tmp_path / "template.npy"
    np.save(tpl, (s.engine.template * np.float32(1.02)).astype(np.float32))
    s.open_template(tpl)
    wait_idle(qtbot, window)
    window.style_panel.set_scale_value(0.75)
    wait_idle(qtbot, window)
    s.set_slot_weight(2, 0.3)
    wait_idle(qtbot, window)
    assert s.result.overrides.style_scale == 0.75 and s.result.overrides.slot_weights == ((2, 0.3),)
    return window


@pytest.mark.slow
def test_gui_export_writes_every_format_with_the_overrides(overridden, qtbot, tmp_path):
    from memorytalker_studio.export_dialog import ExportDialog

    s = overridden.session
    dlg = ExportDialog(s, overridden, folder=str(tmp_path / "out"), file_name="take.mp4")
    (tmp_path / "out").mkdir()
    qtbot.addWidget(dlg)
    assert set(dlg.format_boxes) == {"video", "png_dir", "npy", "obj_dir", "ply_dir", "npz",
                                     "arkit_csv", "arkit_a2f", "arkit_json", "glb"}
    dlg.set_format("video", "png_dir", "npy", "obj_dir", "ply_dir", "npz", "arkit_json", "glb")
    dlg.width_spin.setValue(96)
    dlg.height_spin.setValue(80)
    dlg.start()
    qtbot.waitUntil(lambda: bool(dlg.written) or dlg.error is not None, timeout=180000)
    assert dlg.error is None, dlg.error
    out, n = tmp_path / "out", s.result.n_frames
    assert [p.name for p in dlg.written] == ["take.mp4", "take_png", "take.npy", "take.npz",
                                             "take_obj", "take_ply", "take.json", "take.glb",
                                             "take.wav", "take.run.json"]
    assert (out / "take.wav").exists()                             # the .glb's sound beside it
    assert len(list((out / "take_png").glob("frame_*.png"))) == n
    np.testing.assert_array_equal(np.load(out / "take.npy"), s.result.vertices.reshape(n, -1))
    z = np.load(out / "take.npz")
    assert float(z["style_scale"]) == 0.75 and z["style_weights"][2] == pytest.approx(0.3)
    assert len(list((out / "take_obj").glob("*.obj"))) == n == len(list((out / "take_ply").glob("*.ply")))
    np.testing.assert_allclose(_obj_vertices(out / "take_obj" / "frame_00003.obj"),
                               s.result.vertices[3], atol=1e-6)
    doc = json.loads((out / "take.run.json").read_text())
    assert doc["extra"]["glb"]["targets"] > 0 and doc["extra"]["arkit"]["path"] == str(out / "take.json")
    assert doc["overrides"]["style_scale"] == 0.75 and doc["overrides"]["slot_weights"] == {"2": 0.3}
    assert doc["extra"]["template"] == str(s.template_path)
    assert doc["extra"]["equivalent_command"] == dlg.command_text()
    text = dlg.message_box.text()
    assert dlg.message_box.isVisible() and all(str(p) in text for p in dlg.written)
    assert str(out / "take.wav") in doc["extra"]["outputs"]
    lip = doc["extra"]["arkit"]["lip_error_mm"]
    assert f"ARKit fit (take.json): lip error mean {lip['mean']:.3f} mm, max {lip['max']:.3f} mm" in text
    glb_err = doc["extra"]["glb"]["error_mm"]
    assert f"fit error mean {glb_err['mean']:.3f} mm" in text
    dlg.message_box.close()


@pytest.mark.slow
def test_the_shown_command_writes_the_same_files(overridden, qtbot, tmp_path):
    from memorytalker.cli import main as cli
    from memorytalker_studio.export_dialog import ExportDialog

    s = overridden.session
    gui, cmd_dir = tmp_path / "gui", tmp_path / "cli"
    gui.mkdir()
    cmd_dir.mkdir()
    dlg = ExportDialog(s, overridden, folder=str(gui), file_name="take.mp4")
    qtbot.addWidget(dlg)
    dlg.set_format("npy", "npz", "obj_dir", "arkit_csv")
    dlg.smooth_spin.setValue(0.25)
    dlg.timecode_edit.setText("10:20:30:15")
    shown = dlg.command_edit.toPlainText()
    assert shown == dlg.command_text() and shown.startswith("memorytalker export ")
    for part in ("--style-scale 0.75", "--slot 2=0.3", f"--template {s.template_path}",
                 f"--checkpoint {s.engine.checkpoint_path}", f"--npy {gui / 'take.npy'}",
                 f"--arkit {gui / 'take.csv'}", "--arkit-smoothness 0.25",
                 "--arkit-timecode-start 10:20:30:15"):
        assert part in shown, part
    dlg.start()
    qtbot.waitUntil(lambda: bool(dlg.written) or dlg.error is not None, timeout=60000)
    assert dlg.error is None, dlg.error
    dlg.message_box.close()
    # the same command, writing into another folder
    argv = [a.replace(str(gui), str(cmd_dir)) for a in shlex.split(shown)]
    assert cli(argv[1:]) == 0
    np.testing.assert_allclose(np.load(cmd_dir / "take.npy"), np.load(gui / "take.npy"), atol=2e-6)
    a, b = np.load(gui / "take.npz"), np.load(cmd_dir / "take.npz")
    for key in ("style_weights", "key_address", "retrieved"):
        np.testing.assert_allclose(b[key], a[key], atol=2e-5, err_msg=key)
    np.testing.assert_allclose(_obj_vertices(cmd_dir / "take_obj" / "frame_00005.obj"),
                               _obj_vertices(gui / "take_obj" / "frame_00005.obj"), atol=2e-6)
    rows = [(d / "take.csv").read_text().splitlines() for d in (cmd_dir, gui)]
    assert rows[0][0] == rows[1][0] and rows[0][1].startswith("10:20:30:15.000,61,")
    assert [r.split(",")[0] for r in rows[0]] == [r.split(",")[0] for r in rows[1]]
    doc = json.loads((cmd_dir / "take.run.json").read_text())
    assert doc["overrides"] == json.loads((gui / "take.run.json").read_text())["overrides"]


@pytest.mark.slow
def test_gui_export_carries_the_recordings_own_sound(window, qtbot, tmp_path):
    """A 48 kHz stereo recording: the mp4's sound is 48 kHz stereo, the Audio2Face JSON
    names it as its track; a timecode that is no timecode is refused before any work."""
    import soundfile as sf

    from memorytalker.media.ffmpeg import decode_audio
    from memorytalker_studio.export_dialog import ExportDialog

    t = np.arange(48000) / 48000
    clip = tmp_path / "take48k.wav"
    sf.write(clip, np.stack([0.3 * np.sin(2 * np.pi * 180 * t), 0.2 * np.sin(2 * np.pi * 260 * t)], 1)
             .astype(np.float32), 48000)
    s = window.session
    s.open_audio(clip)
    wait_idle(qtbot, window)
    (tmp_path / "out").mkdir()
    dlg = ExportDialog(s, window, folder=str(tmp_path / "out"), file_name="take.mp4")
    qtbot.addWidget(dlg)
    dlg.set_format("video", "arkit_a2f")
    assert not dlg.timecode_edit.isEnabled()                 # the CSV's alone
    dlg.width_spin.setValue(64)
    dlg.height_spin.setValue(64)
    dlg.start()
    qtbot.waitUntil(lambda: bool(dlg.written) or dlg.error is not None, timeout=120000)
    assert dlg.error is None, dlg.error
    dlg.message_box.close()
    back, sr = decode_audio(tmp_path / "out" / "take.mp4", 10.0)
    assert sr == 48000 and back.shape[1] == 2
    doc = json.loads((tmp_path / "out" / "take.a2f.json").read_text())
    assert doc["trackPath"] == str(clip.resolve()) and doc["numFrames"] == s.result.n_frames
    dlg2 = ExportDialog(s, window, folder=str(tmp_path / "out"), file_name="bad.mp4")
    qtbot.addWidget(dlg2)
    dlg2.set_format("arkit_csv")
    dlg2.timecode_edit.setText("25:00:00:00")
    dlg2.start()
    assert "out of range" in dlg2.error and not (tmp_path / "out" / "bad.csv").exists()


@pytest.mark.slow
def test_comparison_export_sound_strip_folder_and_message(window, qtbot, tmp_path):
    import soundfile as sf

    from memorytalker.media.render import PANE_COLORS
    from memorytalker_studio.tools import COMPARE

    t = np.arange(int(1.2 * 16000)) / 16000
    other = (0.3 * np.sin(2 * np.pi * 660 * t)).astype(np.float32)
    sf.write(tmp_path / "B_sentence01.wav", other, 16000)
    window.settings.setValue("folders/export", str(tmp_path))
    window.commands.trigger("tools.compare")
    cw = window.tools[COMPARE]
    cw.add_audio(tmp_path / "B_sentence01.wav")
    qtbot.waitUntil(lambda: len(cw.panes) == 2 and cw.idle, timeout=60000)
    dlg = cw.export_dialog()
    assert Path(dlg.path_edit.text()).parent == tmp_path          # not the audio folder
    assert [dlg.audio_combo.itemText(i) for i in range(dlg.audio_combo.count())] == [
        f"pane 1: {cw.panes[0].name}", f"pane 2: {cw.panes[1].name}", "no sound"]
    assert set(dlg.format_boxes) == {"video", "png_dir"}
    dlg.audio_combo.setCurrentIndex(1)                             # the second pane's sound
    dlg.strip_box.setChecked(True)
    dlg.width_spin.setValue(240)
    dlg.height_spin.setValue(400)                                  # a strip of 80 px: labelled
    dlg.start()
    qtbot.waitUntil(lambda: bool(dlg.written) or dlg.error is not None, timeout=180000)
    assert dlg.error is None, dlg.error
    mp4 = tmp_path / "comparison.mp4"
    assert dlg.written == [mp4, tmp_path / "comparison.run.json"]
    assert str(mp4) in dlg.message_box.text()
    dlg.message_box.close()
    sound = _decode_audio(mp4)
    main = window.session.audio
    n = min(sound.size, other.size, main.size) - 2000
    c_other = abs(np.corrcoef(sound[1000:n], other[1000:n])[0, 1])
    c_main = abs(np.corrcoef(sound[1000:n], main[1000:n])[0, 1])
    assert c_other > 0.8 > c_main                                  # pane 2's track, not pane 1's
    strip_h = max(48, 400 // 5)
    frame = _first_frame(mp4, 2 * 240, 400 + strip_h)
    for i in range(2):                                             # each strip: its pane colour band
        band = frame[400 + 1:400 + 3, i * 240 + 20:i * 240 + 220].reshape(-1, 3).mean(axis=0)
        rgb = np.array([int(PANE_COLORS[i][k:k + 2], 16) for k in (1, 3, 5)])
        assert np.abs(band - rgb).max() < 40, (i, band, rgb)
    doc = json.loads((tmp_path / "comparison.run.json").read_text())
    assert doc["extra"]["sound"] == str(tmp_path / "B_sentence01.wav")
    assert [p["name"] for p in doc["extra"]["panes"]] == [p.name for p in cw.panes]


def test_dialog_fits_a_laptop_screen(window, qtbot, monkeypatch):
    """With every format listed the dialog is about 830 px tall: on a 1280x800 screen it
    opens no taller than the screen with its options scrolling and Export in view; on this
    1920x1080 screen it shows every option."""
    from PySide6.QtCore import QRect

    from memorytalker_studio.export_dialog import ExportDialog

    dlg = ExportDialog(window.session, window, folder=".", file_name="take.mp4")
    qtbot.addWidget(dlg)
    dlg.show()
    qtbot.waitExposed(dlg)
    qtbot.wait(100)
    assert dlg.scroll_area.verticalScrollBar().maximum() == 0          # nothing hidden here
    assert dlg.height() > 760

    class Laptop:
        def availableGeometry(self):  # noqa: N802 - the QScreen name
            return QRect(0, 0, 1280, 800)

    monkeypatch.setattr(dlg, "screen", lambda: Laptop())
    dlg.fit_screen()
    qtbot.wait(100)
    assert dlg.height() <= 760 and 0 <= dlg.y() and dlg.y() + dlg.height() + 40 <= 800
    assert dlg.x() >= 0 and dlg.x() + dlg.width() <= 1280
    assert dlg.scroll_area.verticalScrollBar().maximum() > 0           # the options scroll
    bottom = dlg.export_btn.mapTo(dlg, dlg.export_btn.rect().bottomLeft()).y()
    assert dlg.export_btn.isVisible() and bottom <= dlg.height()
    dlg.close()


@pytest.mark.slow
def test_comparison_export_shows_its_command_and_records_every_pane(overridden, qtbot, gui_assets, tmp_path):
    """The comparison's export dialog shows the ``memorytalker export`` command of every pane
    (the main clip with its template and overrides, another clip, other overrides, another
    checkpoint: ``--pane``, the chosen sound as ``--sound``); the export's argument parser
    reads it back, and the run.json records every pane (audio and checkpoint sha256 from the
    one provenance builder, overrides)."""
    import argparse

    import soundfile as sf

    from memorytalker.commands import export as export_cmd
    from memorytalker.media import export
    from memorytalker.model.decode_options import DecodeOptions, decode_options
    from memorytalker.model.inference import Overrides
    from memorytalker.testing import tiny_checkpoint
    from memorytalker.utils.files import sha256_file
    from memorytalker_studio.tools import COMPARE

    s = overridden.session
    other = tmp_path / "B speaker.wav"
    sf.write(other, (0.3 * np.sin(2 * np.pi * 300 * np.arange(16000) / 16000)).astype(np.float32), 16000)
    ck2 = tiny_checkpoint(tmp_path / "second", seed=3, output_scale=0.0003, name="second")
    overridden.settings.setValue("folders/export", str(tmp_path))
    overridden.commands.trigger("tools.compare")
    cw = overridden.tools[COMPARE]
    cw.add_audio(other)
    qtbot.waitUntil(lambda: len(cw.panes) == 2 and cw.idle, timeout=60000)
    cw.model.add_overrides(Overrides(style_scale=2.0, slot_weights=((1, 0.5),)))
    qtbot.waitUntil(lambda: len(cw.panes) == 3 and cw.idle, timeout=60000)
    cw.model.add_checkpoint(ck2)
    qtbot.waitUntil(lambda: len(cw.panes) == 4 and cw.idle, timeout=60000)
    dlg = cw.export_dialog()
    qtbot.waitExposed(dlg)
    dlg.width_spin.setValue(64)
    dlg.height_spin.setValue(64)
    dlg.audio_combo.setCurrentIndex(1)                             # the second pane's sound
    shown = dlg.command_edit.toPlainText()
    assert shown == dlg.command_text() and shown.startswith("memorytalker export ")
    assert shown.count("--pane ") == 3 and "--sound 2" in shown
    # the command's own parser reads back the plan and every pane
    args = export_cmd.add_arguments(argparse.ArgumentParser()).parse_args(shlex.split(shown)[2:])
    assert export.ExportPlan.from_args(args) == dlg.plan()
    main = cw.panes[0]
    assert Path(args.audio) == Path(s.audio_path) and args.name == main.name and args.sound == 2
    assert decode_options(args) == DecodeOptions(s.engine.checkpoint_path, s.template_path,
                                                 s.result.overrides)
    got = [export.parse_pane(spec) for spec in args.pane]
    assert [(p.audio, p.name) for p in got] == [(Path(other), cw.panes[1].name),
                                                (Path(s.audio_path), cw.panes[2].name),
                                                (Path(s.audio_path), cw.panes[3].name)]
    assert got[0].options == DecodeOptions(s.engine.checkpoint_path, s.template_path, Overrides())
    assert got[1].options == DecodeOptions(s.engine.checkpoint_path, s.template_path,
                                           Overrides(style_scale=2.0, slot_weights=((1, 0.5),)))
    assert got[2].options == DecodeOptions(ck2, None, Overrides())
    dlg.audio_combo.setCurrentIndex(dlg.audio_combo.count() - 1)   # no sound
    assert "--sound 0" in dlg.command_edit.toPlainText()
    dlg.audio_combo.setCurrentIndex(1)
    dlg.start()
    qtbot.waitUntil(lambda: bool(dlg.written) or dlg.error is not None, timeout=180000)
    assert dlg.error is None, dlg.error
    dlg.message_box.close()
    doc = json.loads((tmp_path / "comparison.run.json").read_text())
    panes = doc["extra"]["panes"]
    assert [p["name"] for p in panes] == [p.name for p in cw.panes]
    assert [p["kind"] for p in panes] == ["main", "audio", "overrides", "checkpoint"]
    ck1 = sha256_file(gui_assets["ckpt"])
    assert [p["checkpoint_sha256"] for p in panes] == [ck1, ck1, ck1, sha256_file(ck2)]
    assert [p["audio_sha256"] for p in panes] == [sha256_file(s.audio_path), sha256_file(other),
                                                  sha256_file(s.audio_path), sha256_file(s.audio_path)]
    assert doc["audio_sha256"] == [p["audio_sha256"] for p in panes]
    assert panes[0]["overrides"] == s.result.overrides.to_dict()
    assert panes[2]["overrides"]["slot_weights"] == {"1": 0.5}
    assert [p["template"] for p in panes] == [str(s.template_path)] * 3 + [None]
    assert doc["extra"]["equivalent_command"] == shown and doc["extra"]["sound"] == str(other)
