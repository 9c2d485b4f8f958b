"""The studio explains itself: help texts, read-outs, slot selection in one place, style
changes you can see, checkpoint facts, the file's own format, one frame count."""

from __future__ import annotations

import re

import numpy as np
import pytest
from PySide6.QtCore import QPointF

from tests.gui.helpers import hover, wait_idle

pytestmark = pytest.mark.gui


def _click(plot, x: float, y: float) -> None:
    from pyqtgraph.GraphicsScene.mouseEvents import MouseClickEvent
    from PySide6.QtCore import Qt

    class _Press:   # the minimal QGraphicsSceneMouseEvent pyqtgraph reads
        def __init__(self, pos):
            self._pos = pos

        def scenePos(self):  # noqa: N802 - the Qt name
            return self._pos

        def screenPos(self):  # noqa: N802 - the Qt name
            return self._pos

        def button(self):
            return Qt.MouseButton.LeftButton

        def buttons(self):
            return Qt.MouseButton.LeftButton

        def modifiers(self):
            return Qt.KeyboardModifier.NoModifier

    pos = plot.getViewBox().mapViewToScene(QPointF(x, y))
    plot.scene().sigMouseClicked.emit(MouseClickEvent(_Press(pos)))


def test_every_panel_says_what_it_is(window):
    from PySide6.QtWidgets import QToolButton

    from memorytalker_studio.help import PANEL_HELP, DockTitleBar

    for name, dock in window.docks.items():
        bar = dock.titleBarWidget()
        assert isinstance(bar, DockTitleBar), name
        helps = [b for b in bar.findChildren(QToolButton) if b.objectName().startswith("help.")]
        assert len(helps) == 1, name
        assert "shape" in PANEL_HELP[helps[0].objectName()[5:]][1].lower() or name == "log"
        assert dock.widget().whatsThis(), name
    assert window.view.whatsThis() and window.transport.whatsThis()
    for key in ("keys", "style", "retrieved", "waveform", "inspector", "view"):
        title, text = PANEL_HELP[key]
        # each names the dimensions of what it draws in the docs' italic letters (T frames, n slots, ...)
        assert len(text) > 200 and re.search(r"<i>[TnNVFKMk]</i>", text), key
    compare = PANEL_HELP["compare"][1]          # no arrays of its own: it gives its numbers' units
    assert len(compare) > 200 and "lip gap in mm" in compare and "LVE" in compare
    menu = [a.text() for a in window.menuBar().actions()[-1].menu().actions()]
    assert menu == ["Panel &Guide", "What's &This?", "&Checkpoint Info", "Keyboard Shortcuts"]
    window.commands.trigger("help.guide")
    html = window._guide_dialog.text.toPlainText()
    assert all(PANEL_HELP[k][0] in html for k in PANEL_HELP)
    window._guide_dialog.close()


def test_titles_words_first_and_axes_named(window):
    k = window.keys
    words, formula = k.heat.plot._mt_title
    assert words.startswith("Key address: which memory slot") and "softmax" in formula
    assert k.heat.plot.getAxis("left").labelText == "slot"
    assert k.heat.plot.getAxis("bottom").labelText == "frame"
    assert k.heat.bar.getAxis("left").labelText.startswith("weight")   # colour bar with its unit
    r = window.retrieved
    assert r.heat.plot.getAxis("left").labelText == "channel"
    assert r.heat.bar.getAxis("left").labelText == "feature value"
    assert window.waveform.plot.getAxis("left").labelText == "amplitude"
    assert window.style_panel.plot._mt_title[0].startswith("Style weights")
    assert window.keys.bars_plot.getAxis("bottom").labelText == "weight"   # "this frame" bars


def test_every_slot_row_is_named(window):
    labels = window.session.engine.slot_labels
    k = window.keys
    left = k.heat.plot.getAxis("left")._tickLevels[0]
    right = k.heat.plot.getAxis("right")._tickLevels[0]
    assert sorted([int(v) for v, _ in left + right]) == list(range(len(labels)))
    assert {t for _, t in left + right} == set(labels)
    st = window.style_panel.plot
    both = st.getAxis("bottom")._tickLevels[0] + st.getAxis("top")._tickLevels[0]
    assert sorted(int(v) for v, _ in both) == list(range(len(labels)))


def test_hover_reads_out_slot_frame_time_value(window, qtbot):
    s = window.session
    r = s.result
    shown = []
    bar = window.docks["keys"].titleBarWidget()
    window.keys.readout.connect(shown.append)
    slot, frame = 2, 10
    hover(window.keys.heat.plot, frame + 0.5, slot)
    label = s.engine.slot_labels[slot]
    value = float(r.key_address[frame, slot])
    assert shown[-1] == (f"slot {slot} '{label}'   frame {frame} / {r.n_frames} "
                         f"({frame / s.fps:.3f} s)   K = {value:.3f}")
    assert bar.readout.text() == shown[-1]                    # in the dock's title bar
    hover(window.keys.heat.plot, -50.0, slot)                # outside: cleared
    assert shown[-1] == ""
    got = []
    window.style_panel.readout.connect(got.append)
    (_x0, _x1), (y0, y1) = window.style_panel.plot.viewRange()
    hover(window.style_panel.plot, 3, 0.5 * (y0 + y1))
    assert f"slot 3 '{s.engine.slot_labels[3]}'" in got[-1]
    assert f"{r.predicted_style_weights[3]:.3f}" in got[-1]
    got = []
    window.retrieved.readout.connect(got.append)
    hover(window.retrieved.heat.plot, 5.5, 4)
    assert got[-1].startswith("channel 4   frame 5 /") and f"{r.retrieved[5, 4]:+.4f}" in got[-1]
    got = []
    window.waveform.readout.connect(got.append)
    hover(window.waveform.plot, 0.5, 0.0)
    assert got[-1].startswith("0.500 s   frame 15 /") and "amplitude" in got[-1]


def test_one_frame_count_everywhere(window, qtbot):
    from memorytalker_studio.tools import INSPECTOR

    s = window.session
    n = s.n_frames
    s.seek(n - 1)
    assert window.transport.readout.text().endswith(f"frame {n - 1} / {n}")
    window.commands.trigger("tools.inspector")
    insp = window.tools[INSPECTOR]
    qtbot.waitUntil(lambda: insp.idle, timeout=60000)
    assert f"of {n} frames" in insp.summary.text()


def test_clicks_open_the_slot_in_the_inspector_and_selectors_stay_in_sync(window, qtbot):
    from memorytalker_studio.tools import INSPECTOR

    s = window.session
    assert INSPECTOR not in window.tools
    _click(window.keys.heat.plot, 12.5, 3)                     # a key-address row
    insp = window.tools[INSPECTOR]
    assert s.frame == 12 and s.slot == 3 and insp.slot == 3
    assert window.docks["inspector"].isVisible()
    assert window.style_panel.slot_combo.currentIndex() == 3
    assert window.keys.sel_lines[0].value() == 3
    _click(window.style_panel.plot, 5, 0.01)                   # a style bar
    assert s.slot == 5 and insp.slot_combo.currentIndex() == 5
    insp.slot_combo.setCurrentIndex(1)                        # the inspector's selector
    assert s.slot == 1 and window.style_panel.slot_combo.currentIndex() == 1
    window.style_panel.slot_combo.setCurrentIndex(6)           # the Style panel's
    assert insp.slot == 6 and insp.slot_combo.currentIndex() == 6
    qtbot.waitUntil(lambda: insp.idle and insp.alone is not None and insp.alone.slot == 6,
                    timeout=60000)


def test_style_scale_entry_marks_and_lip_read_out(window, qtbot):
    from memorytalker.media.face import bundled_face_for
    from memorytalker_studio.panels.style import SCALE_MAX, SCALE_STEP

    s, st = window.session, window.style_panel
    assert st.scale_slider.maximum() * SCALE_STEP == pytest.approx(SCALE_MAX)   # fixed range
    pred = s.result.predicted_style_scale
    marks = {label.split()[0]: value for value, label, _c in st.scale_slider.marks}
    assert marks["1.0"] == round(1.0 / SCALE_STEP) and marks["pred"] == round(pred / SCALE_STEP)
    st.set_scale_value(1.0)                                    # typed: exactly 1
    wait_idle(qtbot, window)
    assert s.result.overrides.style_scale == 1.0 and s.result.style_scale == 1.0
    assert st.scale_slider.value() == 100 and st.scale_slider.maximum() == 500
    st.set_slider_scale(1.0)                                   # dragged: 1.00 too
    assert s.overrides.style_scale == 1.0
    qtbot.waitUntil(lambda: s.reference is not None and s.reference is not s.result, timeout=20000)
    face = bundled_face_for(s.result.vertices.shape[1])
    s.seek(7)
    now = face.lip_gap(s.result.vertices[7])[0] * 1000
    ref = face.lip_gap(s.reference.vertices[7])[0] * 1000
    assert st.lip_label.text() == f"{now:.2f} mm at this frame   predicted {ref:.2f} mm ({now - ref:+.2f})"
    # the same clip, a different clip length: the slider's range does not move
    window.commands.trigger("style.reset")
    wait_idle(qtbot, window)
    assert st.scale_slider.maximum() == 500 and "(= predicted)" in st.lip_label.text()


def test_difference_to_predicted_colours_the_face(window, qtbot):
    s = window.session
    s.set_style_scale(3.0 * max(0.2, s.result.predicted_style_scale))
    wait_idle(qtbot, window)
    qtbot.waitUntil(lambda: s.reference is not s.result, timeout=20000)
    window.commands.trigger("view.difference")
    assert window.view.difference and not window.commands["view.displacement"].isChecked()
    s.seek(9)
    want = np.linalg.norm(s.result.vertices[9] - s.reference.vertices[9], axis=1) * 1000
    shown = np.asarray(window.view.scene.mesh.point_data["displacement_mm"])
    np.testing.assert_allclose(shown, want, rtol=1e-4, atol=1e-6)
    lo, hi = window.view.scene.actor.mapper.scalar_range
    assert lo == 0 and hi == pytest.approx(window.view.difference_range_mm())
    window.commands.trigger("view.displacement")                # the two colourings exclude
    assert not window.commands["view.difference"].isChecked() and not window.view.difference


def test_inspector_shows_what_a_slot_moves(window, qtbot):
    from memorytalker_studio.tools import INSPECTOR

    window.commands.trigger("tools.inspector")
    insp = window.tools[INSPECTOR]
    qtbot.waitUntil(lambda: insp.idle and insp.alone is not None, timeout=60000)
    m = insp.alone
    top = insp.regions[0]
    assert f"moves the {top[0]} most" in insp.alone_label.text() and "vertex" not in insp.alone_label.text()
    assert insp.clim == (0.0, pytest.approx(max(1e-3, m.max_mm)))
    insp.fixed_spin.setValue(7.5)
    insp.fixed_box.setChecked(True)                            # one scale for every slot
    assert insp.clim == (0.0, 7.5)
    assert insp._scene.actor.mapper.scalar_range == (0.0, 7.5)
    arrows = insp.arrows_actor                                 # motion direction, drawn on top
    assert arrows is not None and insp._overlay.HasViewProp(arrows)
    insp.arrows_box.setChecked(False)
    assert insp.arrows_actor is None and not insp._overlay.HasViewProp(arrows)
    assert insp._outline.GetVisibility()                       # the neutral outline
    insp.set_view("side")
    assert insp._scene.camera == "side"
    insp.show_slot((insp.slot + 1) % insp.slot_combo.count())
    qtbot.waitUntil(lambda: insp.idle and insp.alone is not m, timeout=60000)
    assert insp.clim == (0.0, 7.5)                             # still the fixed scale
    assert "no phone timings" in insp.text.toPlainText() and "phones.json" in insp.text.toPlainText()


def test_checkpoint_info_and_implausible_motion(window, qtbot, tmp_path, gui_assets):
    from memorytalker.testing import tiny_checkpoint

    window.commands.trigger("help.checkpoint")
    dlg = window._checkpoint_dialog
    facts = dict(dlg.rows)
    for key in ("variant", "stage", "epochs", "validation LVE", "training data"):
        assert key in facts
    assert "plausible" in dlg.motion and window.session.motion_warning is None
    assert not window.motion_label.isVisible()
    dlg.close()
    wild = tiny_checkpoint(tmp_path / "wild", output_scale=0.5)   # moves the mesh far
    window.session.open_checkpoint(wild)
    wait_idle(qtbot, window)
    qtbot.waitUntil(lambda: window.session.motion_warning is not None, timeout=30000)
    assert "implausible motion" in window.motion_label.text()      # stays in the status bar
    assert window.motion_label.isVisible()
    # short (the whole line is its tooltip): the status bar keeps room for its own facts
    assert "(" not in window.motion_label.text() and ";" not in window.motion_label.text()
    assert window.session.motion_warning in window.motion_label.toolTip()
    window.commands.trigger("help.checkpoint")
    assert "implausible motion" in window._checkpoint_dialog.motion
    window._checkpoint_dialog.close()


def test_status_bar_names_the_files_own_format(window, qtbot, tmp_path):
    import soundfile as sf

    t = np.arange(int(1.0 * 48000)) / 48000
    wav = 0.3 * np.sin(2 * np.pi * 180 * t) * (0.5 + 0.5 * np.sin(2 * np.pi * 4 * t))
    path = tmp_path / "studio48.wav"
    sf.write(path, np.stack([wav, wav * 0.8], axis=1).astype(np.float32), 48000)
    window.open_path(path)
    qtbot.waitUntil(lambda: window.session.audio_path == path and window.runner.idle, timeout=30000)
    assert "studio48.wav 1.00 s, 48 kHz stereo -> 16 kHz mono" in window.status_label.text()
    # a narrow window shortens the facts with "..." (the tooltip has them all) instead of
    # clipping them mid-word or growing the window
    assert window.status_label.toolTip() == window.status_label.text()
    full = window.status_label.sizeHint().width()
    window.resize(800, window.height())
    qtbot.waitUntil(lambda: window.width() <= max(800, window.minimumSizeHint().width()))
    assert window.status_label.width() < full
    assert window.status_label.geometry().right() <= window.statusBar().width()


@pytest.mark.slow
def test_compare_panes_show_their_numbers_and_differences(window, qtbot, tmp_path):
    import soundfile as sf

    from memorytalker_studio.tools import COMPARE, INSPECTOR

    t = np.arange(int(0.8 * 16000)) / 16000
    sf.write(tmp_path / "other.wav", (0.2 * np.sin(2 * np.pi * 300 * t)).astype(np.float32), 16000)
    window.commands.trigger("tools.compare")
    cw = window.tools[COMPARE]
    cw.add_audio(tmp_path / "other.wav")
    qtbot.waitUntil(lambda: len(cw.panes) == 2 and cw.idle, timeout=60000)
    for w in cw.widgets:
        r = w.model.result
        text = w.readout.text().replace("\u00a0", " ")     # no-break spaces keep groups whole
        assert f"scale pred {r.predicted_style_scale:.2f} used {r.style_scale:.2f}" in text
        assert f"mean w_s {float(np.mean(r.style_weights)):.2f}" in text
        assert f"/ {r.n_frames}" in text
    labels = window.session.engine.slot_labels
    ov = cw.overlay
    ticks = ov.plot.getAxis("bottom")._tickLevels[0] + ov.plot.getAxis("top")._tickLevels[0]
    assert {t for _, t in ticks} == set(labels)                # slot names, not numbers
    ov.set_difference(True)
    a, b = (np.asarray(p.result.style_weights) for p in cw.panes)
    np.testing.assert_allclose(ov.shown[cw.panes[1].name], b - a, atol=1e-7)
    assert "minus" in ov.plot._mt_title[0]
    # a key-address row of the comparison opens the main inspector
    _click(cw._internals.heat.plot, 3.5, 2)
    assert window.tools[INSPECTOR].slot == 2 and window.session.slot == 2
    wait_idle(qtbot, window)


def test_slider_mark_labels_never_overlap():
    from memorytalker_studio.panels.style import spread_labels

    # the prediction 0.09 and the 1.0 mark 8 px apart: side by side, not on top of each other
    lefts = spread_labels([30.0, 38.0], [40.0, 20.0], 200.0)
    assert lefts[0] + 40.0 + 4.0 <= lefts[1]
    assert abs((lefts[0] + 20.0) - 30.0) < 1e-9               # the first one stays centred
    # input order kept; crowded at the right edge: pulled back inside the strip
    lefts = spread_labels([195.0, 190.0], [30.0, 30.0], 200.0)
    assert lefts[0] + 30.0 <= 200.0 and lefts[1] + 30.0 + 4.0 <= lefts[0]
    # far apart: each centred under its mark
    assert spread_labels([50.0, 150.0], [20.0, 20.0], 200.0) == [40.0, 140.0]
