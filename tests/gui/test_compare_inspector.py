"""Comparison view, memory-slot inspector and speaker map on the tiny model (pytest-qt, Xvfb)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.gui.helpers import record_errors
from tests.helpers import write_tone

# tests.helpers.tone's voice here: an amplitude-modulated harmonic tone plus a little noise
VOICE = {"amp": 0.25, "envelope": (0.55, 0.45), "harmonics": 3, "noise": 0.01}


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    d = tmp_path_factory.mktemp("compare")
    a, b = d / "A_sentence01.wav", d / "B_sentence01.wav"
    write_tone(a, 1.5, 140.0, seed=1, **VOICE)
    write_tone(b, 1.0, 230.0, seed=2, **VOICE)
    return {"a": a, "b": b, "dir": d}


@pytest.fixture
def main(qtbot, gui_assets, clips, settings):
    """A main Session on the tiny model with clip A, through the Qt thread-pool runner."""
    import pyvista as pv

    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.session import Session
    from memorytalker_studio.runner import QtRunner

    pv.global_theme.multi_samples = 0
    runner = QtRunner()
    s = Session(runner, TimerClock())
    s.open_checkpoint(gui_assets["ckpt"])
    qtbot.waitUntil(lambda: s.engine is not None and runner.idle, timeout=60000)
    s.open_audio(clips["a"])
    qtbot.waitUntil(lambda: s.result is not None and runner.idle, timeout=60000)
    yield s
    runner.shutdown(5000)
    s.close()


@pytest.fixture
def dialogs(monkeypatch):
    return record_errors(monkeypatch, "memorytalker_studio.compare", "memorytalker_studio.speaker_map")


def _compare(qtbot, main):
    from memorytalker_studio.compare import CompareWindow

    cw = CompareWindow(main)
    qtbot.addWidget(cw)
    cw.resize(1000, 640)
    cw.show()
    qtbot.waitExposed(cw)
    return cw


@pytest.mark.slow
def test_two_clips_share_one_clock(qtbot, main, clips, dialogs):
    cw = _compare(qtbot, main)
    try:
        cw.add_audio(clips["b"])
        qtbot.waitUntil(lambda: len(cw.panes) == 2 and cw.idle, timeout=60000)
        a, b = cw.panes
        assert a.result is main.result and a.kind == "main"
        assert b.n_frames == 30 and a.n_frames == 45          # 1.0 s and 1.5 s at 30 fps
        # each pane its own camera, linked by view direction: orbit pane 1, pane 2 turns too
        cams = [w.view.plotter.renderer.GetActiveCamera() for w in cw.widgets]
        assert cams[0] is not cams[1]
        cams[0].Azimuth(40.0)
        cw.follow_view(cw.widgets[0])
        poses = [w.view.scene.view_pose() for w in cw.widgets]
        np.testing.assert_allclose(poses[1].direction, poses[0].direction, atol=1e-6)
        assert abs(poses[0].direction[0]) > 0.5               # turned, not the front view
        cw.set_camera("front")
        before = [w.view.points() for w in cw.widgets]
        cw.model.seek(20)
        assert cw.pane_frames() == [20, 20] and main.frame == 0   # its own clock, not the main one
        after = [w.view.points() for w in cw.widgets]
        for i, (p0, p1) in enumerate(zip(before, after, strict=True)):
            assert not np.allclose(p0, p1), f"pane {i} did not move"
            np.testing.assert_allclose(p1, cw.panes[i].result.vertices[20], atol=1e-6)
        main.seek(5)                                           # the main window's playhead
        assert cw.pane_frames() == [20, 20]
        # past the end of the shorter clip it holds its last frame, marked "ended"
        cw.model.seek(40)
        assert cw.pane_frames() == [40, 29]
        np.testing.assert_allclose(cw.widgets[1].view.points(), b.result.vertices[29], atol=1e-6)
        assert "ended at 1.00 s" in cw.widgets[1].readout.text().replace("\u00a0", " ")
        assert cw.widgets[1].view.scene.ended and not cw.widgets[0].view.scene.ended
        # the style overlay holds both panes' weights; selecting a pane rebinds the internals
        assert set(cw.overlay.values) == {a.name, b.name}
        cw.select_pane(1)
        assert cw._internals is not None and cw._internals.session is b
        assert set(cw.results()) == {a.name, b.name}
        assert dialogs == []
    finally:
        cw.shutdown()


def test_compare_window_transport_keys_timeline_and_sound(qtbot, main, clips, dialogs):
    """The window plays by itself: buttons and keys drive the comparison's clock, the slider
    and the timeline span the longest pane, a click on the timeline seeks, the sound is the
    chosen pane's."""
    from PySide6.QtCore import QPointF, Qt

    cw = _compare(qtbot, main)
    try:
        cw.add_audio(clips["b"])
        qtbot.waitUntil(lambda: len(cw.panes) == 2 and cw.idle, timeout=60000)
        m = cw.model
        cw.model.remove(0)                                    # the longer pane leaves ...
        assert m.n_frames == 30 and cw.transport.slider.maximum() == 29
        assert m.add_main() and m.n_frames == 45              # ... and comes back in front
        assert cw.transport.slider.maximum() == 44 and [w.model for w in cw.widgets] == m.panes
        assert "Space" in cw.transport.keys.text() and "Home/End" in cw.transport.keys.text()
        assert cw.commands["compare.play"].toolTip().startswith("Play/Pause (Space)")
        cw.activateWindow()
        qtbot.waitUntil(cw.isActiveWindow, timeout=5000)
        qtbot.keyClick(cw, Qt.Key.Key_End)
        assert m.frame == 44 and main.frame == 0
        qtbot.keyClick(cw, Qt.Key.Key_Left, Qt.KeyboardModifier.ShiftModifier)
        assert m.frame == 34
        qtbot.keyClick(cw, Qt.Key.Key_Right)
        assert m.frame == 35
        cw.transport.buttons["compare.home"].click()
        assert m.frame == 0
        cw.transport.slider.setValue(12)                      # scrub
        assert m.frame == 12 and cw.pane_frames() == [12, 12]
        qtbot.keyClick(cw, Qt.Key.Key_L)
        assert m.loop and cw.commands["compare.loop"].isChecked()
        qtbot.keyClick(cw, Qt.Key.Key_Space)
        assert m.playing and cw.timer.isActive()
        qtbot.waitUntil(lambda: m.frame > 14, timeout=10000)  # the window's timer ticks its clock
        qtbot.keyClick(cw, Qt.Key.Key_Space)
        assert not m.playing and not cw.timer.isActive()
        # the timeline: a lane per pane as long as it is, a click seeks there
        tl = cw.timeline
        assert tl.plot.viewRange()[0][1] == pytest.approx(1.5, abs=1e-6)
        vb = tl.plot.getViewBox()
        pos = vb.mapViewToScene(QPointF(1.215, 0.0))
        qtbot.mouseClick(tl.viewport(), Qt.MouseButton.LeftButton, pos=tl.mapFromScene(pos))
        assert m.frame == 36 and cw.widgets[1].model.ended
        # the sound: it moved to clip B with the main pane's removal and stays there; any
        # pane's when chosen, or none
        assert m.sound == 1 and [cw.sound_combo.itemText(i) for i in range(cw.sound_combo.count())] == [
            f"pane 1: {m.panes[0].name}", f"pane 2: {m.panes[1].name}", "no sound"]
        assert cw.sound_combo.currentIndex() == 1 and m.audio is m.panes[1].audio
        cw.sound_combo.setCurrentIndex(0)
        assert m.sound == 0 and m.audio is main.audio
        cw.sound_combo.setCurrentIndex(2)
        assert m.sound is None and m.audio is None
        assert dialogs == []
    finally:
        cw.shutdown()


def test_a_model_of_another_mesh_is_a_pane_on_its_own_mesh(qtbot, main, clips, dialogs, tmp_path):
    """A checkpoint of another topology (12 vertices) plays beside the default-like model:
    each pane draws its own mesh and frames it; what compares across meshes is shown."""
    from memorytalker.testing import tiny_checkpoint

    small = np.random.default_rng(0).normal(size=(12, 3)).astype(np.float32) * 0.05
    tri = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 6]], np.int32)
    other = tiny_checkpoint(tmp_path / "small", template=small, triangles=tri)
    cw = _compare(qtbot, main)
    try:
        cw.add_checkpoint(other)
        qtbot.waitUntil(lambda: cw.idle and len(cw.panes) == 2, timeout=60000)
        assert dialogs == []
        a, b = cw.panes
        assert (a.n_vertices, b.n_vertices) == (main.result.vertices.shape[1], 12)
        assert not cw.model.same_mesh(a, b) and b.triangles.tolist() == tri.tolist()
        cw.model.seek(7)
        for w, p in zip(cw.widgets, cw.panes, strict=True):
            np.testing.assert_allclose(w.view.points(), p.result.vertices[7], atol=1e-6)
        # each framed by the preset on its own template (two different cameras)
        poses = []
        for w in cw.widgets:
            cam = w.view.plotter.renderer.GetActiveCamera()
            pos, focal, _up = w.view.scene.preset_pose(cw.camera)
            np.testing.assert_allclose(cam.GetPosition(), pos, atol=1e-9)
            np.testing.assert_allclose(cam.GetFocalPoint(), focal, atol=1e-9)
            poses.append(pos)
        assert not np.allclose(poses[0], poses[1])
        text = cw.widgets[1].readout.text().replace("\u00a0", " ")
        assert "12 vertices" in text and "lip gap n/a" in text
        assert "lip gap n/a" not in cw.widgets[0].readout.text().replace("\u00a0", " ")
        # faces that do not fit the vertices are refused, nothing changes
        from memorytalker.studio.compare import GroundTruthClip

        gt = GroundTruthClip(np.zeros((5, 12, 3), np.float32), small, 30.0)
        assert cw.add_source("bad gt", gt, kind="ground_truth", triangles=np.array([[0, 1, 12]])) is False
        assert len(dialogs) == 1 and "do not index" in dialogs[0] and len(cw.panes) == 2
    finally:
        cw.shutdown()


def test_prediction_vs_ground_truth_errors(qtbot, main, dialogs):
    """A prediction pane coloured by error against a ground-truth pane; live LVE/FVE."""
    from memorytalker.studio.compare import ErrorTrack, GroundTruthClip, live_errors

    r = main.result
    rng = np.random.default_rng(3)
    gt_v = (np.asarray(r.vertices) + rng.normal(scale=0.001, size=r.vertices.shape)).astype(np.float32)
    lips = np.arange(0, 50)
    track = ErrorTrack.compute(r.vertices, gt_v, lips)
    for t in (0, 9, r.n_frames - 1):
        ref = live_errors(r.vertices, gt_v, lips, upto_frame=t)
        assert track.lve[t] == pytest.approx(ref["lve"], rel=1e-6)
        assert track.fve[t] == pytest.approx(ref["fve"], rel=1e-6)
    cw = _compare(qtbot, main)
    try:
        assert cw.add_source("pred", r, errors=track, kind="prediction", audio_path=main.audio_path)
        assert cw.add_source("gt", GroundTruthClip(gt_v, r.template, r.fps), kind="ground_truth",
                             audio_path=main.audio_path)
        cw.model.seek(9)
        pv = cw.widgets[1].view
        scalars = np.asarray(pv.scene.mesh.point_data["displacement_mm"])
        np.testing.assert_allclose(scalars, track.per_vertex_mm[9], rtol=1e-5, atol=1e-4)
        assert "LVE" in cw.widgets[1].readout.text()
        np.testing.assert_allclose(cw.widgets[2].view.points(), gt_v[9], atol=1e-6)
        cw.select_pane(2)                                  # ground truth: no internals, no crash
        assert cw._internals is None
        # the error over time against the ground truth: per frame, the largest lip-vertex
        # distance (mm) of each pane on the same clip; a click on the curve seeks there
        from memorytalker.media.face import load_face_asset

        face_lips = load_face_asset().lip_indices
        tl = cw.error_plot
        assert cw.tabs.currentWidget() is tl and tl.isVisible()
        assert set(tl.curves) == {cw.panes[0].name, "pred"}
        want = np.linalg.norm(np.asarray(r.vertices) - gt_v, axis=-1)[:, face_lips].max(axis=1) * 1000
        np.testing.assert_allclose(tl.curves["pred"], want, rtol=1e-4)
        np.testing.assert_allclose(tl.curves[cw.panes[0].name], want, rtol=1e-4)   # the same result
        from PySide6.QtCore import QPointF, Qt

        vb = tl.plot.getViewBox()
        pos = tl.mapFromScene(vb.mapViewToScene(QPointF(20.5 / r.fps, 1.0)))
        qtbot.mouseClick(tl.viewport(), Qt.MouseButton.LeftButton, pos=pos)
        assert cw.model.frame == 20
        cw.model.remove(0)                                 # ground truth without the main clip
        assert [p.kind for p in cw.panes] == ["prediction", "ground_truth"]
        assert set(tl.curves) == {"pred"} and len(cw.widgets) == 2
    finally:
        cw.shutdown()


@pytest.mark.slow
def test_inspector_slot(qtbot, main, clips, dialogs):
    from memorytalker_studio.inspection import SlotInspector

    cw = _compare(qtbot, main)
    insp = SlotInspector(main, results_provider=cw.results)
    qtbot.addWidget(insp)
    insp.resize(900, 600)
    insp.show()
    qtbot.waitExposed(insp)
    try:
        cw.add_audio(clips["b"])
        qtbot.waitUntil(lambda: len(cw.panes) == 2 and cw.idle, timeout=60000)
        r = main.result
        slot = int(np.argmax(np.asarray(r.key_address).sum(axis=0)))   # a slot that is used
        with qtbot.waitSignal(insp.aloneReady, timeout=60000):
            insp.show_slot(slot)
        x, y = insp.curve.getData()
        np.testing.assert_allclose(y, np.asarray(r.key_address)[:, slot], atol=1e-7)
        assert len(x) == r.n_frames
        m = insp.alone
        assert m is not None and m.slot == slot
        assert m.vertices.shape == r.template.shape and m.vertices.size > 0
        assert np.all(np.isfinite(m.displacement_mm)) and np.isfinite(m.max_mm) and m.max_mm > 0
        assert str(slot) in insp.alone_label.text() and "mm" in insp.alone_label.text()
        _colour_bar_clear_of_the_mouth(qtbot, insp, r.template)
        assert len(insp.weights) == 2                      # main + the comparison pane
        # cached: asking again shows it at once, no job
        insp.show_slot((slot + 1) % r.key_address.shape[1])
        qtbot.waitUntil(lambda: insp.idle, timeout=60000)
        insp.show_slot(slot)
        assert insp.alone is m and insp.idle
        main.seek(12)
        assert insp.playhead.value() == 12
        # phone timings (as a synthesized utterance has them): counts over the top frames
        insp.set_phones([("m", 0.0, 0.5), ("aa", 0.5, 2.0)])
        assert "phones under the" in insp.text.toPlainText()
        import re

        frames = np.flatnonzero(np.argmax(np.asarray(r.key_address), axis=1) == slot)
        m_line = re.search(r"^\s+m\s+(\d+)", insp.text.toPlainText(), re.M)
        n_m = int((frames < 15).sum())                     # frames 0..14 lie in [0, 0.5) s
        assert (int(m_line.group(1)) if m_line else 0) == n_m
    finally:
        insp.shutdown()
        cw.shutdown()


def _colour_bar_clear_of_the_mouth(qtbot, insp, template) -> None:
    """At its docked size (1600x1000 window) the inspector's colour bar, labels and title
    cover none of the lips, mouth corners, chin and jaw (it sat over the chin, where most
    slots move): the pixels the bar changes vs the projected mouth vertices."""
    import vtk

    from memorytalker.media.face import face_regions

    insp.resize(532, 600)
    qtbot.wait(200)
    insp.plotter.render()
    (bar,) = insp.plotter.scalar_bars.values()
    with_bar = insp.plotter.screenshot(return_img=True)
    bar.SetVisibility(False)
    insp.plotter.render()
    without = insp.plotter.screenshot(return_img=True)
    bar.SetVisibility(True)
    insp.plotter.render()
    covered = np.any(with_bar != without, axis=2)               # (H, W), row 0 at the top
    assert covered.sum() > 500                                  # the bar is drawn

    regions = face_regions(template)
    mouth = np.isin(regions.labels, [regions.names.index(n) for n in
                                     ("upper lip", "lower lip", "mouth corners", "chin", "jaw")])
    ren = insp.plotter.renderer
    coord = vtk.vtkCoordinate()
    coord.SetCoordinateSystemToWorld()
    h, w = covered.shape
    under = 0
    for p in np.asarray(template, dtype=np.float64)[mouth]:
        coord.SetValue(*p)
        x, y = coord.GetComputedDisplayValue(ren)
        under += bool(0 <= x < w and 0 <= y < h and covered[h - 1 - y, x])
    assert mouth.sum() > 0 and under == 0, f"{under} mouth/chin vertices under the colour bar"


def _forehead_pixels(insp, template) -> tuple[np.ndarray, np.ndarray]:
    """The inspector's pixels under the forehead vertices that face the camera, (N, 3)
    uint8, and the colour bar's colour of each vertex's displacement, (N, 3) 0-255."""
    import vtk

    from memorytalker.media.face import face_regions

    insp.plotter.render()
    img = insp.plotter.screenshot(return_img=True)
    regions = face_regions(template)
    idx = np.flatnonzero(regions.labels == regions.names.index("forehead"))
    normals = np.asarray(insp._scene.mesh.point_data["Normals"])[idx]
    idx = idx[normals[:, 2] > 0.8]
    lut = insp._scene.actor.mapper.lookup_table
    disp = np.asarray(insp._scene.mesh.point_data["displacement_mm"])
    ren = insp.plotter.renderer
    coord = vtk.vtkCoordinate()
    coord.SetCoordinateSystemToWorld()
    h, w = img.shape[:2]
    got, want = [], []
    for i in idx:
        coord.SetValue(*np.asarray(insp._scene.mesh.points[i], np.float64))
        x, y = coord.GetComputedDisplayValue(ren)
        if 0 <= x < w and 0 <= y < h:
            rgb = [0.0, 0.0, 0.0]
            lut.GetColor(float(disp[i]), rgb)
            got.append(img[h - 1 - y, x, :3])
            want.append(np.asarray(rgb) * 255.0)
    return np.asarray(got), np.asarray(want)


def test_inspector_face_has_its_colour_bars_colours_and_every_slot_ranks(qtbot, main, dialogs):
    """The slot-alone face is coloured as its colour bar says (it was drawn near black: the
    plotter's clear() took the lights and the face was lit by nothing), and the table of every
    slot's lip-gap effect ranks them by the lips and by face region; a click inspects a slot."""
    from memorytalker_studio.inspection import SlotInspector

    insp = SlotInspector(main)
    qtbot.addWidget(insp)
    insp.resize(900, 600)
    insp.show()
    qtbot.waitExposed(insp)
    try:
        r = main.result
        slot = int(np.argmax(np.asarray(r.key_address).sum(axis=0)))
        with qtbot.waitSignal(insp.aloneReady, timeout=60000):
            insp.show_slot(slot)
        assert insp.plotter.renderer.GetLights().GetNumberOfItems() > 0
        got, want = _forehead_pixels(insp, r.template)
        assert len(got) > 20
        assert np.median(got.sum(axis=1)) > 0.8 * np.median(want.sum(axis=1))   # not near black
        assert np.median(np.abs(got.astype(float) - want), axis=0).max() < 40      # its colours
        assert "the lips: lip gap" in insp.alone_label.text()
        assert insp.effect is not None and insp.effect.slot == slot
        if insp.clip_effect.frames.size:
            assert "in this clip, at its" in insp.alone_label.text()

        insp.tabs.setCurrentIndex(1)                         # every slot: computed when shown
        qtbot.waitUntil(lambda: insp.idle and insp.effects is not None, timeout=120000)
        n = main.engine.config.n_slots
        assert insp.table.rowCount() == n
        insp.rank_by("closes the lips most")
        gaps = {e.slot: e.lip_gap_mm for e in insp.effects}
        order = insp.table_slots()
        assert [gaps[k] for k in order] == sorted(gaps.values())
        assert float(insp.table.item(0, 1).text()) == pytest.approx(min(gaps.values()), abs=0.006)
        insp.rank_by("lower lip")
        assert insp.table.horizontalHeaderItem(5).text() == "lower lip mm"
        lower = [float(insp.table.item(i, 5).text()) for i in range(n)]
        assert lower == sorted(lower, reverse=True)
        other = insp.table_slots()[1]
        insp.table.cellClicked.emit(1, 0)
        assert insp.slot == other and main.slot == other
        with pytest.raises(ValueError):
            insp.rank_by("ears")
    finally:
        insp.shutdown()


def test_speaker_map_on_four_clips(qtbot, main, tmp_path, dialogs):
    from memorytalker_studio.speaker_map import SpeakerMapWindow

    folder = tmp_path / "clips"
    folder.mkdir()
    for i, name in enumerate(("A_sentence01", "A_sentence02", "B_sentence01", "B_sentence02")):
        write_tone(folder / f"{name}.wav", 0.6, 120.0 if name[0] == "A" else 260.0, seed=i, **VOICE)
    w = SpeakerMapWindow(main)
    qtbot.addWidget(w)
    w.show()
    with qtbot.waitSignal(w.finished, timeout=60000) as sig:
        assert w.compute(folder)
    assert sig.args[0] is not None
    assert w.map.speakers == ("A", "B")
    assert w.n_points("style") == 4 and w.n_points("retrieved") == 4
    assert "silhouette" in w.plots["style"].titleLabel.text
    assert w.progress_dialog is None and dialogs == []


@pytest.mark.slow
def test_window_actions_open_the_tools(qtbot, window, clips):
    """Tools menu actions (registry ids, default keys that clash with nothing)."""
    from collections import Counter

    from memorytalker_studio.tools import COMPARE, INSPECTOR, SPEAKER_MAP

    a = window.commands
    keys = Counter(k for _id, _t, ks in a.shortcut_table() for k in ks.split(", ") if k)
    assert not [k for k, n in keys.items() if n > 1], keys
    for aid, key in (("tools.compare", "Ctrl+K"), ("tools.inspector", "I"),
                     ("tools.speaker_map", "Ctrl+Shift+M")):
        assert key in a.spec(aid).keys
    a.trigger("tools.compare")
    cw = window.tools[COMPARE]
    assert cw.isVisible() and len(cw.panes) == 1 and cw.panes[0].result is window.session.result
    a.trigger("tools.inspector")
    insp = window.tools[INSPECTOR]
    assert "inspector" in window.docks
    qtbot.waitUntil(lambda: insp.idle, timeout=60000)
    window.style_panel.slot_combo.setCurrentIndex(3)      # any panel can pick the slot
    assert insp.slot == 3
    qtbot.waitUntil(lambda: insp.idle and insp.alone is not None and insp.alone.slot == 3,
                    timeout=60000)
    cw.add_audio(clips["b"])
    qtbot.waitUntil(lambda: len(cw.panes) == 2 and cw.idle, timeout=60000)
    assert len(insp.weights) == 2                          # the comparison pane joined
    a.trigger("tools.speaker_map")
    assert window.tools[SPEAKER_MAP].isVisible()
    cw.model.seek(5)
    assert cw.pane_frames() == [5, 5]


def test_dataset_sequence_prediction_vs_ground_truth(qtbot, main, tmp_path, dialogs):
    from memorytalker.testing import tiny_faceformer_corpus

    root = tiny_faceformer_corpus(tmp_path / "voca", n_vertices=main.engine.config.n_vertices)
    cw = _compare(qtbot, main)
    try:
        cw.add_dataset_sequence(root, "test", "FaceTalk_170809_00138_TA_sentence21", kind="vocaset")
        qtbot.waitUntil(lambda: cw.idle, timeout=60000)
        assert dialogs == []
        kinds = [p.kind for p in cw.panes]
        assert kinds == ["main", "prediction", "ground_truth"]
        pred, gt = cw.panes[1], cw.panes[2]
        assert pred.n_frames == gt.n_frames == 30            # 1 s at 60 fps -> 30 fps
        cw.model.seek(10)
        err = np.linalg.norm(pred.result.vertices[10] - gt.result.vertices[10], axis=-1) * 1000
        np.testing.assert_allclose(pred.errors.at(10)[0], err, rtol=1e-4, atol=1e-3)
        assert "LVE" in cw.widgets[1].readout.text()
    finally:
        cw.shutdown()


@pytest.mark.slow
def test_export_comparison(qtbot, main, clips, dialogs, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    cw = _compare(qtbot, main)
    try:
        cw.add_audio(clips["b"])
        qtbot.waitUntil(lambda: len(cw.panes) == 2 and cw.idle, timeout=60000)
        dlg = cw.export_dialog()
        dlg.path_edit.setText(str(tmp_path / "cmp.mp4"))
        dlg.width_spin.setValue(96)
        dlg.height_spin.setValue(96)
        dlg.start()
        qtbot.waitUntil(lambda: not dlg.running, timeout=60000)
        qtbot.waitUntil(lambda: dlg.output_path is not None or dlg.error is not None, timeout=5000)
        assert dlg.error is None, dlg.error
        assert (tmp_path / "cmp.mp4").stat().st_size > 1000
    finally:
        cw.shutdown()


def test_inspector_shows_the_bundled_samples_phones(qtbot, main, dialogs):
    """The bundled sample.wav has a phones.json sidecar: opened in the studio, the slot
    inspector takes its phones (not the recogniser's, which the phone-head model does not
    get at all) and counts them under the slot's top frames."""
    from memorytalker.data.alignment import read_alignment
    from memorytalker.paths import sample_audio
    from memorytalker_studio.inspection import SlotInspector

    main.open_audio(sample_audio())
    qtbot.waitUntil(lambda: main.result is not None and main.audio_path == sample_audio()
                    and main.runner.idle, timeout=60000)
    insp = SlotInspector(main)
    qtbot.addWidget(insp)
    insp.resize(900, 600)
    insp.show()
    qtbot.waitExposed(insp)
    try:
        assert insp.phones == read_alignment(sample_audio().with_name("sample.phones.json"))
        r = main.result
        phones, source = insp._clip_phones(r)
        assert phones is insp.phones and source == "from the clip's phone timings"
        slot = int(np.argmax(np.asarray(r.key_address).sum(axis=0)))
        insp.show_slot(slot)
        qtbot.waitUntil(lambda: insp.idle, timeout=60000)
        text = insp.text.toPlainText()
        assert "phones under the" in text and "from the clip's phone timings" in text
    finally:
        insp.shutdown()
