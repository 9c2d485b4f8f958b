"""Live mode in the studio (file-fed source, real window), the ARKit dock, ARKit/glTF export."""

from __future__ import annotations

import csv
import json

import numpy as np
import pygltflib
import pytest

from tests.gui.helpers import wait_idle


def _live(window, qtbot, gui_assets, **kw):
    assert window.live.start_file(gui_assets["clip"], **kw)
    run = window.live.run
    qtbot.waitUntil(lambda: run.stats.frames >= 20 and len(run.stats.shown) >= 5, timeout=60000)
    return run


def test_no_input_device_menu_says_so(window, qtbot, errors):
    act = window.commands["live.microphone"]
    if window.live.devices:
        pytest.skip("this machine has an audio input device")
    assert "no input device" in act.text() and not act.isEnabled()
    assert not window.live.start_microphone()       # called anyway (e.g. --live): a message
    assert errors and "no audio input device" in errors[-1]
    assert window.live.run is None and window.session.result is not None   # nothing lost


@pytest.mark.slow
def test_live_file_streams_through_the_window(window, qtbot, gui_assets):
    s = window.session
    view = window.view
    rendered = view.frames_rendered
    run = _live(window, qtbot, gui_assets, loop=True)
    assert view.live and view.frames_rendered > rendered
    assert not window.commands["transport.play"].isEnabled()
    # the panels follow the stream: the session shows its last seconds, playhead at the end
    qtbot.waitUntil(lambda: s.audio_path is not None and s.audio_path.name == "live", timeout=20000)
    assert s.features is None and s.frame == s.result.n_frames - 1
    assert s.result.key_address.shape[1] == s.engine.config.n_slots
    newest = run.history[-1]
    assert np.isfinite(newest.vertices).all()
    # the mesh on screen is a streamed frame (the worker may be some frames ahead of the view)
    pts = view.points()
    assert any(np.allclose(pts, f.vertices, atol=1e-6) for f in list(run.history))
    # a style override reaches the stream
    s.set_style_scale(0.4)
    qtbot.waitUntil(lambda: run.history[-1].style_scale == pytest.approx(0.4), timeout=20000)
    assert run.stats.summary()["shown_s"]["p50"] > 0
    window.live.stop()
    assert not view.live and window.commands["transport.play"].isEnabled()


def test_live_ends_with_the_file(window, qtbot, gui_assets):
    """The run ends with its file and all of its audio becomes the clip, decoded offline (only
    its last 5 s were left)."""
    from memorytalker.media.audio import load_audio, n_frames_for

    assert window.live.start_file(gui_assets["clip"], realtime=False)
    qtbot.waitUntil(lambda: window.live.run is None, timeout=60000)
    s = window.session
    assert not window.view.live and s.audio_path.name == "live run 1"
    wav = load_audio(gui_assets["clip"])
    np.testing.assert_array_equal(s.audio, wav)
    wait_idle(qtbot, window)
    qtbot.waitUntil(lambda: s.features is not None and s.result.n_frames == n_frames_for(wav.size),
                    timeout=60000)


@pytest.mark.slow
def test_record_a_take_and_export_it(window, qtbot, gui_assets, tmp_path):
    s = window.session
    run = _live(window, qtbot, gui_assets, loop=True)
    window.commands["live.record"].trigger()
    assert run.recording and window.commands["live.record"].isChecked()
    qtbot.waitUntil(lambda: len(run._rec_frames) >= 30, timeout=60000)
    window.commands["live.record"].trigger()              # stop: the take becomes the clip
    assert window.live.run is None and not window.commands["live.record"].isChecked()
    assert s.audio_path.is_file() and s.audio_path.name.startswith("take-")   # saved as a WAV
    assert str(s.audio_path) in window.statusBar().currentMessage()
    n = s.result.n_frames
    assert n >= 30 and s.audio.size == round(n * 16000 / 30)
    wait_idle(qtbot, window)
    assert s.features is not None and s.features.n_frames == n   # overrides work on it now
    s.step(5)
    assert s.frame == 5
    s.set_generic(True)
    qtbot.waitUntil(lambda: s.result.overrides.generic, timeout=30000)   # decoded offline

    from memorytalker_studio.export_dialog import ExportDialog

    dlg = ExportDialog(s, window, folder=str(tmp_path))
    qtbot.addWidget(dlg)
    dlg.set_format("glb")
    assert dlg.path_edit.text().endswith(".glb") and not dlg.width_spin.isEnabled()
    dlg.start()
    qtbot.waitUntil(lambda: not dlg.running, timeout=90000)
    assert dlg.error is None, dlg.error
    gltf = pygltflib.GLTF2().load(str(dlg.output_path))
    assert len(gltf.meshes[0].primitives[0].targets) == 52
    assert gltf.accessors[gltf.animations[0].samplers[0].input].count == n
    assert dlg.output_path.with_suffix(".wav").exists()
    doc = json.loads(dlg.output_path.with_suffix(".run.json").read_text())
    from memorytalker.utils.files import sha256_file

    assert doc["extra"]["glb"]["targets"] == 52 and doc["audio_sha256"] == sha256_file(s.audio_path)


@pytest.mark.slow
def test_stop_live_keeps_the_whole_run(window, qtbot, gui_assets):
    run = _live(window, qtbot, gui_assets, loop=True)
    window.commands["live.stop"].trigger()
    assert window.live.run is None and not window.view.live
    s = window.session
    assert s.audio_path.name == "live run 1" and s.audio.size == run.audio().size
    assert s.audio.size >= run.stats.frames * 16000 / 30 - 1000     # every frame's audio
    wait_idle(qtbot, window)
    qtbot.waitUntil(lambda: s.features is not None and s.result is not None, timeout=60000)


def test_arkit_dock_shows_curves_and_playhead(window, qtbot):
    panel = window.arkit_panel
    window.docks["retrieved"].raise_()
    qtbot.waitUntil(lambda: not panel.shown, timeout=5000)
    panel.fit = None
    window.session.set_style_scale(1.7)          # a new result while tabbed away: not solved
    qtbot.waitUntil(lambda: window.session.result.style_scale == pytest.approx(1.7), timeout=30000)
    qtbot.wait(200)
    assert panel.fit is None
    window.docks["arkit"].raise_()               # shown: it solves the current result
    qtbot.waitUntil(lambda: panel.fit is not None, timeout=60000)
    s = window.session
    assert panel.fit.n_frames == s.n_frames and len(panel.top) == 8
    x, y = panel.curves[0].getData()
    assert len(x) == s.n_frames
    np.testing.assert_allclose(y, panel.fit.weights[:, panel.top[0]])
    spans = np.ptp(panel.fit.weights, axis=0)
    assert spans[panel.top[0]] == spans.max()
    s.seek(7)
    assert panel.playhead.value() == 7
    assert "lip fit error" in panel.plot.titleLabel.text


def test_export_dialog_arkit_csv(window, qtbot, tmp_path):
    from memorytalker_studio.export_dialog import ExportDialog

    dlg = ExportDialog(window.session, window, folder=str(tmp_path))
    qtbot.addWidget(dlg)
    dlg.set_format("arkit_csv")
    dlg.start()
    qtbot.waitUntil(lambda: not dlg.running, timeout=60000)
    assert dlg.error is None, dlg.error and dlg.output_path.suffix == ".csv"
    rows = list(csv.reader(open(dlg.output_path, newline="")))
    assert rows[0][:2] == ["Timecode", "BlendShapeCount"] and len(rows) == window.session.n_frames + 1
    doc = json.loads(dlg.output_path.with_suffix(".run.json").read_text())
    assert doc["extra"]["arkit"]["lip_error_mm"]["max"] >= 0


@pytest.mark.slow
def test_arkit_dock_follows_the_stream(window, qtbot, gui_assets):
    window.docks["arkit"].raise_()
    panel = window.arkit_panel
    qtbot.waitUntil(lambda: panel.fit is not None, timeout=60000)      # the clip's curves
    _live(window, qtbot, gui_assets, loop=True)
    assert panel.live is window.live.mode
    # the live windows' new frames are solved (not the whole window again each time)
    qtbot.waitUntil(lambda: len(panel._live_cache) >= 20, timeout=60000)
    qtbot.waitUntil(lambda: panel.fit is not None and panel.fit.n_frames >= 20
                    and panel._shown_result is window.session.result, timeout=60000)
    start = window.live.mode.window_start
    assert all(g >= start - 1000 for g in panel._live_cache)
    window.live.stop()
    assert panel.live is None and not panel._live_cache
