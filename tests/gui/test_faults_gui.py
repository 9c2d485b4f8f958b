"""The studio fault suite (issue 12, items 16-23 and the smaller list): the real window under
Xvfb (pytest-qt) on tiny real models, and the real ``memorytalker-studio`` binary for the
cases that live outside one process (garbage settings on launch, ``--size abc``,
``--screenshot`` after a failed load, SIGTERM / Ctrl+C in the terminal)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QSettings, Qt
from PySide6.QtWidgets import QApplication, QMessageBox

pytestmark = pytest.mark.gui


@pytest.fixture(scope="module")
def more(tmp_path_factory):
    """A 4-slot checkpoint of the same mesh, an 8-slot one of another mesh (a sphere), clips."""
    from memorytalker.media.face import load_face_asset
    from memorytalker.testing import tiny_checkpoint, uv_sphere, write_tone

    d = tmp_path_factory.mktemp("faults_gui")
    face = load_face_asset()
    sv, sfaces = uv_sphere()
    tpl = d / "custom_template.npy"
    np.save(tpl, face.neutral + np.float32(0.001))
    (d / "readme.txt").write_text("not a clip\n")
    return {"four": tiny_checkpoint(d, face.neutral, face.triangles, seed=2, n_slots=4,
                                    name="four_slots", output_scale=0.0003),
            "sphere": tiny_checkpoint(d, sv, sfaces, seed=2, name="sphere", output_scale=0.0003),
            "b": write_tone(d / "b.wav", 0.7, 240.0), "long": write_tone(d / "long.wav", 40.0),
            "tpl": tpl, "readme": d / "readme.txt", "dir": d}


@pytest.fixture(autouse=True)
def no_blocking_question(monkeypatch):
    """A question dialog left open would block the suite: answer it (tests that check the
    question patch it themselves)."""
    monkeypatch.setattr("memorytalker_studio.window.QMessageBox.question",
                        lambda *a, **k: QMessageBox.StandardButton.Yes)


def _compare(window, qtbot):
    from memorytalker_studio.tools import COMPARE

    cw = window.tools.open(COMPARE)
    qtbot.waitExposed(cw)
    return cw


# --------------------------------------------------------------------------------------------
# 16, 17: every persisted setting is checked; garbage falls back to the default with a log line
# --------------------------------------------------------------------------------------------
GARBAGE = {
    "window/geometry": "garbage", "window/state": "garbage", "transport/loop": "maybe",
    "transport/every_frame": "[1, 2]", "transport/av_offset_ms": "nan", "view/camera": "fisheye",
    "view/mel": "sometimes", "view/displacement": "2", "view/lightkit": "", "recent": "not a path",
    "folders/audio": "/no/such/folder",
}


def _garbage_ini(path: Path, values: dict[str, str]) -> Path:
    sections: dict[str, list[str]] = {}
    for key, value in values.items():
        group, _, name = key.rpartition("/")
        sections.setdefault(group or "General", []).append(f"{name}={value}")
    path.write_text("".join(f"[{g}]\n" + "\n".join(lines) + "\n\n" for g, lines in sections.items()))
    return path


@pytest.mark.parametrize("key", sorted(GARBAGE))
def test_garbage_setting_falls_back_with_a_log_line(qtbot, tmp_path, key, caplog):
    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.jobs import SyncRunner
    from memorytalker.studio.session import Session
    from memorytalker_studio.settings import SETTINGS
    from memorytalker_studio.window import MainWindow

    ini = _garbage_ini(tmp_path / "studio.ini", {key: GARBAGE[key]})
    settings = QSettings(str(ini), QSettings.Format.IniFormat)
    win = MainWindow(Session(SyncRunner(), TimerClock()), settings=settings)
    qtbot.addWidget(win)
    win.show()                                 # restoreState runs in showEvent: no crash
    qtbot.waitExposed(win)
    qtbot.wait(50)
    s = win.session
    assert np.isfinite(s.av_offset_ms) and win.transport.offset.value() == s.av_offset_ms == 0.0
    assert win.view.camera == "front" and s.loop is False and s.every_frame is False
    assert win._last_dir("audio") == str(Path.home()) and win._recent() == []
    assert any(key in r.getMessage() for r in caplog.records if r.levelname == "WARNING"), \
        [r.getMessage() for r in caplog.records]
    default = SETTINGS.get(key, (None,))[0]
    if key in ("transport/loop", "view/mel", "view/displacement"):
        assert win._setting(key) is default is False
    win.close()                                # writes valid values back
    again = QSettings(str(ini), QSettings.Format.IniFormat)
    assert again.value("transport/av_offset_ms") in (0.0, "0", "0.0")
    assert again.value("view/camera") == "front"


def test_huge_av_offset_in_the_settings_file(qtbot, tmp_path):
    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.jobs import SyncRunner
    from memorytalker.studio.session import Session
    from memorytalker_studio.window import MainWindow

    ini = _garbage_ini(tmp_path / "s.ini", {"transport/av_offset_ms": "1e9"})
    win = MainWindow(Session(SyncRunner(), TimerClock()),
                     settings=QSettings(str(ini), QSettings.Format.IniFormat))
    qtbot.addWidget(win)
    assert win.session.av_offset_ms == 0.0 == win.transport.offset.value()   # box == playback
    win.transport.offset.setValue(-500)
    assert win.session.av_offset_ms == -500.0
    win.close()


def _studio(args, env_extra=None, **kw):
    env = {**os.environ, "QT_QPA_PLATFORM": "xcb", **(env_extra or {})}
    return subprocess.Popen([sys.executable, "-m", "memorytalker_studio.main", *map(str, args)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


@pytest.mark.slow
def test_real_binary_starts_with_a_garbage_settings_file(gui_assets, tmp_path):
    """``[window] state=garbage`` crashed the studio on every launch (segfault)."""
    cfg = tmp_path / "xdg"
    (cfg / "MemoryTalker").mkdir(parents=True)
    _garbage_ini(cfg / "MemoryTalker" / "Studio.ini", GARBAGE)
    shot = tmp_path / "shot.png"
    proc = _studio([gui_assets["clip"], "--checkpoint", gui_assets["ckpt"], "--screenshot", shot,
                    "--size", "900x700"], {"XDG_CONFIG_HOME": str(cfg)})
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err[-3000:]
    assert shot.stat().st_size > 10000 and "Traceback" not in err
    assert "window/state" in err and "window/geometry" in err      # the log lines
    saved = (cfg / "MemoryTalker" / "Studio.ini").read_text()
    assert "nan" not in saved.lower() and "fisheye" not in saved


@pytest.mark.slow
def test_real_binary_bad_size_and_failed_screenshot(gui_assets, tmp_path):
    proc = _studio(["--size", "abc"])
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "Traceback" not in err
    assert "argument --size: 'abc' is not a window size WxH" in err
    shot = tmp_path / "s.png"
    proc = _studio([gui_assets["text"], "--checkpoint", gui_assets["ckpt"], "--screenshot", shot],
                   {"XDG_CONFIG_HOME": str(tmp_path / "xdg")})
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 2, err[-3000:]
    assert "memorytalker-studio: error:" in err and "notes.wav" in err and "Traceback" not in err


@pytest.mark.slow
def test_real_binary_screenshot_path_checked_first_and_saving_checked(gui_assets, tmp_path):
    """``--screenshot /proc/x.png`` said "saved" and exited 0; bad paths now fail before the
    window opens, and an image that cannot be saved (``.xyz``) fails with status 2."""
    env = {"XDG_CONFIG_HOME": str(tmp_path / "xdg")}
    for shot, message in ((Path("/proc/x.png"), "files cannot be created in /proc"),
                          (tmp_path, "it is a folder"),
                          (gui_assets["clip"] / "x.png", "is a file, not a folder")):
        proc = _studio([gui_assets["clip"], "--checkpoint", gui_assets["ckpt"], "--screenshot", shot], env)
        _, err = proc.communicate(timeout=120)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert proc.returncode == 2 and len(lines) == 1 and message in lines[0], err[-2000:]
    shot = tmp_path / "shot.xyz"
    proc = _studio([gui_assets["clip"], "--checkpoint", gui_assets["ckpt"], "--screenshot", shot,
                    "--size", "800x600"], env)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 2 and "Traceback" not in err, err[-3000:]
    assert f"error: {shot}: cannot save the screenshot" in err and not shot.exists()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["sigterm", "ctrl-c"])
def test_real_binary_quits_cleanly_on_a_signal(gui_assets, more, tmp_path, sig):
    """Ctrl+C in the terminal never quit the studio; SIGTERM now closes it cleanly too."""
    proc = _studio([more["long"], "--checkpoint", gui_assets["ckpt"], "--screenshot",
                    tmp_path / "never.png", "--play-frames", "100000", "--size", "800x600"],
                   {"XDG_CONFIG_HOME": str(tmp_path / "xdg")})
    t0 = time.monotonic()
    lines = []
    while time.monotonic() - t0 < 240:             # the clip is shown and plays
        line = proc.stderr.readline()
        lines.append(line)
        if "first frame" in line or not line:
            break
    assert any("first frame" in ln for ln in lines), "".join(lines)[-3000:]
    time.sleep(1.0)
    proc.send_signal(sig)
    t1 = time.monotonic()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err[-3000:]
    assert time.monotonic() - t1 < 20
    assert "Traceback" not in err and f"{signal.Signals(sig).name}: quitting" in err
    assert (tmp_path / "xdg" / "MemoryTalker" / "Studio.ini").exists()      # settings saved


# --------------------------------------------------------------------------------------------
# 18: closing during exports
# --------------------------------------------------------------------------------------------
def _start_comparison_export(window, qtbot, more, out: Path):
    cw = _compare(window, qtbot)
    cw.add_audio(more["long"])                       # 40 s: the export runs for a while
    qtbot.waitUntil(lambda: len(cw.panes) == 2 and cw.idle, timeout=60000)
    dlg = cw.export_dialog()
    dlg.path_edit.setText(str(out))
    dlg.width_spin.setValue(320)
    dlg.height_spin.setValue(320)
    dlg.start()
    qtbot.waitUntil(lambda: dlg.running and bool(list(out.parent.glob(f".{out.stem}.video-*.mp4"))),
                    timeout=60000)
    return cw, dlg


@pytest.mark.slow
def test_close_during_a_comparison_export_asks(window, qtbot, more, tmp_path, monkeypatch):
    tmp_path = tmp_path / "exports"
    tmp_path.mkdir()
    out = tmp_path / "cmp.mp4"
    out.write_bytes(b"the user's older comparison")
    asked, replace = [], []
    answer = [QMessageBox.StandardButton.No]

    def question(*a, **k):
        if "Replace them?" in a[2]:           # the export replaces the older file: yes
            replace.append(a[2])
            return QMessageBox.StandardButton.Yes
        asked.append(a[2])
        return answer[0]

    monkeypatch.setattr("memorytalker_studio.window.QMessageBox.question", question)
    _, dlg = _start_comparison_export(window, qtbot, more, out)
    assert len(replace) == 1 and "cmp.mp4" in replace[0]
    window.close()                                  # Ctrl+Q: asked, "No" keeps everything
    assert asked and "cmp.mp4" in asked[0] and window.isVisible() and dlg.running
    answer[0] = QMessageBox.StandardButton.Yes
    window.close()                                  # "Yes": cancelled cleanly, then closed
    assert not window.isVisible() and not dlg.running
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cmp.mp4"]
    assert out.read_bytes() == b"the user's older comparison"


@pytest.mark.slow
def test_sigterm_during_an_export_cancels_it_cleanly(window, qtbot, more, tmp_path, monkeypatch):
    exits = []
    monkeypatch.setattr(QApplication, "exit", staticmethod(lambda code=0: exits.append(code)))
    monkeypatch.setattr("memorytalker_studio.window.QMessageBox.question",
                        lambda *a, **k: pytest.fail("a signal must not ask"))
    tmp_path = tmp_path / "exports"
    tmp_path.mkdir()
    out = tmp_path / "cmp.mp4"
    _, dlg = _start_comparison_export(window, qtbot, more, out)
    window.request_quit(signal.SIGTERM)
    assert exits == [143] and not window.isVisible() and not dlg.running
    assert list(tmp_path.iterdir()) == []           # no hidden .cmp.video-*.mp4 left


# --------------------------------------------------------------------------------------------
# 19 and "overrides across checkpoints": nothing stale, nothing silently lost
# --------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_compare_panes_follow_the_main_window(window, qtbot, gui_assets, more, errors):
    s = window.session
    cw = _compare(window, qtbot)
    cw.add_audio(more["b"])
    cw.add_overrides(__import__("memorytalker.model.inference", fromlist=["Overrides"]).Overrides(
        style_scale=2.0, slot_weights=((6, 3.0),)))
    cw.add_checkpoint(more["four"])
    qtbot.waitUntil(lambda: len(cw.panes) == 4 and cw.idle, timeout=60000)
    s.open_audio(more["b"])                          # another clip in the main window
    qtbot.waitUntil(lambda: s.audio_path == more["b"] and cw.idle and window.runner.idle,
                    timeout=60000)
    assert [p.n_frames for p in cw.panes] == [21, 21, 21, 21]
    assert cw.panes[3].audio_path == more["b"]
    s.open_checkpoint(more["sphere"])               # another mesh: 96 vs 4706 vertices
    qtbot.waitUntil(lambda: s.engine.config.n_vertices != 4706 and cw.idle and window.runner.idle
                    and not any(p.stale for p in cw.panes), timeout=60000)
    n_v = s.engine.config.n_vertices
    # each pane on its own mesh (issue 22): the main model's panes move to the sphere, the
    # other checkpoint's stays on the face, every view draws its pane's mesh
    want = {"main": n_v, "audio": n_v, "overrides": n_v, "checkpoint": 4706}
    assert sorted(p.kind for p in cw.panes) == sorted(want)
    assert [p.result.vertices.shape[1] for p in cw.panes] == [want[p.kind] for p in cw.panes]
    assert not any("removed" in n for n in cw.notices)
    assert [w.view.points().shape[0] for w in cw.widgets] == [want[p.kind] for p in cw.panes]
    assert errors == []


def test_slot_overrides_dropped_when_a_checkpoint_lacks_them(window, qtbot, more, errors):
    s = window.session
    window.style_panel.slot_combo.setCurrentIndex(6)
    window.style_panel.slot_weight.setValue(2.5)
    qtbot.waitUntil(lambda: s.result.overrides.slot_weights == ((6, 2.5),) and not s.decode_pending,
                    timeout=20000)
    s.open_checkpoint(more["four"])                # "an override on slot 30 blocks opening"
    qtbot.waitUntil(lambda: s.engine.config.n_slots == 4 and window.runner.idle, timeout=60000)
    assert errors == [] and s.overrides.slot_weights == () and s.result is not None
    assert "slot override(s) 6 dropped" in window.statusBar().currentMessage()
    assert window.style_panel.slot_combo.count() == 4


@pytest.mark.slow
def test_custom_template_kept_across_a_checkpoint(window, qtbot, more, tmp_path, errors):
    s = window.session
    window.open_path(more["tpl"])
    qtbot.waitUntil(lambda: s.template_path == more["tpl"] and window.runner.idle, timeout=30000)
    s.open_checkpoint(more["four"])
    qtbot.waitUntil(lambda: s.engine.config.n_slots == 4 and window.runner.idle, timeout=60000)
    assert s.template_path == more["tpl"] and errors == []
    np.testing.assert_allclose(s.result.template, np.load(more["tpl"]), atol=1e-6)
    from memorytalker_studio.export_dialog import ExportDialog  # run.json names the template

    dlg = ExportDialog(s, window, folder=str(tmp_path))
    qtbot.addWidget(dlg)
    dlg.width_spin.setValue(96)
    dlg.height_spin.setValue(96)
    dlg.start()
    qtbot.waitUntil(lambda: dlg.output_path is not None or dlg.error is not None, timeout=90000)
    assert dlg.error is None, dlg.error
    doc = json.loads(dlg.output_path.with_suffix(".run.json").read_text())
    assert doc["extra"]["template"] == str(more["tpl"])


def test_export_dialog_refuses_to_overwrite_the_template(window, qtbot, tmp_path, errors):
    """An output named like the open template (``take.npy`` beside ``take.npy``) is refused:
    the export would have replaced the user's template by the animation."""
    from memorytalker_studio.export_dialog import ExportDialog

    s = window.session
    tmp_path = tmp_path / "takes"
    tmp_path.mkdir()
    tpl = tmp_path / "take.npy"
    np.save(tpl, np.asarray(s.engine.template, np.float32) + np.float32(0.001))
    before = tpl.read_bytes()
    window.open_path(tpl)
    qtbot.waitUntil(lambda: s.template_path == tpl and window.runner.idle, timeout=30000)
    dlg = ExportDialog(s, window, folder=str(tmp_path), file_name="take.mp4")
    qtbot.addWidget(dlg)
    for key, box in dlg.format_boxes.items():
        box.setChecked(key == "npy")
    dlg.start()
    assert not dlg.running and "take.npy: it is the template of this command" in dlg.error
    assert tpl.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["take.npy"]


# --------------------------------------------------------------------------------------------
# 20, 21, 22: the style box, good + broken files, dragging on a long clip
# --------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_slot_box_shows_the_requested_weight_during_a_decode(window, qtbot):
    s = window.session
    panel = window.style_panel
    panel.slot_combo.setCurrentIndex(2)
    panel.slot_weight.setValue(3.0)
    assert s.decode_pending or s.result.overrides.slot_weights == ((2, 3.0),)
    panel._slot_selected(2)                          # a redraw with the older result shown
    assert panel.slot_weight.value() == pytest.approx(3.0)
    panel.slot_weight.stepUp()                       # one click: 3.05, never 2.825
    qtbot.waitUntil(lambda: not s.decode_pending, timeout=20000)
    assert s.overrides.slot_weights == ((2, pytest.approx(3.05)),)
    window.commands.trigger("style.generic")          # slot overrides do not apply: say so
    qtbot.waitUntil(lambda: s.result.overrides.generic and not s.decode_pending, timeout=20000)
    assert "ignored with the generic memory" in panel.scale_label.text()
    assert not panel.slot_weight.isEnabled()


def test_dropping_a_good_and_a_broken_file(window, qtbot, more, gui_assets, errors, tmp_path):
    from PySide6.QtCore import QMimeData, QPointF, QUrl
    from PySide6.QtGui import QDropEvent

    s = window.session
    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(more["b"])), QUrl.fromLocalFile(str(more["readme"]))])
    window.dropEvent(QDropEvent(QPointF(5, 5), Qt.DropAction.CopyAction, mime,
                                Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier))
    qtbot.waitUntil(lambda: s.audio_path == more["b"] and window.runner.idle, timeout=30000)
    assert len(errors) == 1 and "readme.txt" in errors[0] and s.n_frames == 21
    # a good file, then at once a broken one (menu, recent list): the good one is kept
    window.open_path(gui_assets["clip"])
    window.open_path(gui_assets["text"])
    qtbot.waitUntil(lambda: s.audio_path == gui_assets["clip"] and window.runner.idle, timeout=30000)
    assert len(errors) == 2 and "notes.wav" in errors[1]


@pytest.mark.slow
def test_dragging_the_style_slider_on_a_long_clip_shows_decodes(window, qtbot, more):
    s = window.session
    s.open_audio(more["long"])
    qtbot.waitUntil(lambda: s.audio_path == more["long"] and window.runner.idle, timeout=120000)
    shown = []
    s.subscribe("result", lambda r: shown.append(r.style_scale))
    for i in range(40):                              # a drag: a new value every 15 ms
        window.style_panel.set_slider_scale(0.5 + i * 0.05)
        qtbot.wait(15)
    final = s.overrides.style_scale
    assert window.style_panel.slider_scale() == pytest.approx(final)   # never pulled back
    qtbot.waitUntil(lambda: not s.decode_pending, timeout=60000)
    assert shown[-1] == pytest.approx(final) == pytest.approx(2.45)
    assert len(shown) >= 2, "only the release was shown: intermediate decodes were dropped"
    np.testing.assert_allclose(window.view.points(), s.result.vertices[s.frame], atol=1e-6)


# --------------------------------------------------------------------------------------------
# 23 and the smaller list
# --------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_removing_a_pane_left_of_the_selection_keeps_it(window, qtbot, more):
    cw = _compare(window, qtbot)
    cw.add_audio(more["b"])
    qtbot.waitUntil(lambda: len(cw.panes) == 2 and cw.idle, timeout=60000)
    cw.add_audio(window.session.audio_path)
    qtbot.waitUntil(lambda: len(cw.panes) == 3 and cw.idle, timeout=60000)
    cw.select_pane(2)
    chosen = cw.panes[2]
    cw.remove_pane(1)
    assert cw.panes[cw.selected] is chosen and cw.widgets[cw.selected].radio.isChecked()


@pytest.mark.slow
def test_adding_a_pane_keeps_an_orbited_camera_and_keys_work(window, qtbot, more):
    s = window.session
    cw = _compare(window, qtbot)
    cam = cw.widgets[0].view.plotter.renderer.GetActiveCamera()
    cam.Azimuth(35.0)
    cam.Elevation(10.0)
    before = cam.GetPosition()
    cw.add_audio(more["b"])
    qtbot.waitUntil(lambda: len(cw.panes) == 2 and cw.idle, timeout=60000)
    # the new pane (the same mesh) looks from the orbited direction; the first stays as it was
    assert np.allclose(cw.widgets[1].view.plotter.renderer.GetActiveCamera().GetPosition(), before)
    assert np.allclose(cam.GetPosition(), before)
    cw.activateWindow()
    qtbot.waitUntil(lambda: QApplication.activeWindow() is cw, timeout=5000)
    m = cw.model                               # the window's keys drive its own clock
    m.seek(3)
    qtbot.keyClick(cw, Qt.Key.Key_Right)
    assert m.frame == 4 and s.frame == 0
    qtbot.keyClick(cw, Qt.Key.Key_Left, Qt.KeyboardModifier.ShiftModifier)
    assert m.frame == 0
    qtbot.keyClick(cw.widgets[0].radio, Qt.Key.Key_Space)   # the app's Space filter: this window's
    assert m.playing and not s.playing
    qtbot.keyClick(cw, Qt.Key.Key_Space)
    assert not m.playing


@pytest.mark.slow
def test_closed_compare_windows_are_freed(window, qtbot):
    import gc

    import shiboken6

    from memorytalker_studio.compare import CompareWindow

    made = []
    for _ in range(7):
        cw = _compare(window, qtbot)
        made.append(cw)
        cw.close()
        qtbot.wait(20)
    from PySide6.QtCore import QEvent

    QApplication.sendPostedEvents(None, int(QEvent.Type.DeferredDelete.value))
    qtbot.wait(50)
    gc.collect()
    alive = [w for w in made if shiboken6.isValid(w)]
    assert alive == [] and window.findChildren(CompareWindow) == []


def test_loop_out_before_loop_in_says_so(window, qtbot):
    s = window.session
    s.seek(20)
    window.commands.trigger("transport.loop_in")
    s.seek(5)
    window.commands.trigger("transport.loop_out")
    assert s.loop_range == (0, 5)
    assert "loop in moved to the first frame" in window.statusBar().currentMessage()


def test_hidden_inspector_computes_nothing(window, qtbot):
    from memorytalker_studio.tools import INSPECTOR

    a = window.commands
    a.trigger("tools.inspector")
    insp = window.tools[INSPECTOR]
    qtbot.waitUntil(lambda: insp.idle, timeout=60000)
    dock = window.docks["inspector"]
    dock.hide()
    qtbot.waitUntil(lambda: not insp.isVisible(), timeout=5000)
    before = insp.activation
    window.style_panel.set_slider_scale(2.2)
    qtbot.waitUntil(lambda: not window.session.decode_pending, timeout=20000)
    assert insp.activation is before and insp._dirty
    dock.show()
    qtbot.waitUntil(lambda: insp.isVisible() and not insp._dirty, timeout=5000)
    assert insp.activation is not before


def test_closing_during_a_long_encode_hides_at_once(window, qtbot, more, monkeypatch):
    s = window.session
    seen = []
    shutdown = window.runner.shutdown
    monkeypatch.setattr(window.runner, "shutdown", lambda ms=5000: (seen.append(window.isVisible()),
                                                                    shutdown(ms)))
    s.open_audio(more["long"])
    qtbot.waitUntil(lambda: not window.runner.idle, timeout=5000)
    window.close()
    assert seen == [False]                           # hidden before any wait: no frozen window


@pytest.mark.slow
def test_export_dialog_empty_path_pending_decode_and_same_file(window, qtbot, tmp_path):
    from memorytalker_studio.export_dialog import ExportDialog

    s = window.session
    empty = ExportDialog(s, window, folder=str(tmp_path))
    qtbot.addWidget(empty)
    empty.path_edit.setText("")
    empty.start()
    assert not empty.running and empty.error == "no output path given"
    # started while a style change decodes: it waits, then renders the new style
    window.style_panel.set_slider_scale(2.7)
    dlg = ExportDialog(s, window, folder=str(tmp_path), file_name="a.mp4")
    qtbot.addWidget(dlg)
    dlg.width_spin.setValue(96)
    dlg.height_spin.setValue(96)
    dlg.start()
    if s.decode_pending:
        assert "waiting for the pending decode" in dlg.status.text()
    qtbot.waitUntil(lambda: dlg.output_path is not None or dlg.error is not None, timeout=90000)
    assert dlg.error is None, dlg.error
    doc = json.loads(dlg.output_path.with_suffix(".run.json").read_text())
    assert doc["overrides"]["style_scale"] == pytest.approx(window.style_panel.slider_scale())
    # two exports to one file at once: the second is refused, the first succeeds
    one = ExportDialog(s, window, folder=str(tmp_path), file_name="same.mp4")
    two = ExportDialog(s, window, folder=str(tmp_path), file_name="same.mp4")
    for d in (one, two):
        qtbot.addWidget(d)
        d.width_spin.setValue(320)
        d.height_spin.setValue(320)
    one.start()
    qtbot.waitUntil(lambda: bool(list(tmp_path.glob(".same.video-*.mp4"))), timeout=60000)
    two.start()
    qtbot.waitUntil(lambda: two.error is not None or two.output_path is not None, timeout=60000)
    assert two.error is not None and "being written by another export" in two.error
    qtbot.waitUntil(lambda: one.output_path is not None or one.error is not None, timeout=90000)
    assert one.error is None and (tmp_path / "same.mp4").stat().st_size > 1000


# --------------------------------------------------------------------------------------------
# round 3 (issue 21)
# --------------------------------------------------------------------------------------------
RELEASE = Path(__file__).resolve().parents[1] / "data" / "release_tiny"


@pytest.fixture(scope="module")
def point_cloud(tmp_path_factory):
    """An imported release checkpoint whose template has no faces (the points are drawn)."""
    from memorytalker.model.release_import import import_release

    out = tmp_path_factory.mktemp("points") / "points.safetensors"
    import_release(RELEASE / "vocaset" / "state_dict.pth", out, dataset="vocaset",
                   template=np.load(RELEASE / "template.npy"), hubert_config=RELEASE / "hubert_config.json")
    return out


@pytest.mark.slow
def test_a_checkpoint_without_faces_plays_as_points(window, qtbot, point_cloud, errors):
    """'_PointScene' object has no attribute 'scalars_enabled' on every frame: the points
    play, and the colouring modes leave them alone."""
    from memorytalker_studio.view3d import _PointScene

    s = window.session
    s.open_checkpoint(point_cloud)
    qtbot.waitUntil(lambda: s.engine is not None and s.engine.config.n_vertices == 100 and window.runner.idle
                    and s.result is not None and s.result.vertices.shape[1] == 100, timeout=120000)
    assert isinstance(window.view.scene, _PointScene)
    rendered = window.view.frames_rendered
    for frame in (3, 9, 14):
        s.seek(frame)
        np.testing.assert_allclose(window.view.points(), s.result.vertices[frame], atol=1e-6)
    window.set_displacement(True)
    window.set_difference(True)
    s.seek(5)
    assert window.view.frames_rendered > rendered and errors == []


def test_style_boxes_take_negative_values(window, qtbot):
    """The boxes clamped at 0: a release model's -4.976 showed as 0.00 and one click made it
    +0.05. It shows as -4.98, the session keeps -4.976, a click steps to -4.93."""
    s, panel = window.session, window.style_panel
    s.set_style_scale(-4.976)
    qtbot.waitUntil(lambda: not s.decode_pending and s.result.style_scale == pytest.approx(-4.976), timeout=30000)
    assert panel.scale_value.value() == pytest.approx(-4.98)
    assert s.overrides.style_scale == pytest.approx(-4.976)            # kept, not rounded
    panel.scale_value.stepUp()
    qtbot.waitUntil(lambda: not s.decode_pending, timeout=30000)
    assert s.overrides.style_scale == pytest.approx(-4.93)
    panel.slot_combo.setCurrentIndex(1)
    panel.slot_weight.setValue(-2.5)
    qtbot.waitUntil(lambda: not s.decode_pending, timeout=30000)
    assert s.overrides.slot_weights == ((1, -2.5),) and panel.slot_weight.value() == -2.5
    panel.slot_weight.setValue(-1000.0)                                # the overrides' limit
    assert panel.slot_weight.value() == -100.0


@pytest.mark.slow
def test_export_dialog_asks_before_replacing_and_resolves_names(window, qtbot, tmp_path, monkeypatch):
    """It replaced an existing file without asking, wrote <folder>.npy beside a folder typed
    as output and took relative names in the process's folder."""
    from memorytalker_studio.export_dialog import ExportDialog

    s = window.session
    folder = tmp_path / "exports"
    folder.mkdir()
    (folder / "take.npy").write_bytes(b"the user's older vertices")
    asked = []
    answer = [QMessageBox.StandardButton.No]
    monkeypatch.setattr("memorytalker_studio.window.QMessageBox.question",
                        lambda *a, **k: asked.append(a[2]) or answer[0])
    dlg = ExportDialog(s, window, folder=str(folder), file_name="take.mp4")
    qtbot.addWidget(dlg)
    dlg.set_format("npy")
    assert dlg.plan().npy == folder / "take.npy"
    dlg.start()                                       # "No": nothing replaced
    assert len(asked) == 1 and "take.npy" in asked[0] and not dlg.running
    assert (folder / "take.npy").read_bytes() == b"the user's older vertices"
    assert "existing files were kept" in dlg.status.text()
    dlg.path_edit.setText("sub.npy")                  # relative: in the export folder
    assert dlg.plan().npy == folder / "sub.npy" and str(folder) in dlg.folder_label.text()
    (folder / "inner").mkdir()
    dlg.path_edit.setText(str(folder / "inner"))      # a folder: the outputs go inside it
    assert dlg.plan().npy == folder / "inner" / "take.npy"
    assert dlg.plan().run_json == folder / "inner" / "take.run.json"
    dlg.path_edit.setText(str(folder / "take.mp4"))
    answer[0] = QMessageBox.StandardButton.Yes
    dlg.start()                                       # "Yes": replaced
    qtbot.waitUntil(lambda: not dlg.running, timeout=60000)
    assert dlg.error is None, dlg.error
    assert np.load(folder / "take.npy").shape[1] == 3 * s.engine.config.n_vertices
    assert sorted(p.name for p in folder.iterdir()) == ["inner", "take.npy", "take.run.json"]


def test_settings_that_cannot_be_saved_are_reported(qtbot, tmp_path, caplog):
    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.jobs import SyncRunner
    from memorytalker.studio.session import Session
    from memorytalker_studio.window import MainWindow

    ini = tmp_path / "studio.ini"
    ini.mkdir()                                        # a folder where the file goes
    win = MainWindow(Session(SyncRunner(), TimerClock()), settings=QSettings(str(ini), QSettings.Format.IniFormat))
    qtbot.addWidget(win)
    assert "settings cannot be saved to" in win.statusBar().currentMessage()
    assert "a folder is in its place" in win.statusBar().currentMessage()
    caplog.clear()
    win.close()
    assert any("settings cannot be saved to" in r.getMessage() for r in caplog.records)


def test_status_messages_outlive_the_load(window, qtbot, more, gui_assets, tmp_path):
    """"ignored 2 files" vanished when loading finished: the end of a job clears only its
    own "...ing" text."""
    s = window.session
    other = tmp_path / "other.wav"
    other.write_bytes(more["b"].read_bytes())
    window.open_paths([more["b"], gui_assets["clip"], other])
    assert "ignored" in window.statusBar().currentMessage()
    qtbot.waitUntil(lambda: s.audio_path == more["b"] and window.runner.idle, timeout=60000)
    qtbot.wait(50)
    assert "ignored clip.wav, other.wav" in window.statusBar().currentMessage()


def test_a_dropped_folder_is_called_a_folder(window, qtbot, tmp_path, errors):
    from PySide6.QtCore import QMimeData, QPointF, QUrl
    from PySide6.QtGui import QDropEvent

    folder = tmp_path / "takes"
    folder.mkdir()
    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(folder))])
    window.dropEvent(QDropEvent(QPointF(5, 5), Qt.DropAction.CopyAction, mime,
                                Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier))
    assert len(errors) == 1 and "cannot open takes: it is a folder" in errors[0]
    assert "not an audio file" not in errors[0]


@pytest.mark.slow
def test_live_from_a_long_file_and_its_take(window, qtbot, tmp_path, errors, monkeypatch):
    """Live from File refused files over 600 s; a take is saved with its path shown."""
    import soundfile as sf

    monkeypatch.setenv("MEMORYTALKER_DATA", str(tmp_path / "data"))
    path = tmp_path / "eleven_minutes.wav"
    t = np.arange(660 * 8000) / 8000
    sf.write(path, (0.3 * np.sin(2 * np.pi * 180 * t) * (0.5 + 0.5 * np.sin(2 * np.pi * 3 * t))).astype(np.float32),
             8000, subtype="PCM_16")
    assert window.live.start_file(path, loop=False)
    run = window.live.run
    qtbot.waitUntil(lambda: run.stats.frames >= 10, timeout=60000)
    window.commands["live.record"].trigger()
    qtbot.waitUntil(lambda: len(run._rec_frames) >= 15, timeout=60000)
    window.commands["live.record"].trigger()
    s = window.session
    assert errors == [] and s.audio_path.parent == tmp_path / "data" / "takes" and s.audio_path.is_file()
    assert f"saved as {s.audio_path}" in window.statusBar().currentMessage()


@pytest.mark.slow
def test_real_binary_screenshot_onto_an_existing_file(gui_assets, tmp_path):
    """``--screenshot x.png`` onto an existing file failed: "x.png is a file, not a folder"."""
    shot = tmp_path / "shot.png"
    shot.write_bytes(b"an older screenshot")
    proc = _studio([gui_assets["clip"], "--checkpoint", gui_assets["ckpt"], "--screenshot", shot,
                    "--size", "800x600"], {"XDG_CONFIG_HOME": str(tmp_path / "xdg")})
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err[-3000:]
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 10000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shot.png", "xdg"]      # no temporary


@pytest.mark.slow
@pytest.mark.parametrize("when", ["loading", "encoding"])
def test_real_binary_quits_cleanly_during_a_load_or_a_long_encode(gui_assets, tmp_path, when):
    """Quitting while a worker loads the checkpoint or encodes a long clip printed torch's
    "INTERNAL ASSERT FAILED" and Qt's "Signal source has been deleted" (exit 0)."""
    from memorytalker.testing import write_tone

    clip = write_tone(tmp_path / "long.wav", 300.0)
    proc = _studio([clip, "--checkpoint", gui_assets["ckpt"], "--screenshot", tmp_path / "never.png",
                    "--play-frames", "100000", "--size", "800x600"], {"XDG_CONFIG_HOME": str(tmp_path / "xdg")})
    marker = "playback is silent" if when == "loading" else "first frame"
    lines, t0 = [], time.monotonic()
    while time.monotonic() - t0 < 240:
        line = proc.stderr.readline()
        lines.append(line)
        if marker in line or not line:
            break
    if when == "loading" and not any(marker in ln for ln in lines):   # a machine with an audio device
        time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    text = "".join(lines) + err
    assert proc.returncode == 128 + signal.SIGTERM, text[-3000:]
    for bad in ("Traceback", "INTERNAL ASSERT", "Signal source has been deleted", "Error calling Python override"):
        assert bad not in text, text[-3000:]


# --------------------------------------------------------------------------------------------
# lip sync (issue 25): bad alignments and transcripts, a sidecar of another clip, another mesh
# --------------------------------------------------------------------------------------------
REAL_SPEECH = Path(__file__).resolve().parents[1] / "data" / "real_speech"


def test_bad_alignments_and_transcripts_are_one_dialog_each(window, qtbot, errors, tmp_path, monkeypatch):
    import shutil

    shutil.copy(REAL_SPEECH / "LJ001-0002.wav", tmp_path / "clip.wav")
    clip = tmp_path / "clip.wav"
    window.session.open_audio(clip)
    ls = window.lipsync
    qtbot.waitUntil(lambda: window.session.audio_path == clip and ls.report is not None, timeout=60000)
    assert ls.phones.source == "content head"
    cases = {"unknown.phones.json": ('[["x", "QQ", 0, 1]]', "unknown phone label 'QQ'"),
             "broken.phones.json": ('[["x", "M", 0,', "not a TextGrid, label or JSON"),
             "other.phones.json": ('[["x", "M", 30, 31]]', "is it this clip's alignment"),
             "folder.TextGrid": (None, "cannot read the alignment")}
    for k, (name, (body, message)) in enumerate(cases.items(), 1):
        path = tmp_path / name
        path.mkdir() if body is None else path.write_text(body)
        monkeypatch.setattr("memorytalker_studio.window.QFileDialog.getOpenFileName",
                            lambda *a, p=path, **k: (str(p), ""))
        window.commands.trigger("lipsync.open_alignment")
        assert len(errors) == k and message in errors[-1], errors
        assert ls.phones.source == "content head" and ls.report is not None      # nothing changed
    n = len(errors)
    monkeypatch.setattr("PySide6.QtWidgets.QInputDialog.getMultiLineText", lambda *a, **k: ("in 1455", True))
    window.commands.trigger("lipsync.align_transcript")
    qtbot.waitUntil(lambda: len(errors) == n + 1, timeout=30000)
    assert "has digits (1455)" in errors[-1] and ls.phones.source == "content head"


def test_a_broken_sidecar_is_a_warning_and_the_content_head_takes_over(window, qtbot, tmp_path, errors, caplog):
    import shutil

    shutil.copy(REAL_SPEECH / "LJ001-0002.wav", tmp_path / "clip.wav")
    (tmp_path / "clip.phones.json").write_text(json.dumps([["x", "M", 30.0, 31.0]]))   # another clip's
    clip = tmp_path / "clip.wav"
    window.session.open_audio(clip)
    qtbot.waitUntil(lambda: window.session.audio_path == clip and window.lipsync.report is not None,
                    timeout=60000)
    assert window.lipsync.phones.source == "content head" and not errors
    assert any("is it this clip's alignment" in r.getMessage() for r in caplog.records)


def test_another_mesh_has_no_lip_gap_and_says_so(window, qtbot, more, errors):
    window.session.open_checkpoint(more["sphere"])
    qtbot.waitUntil(lambda: window.session.engine.config.n_vertices != 4706
                    and window.lipsync.problem != "", timeout=60000)
    assert window.lipsync.report is None and "lip vertex pairs" in window.lipsync.problem
    assert "lip vertex pairs" in window.lipsync_panel.summary.text()
    assert window.lipsync_panel.table.rowCount() == 0 and not errors
    assert window.waveform.tracks.item.phones                       # the phones still show
