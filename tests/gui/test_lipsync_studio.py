"""Lip sync in the studio: the phone strip and the lip-gap curve under the waveform (one time
axis with the playhead), the Lip sync dock's check whose rows seek, the alignment found beside
a dev clip, help and read-outs, and bad alignments."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.gui.helpers import hover, wait_idle

pytestmark = pytest.mark.gui

DATA = Path(__file__).resolve().parents[1] / "data" / "real_speech"


@pytest.fixture
def dev_window(window, qtbot, tmp_path):
    """The studio on a real recording with its alignment beside it (LJ001-0002)."""
    for name in ("LJ001-0002.wav", "LJ001-0002.phones.json"):
        shutil.copy(DATA / name, tmp_path / name)
    clip = tmp_path / "LJ001-0002.wav"
    window.session.open_audio(clip)
    qtbot.waitUntil(lambda: window.session.audio_path == clip and window.lipsync.report is not None,
                    timeout=60000)
    wait_idle(qtbot, window)
    return window


def _x_edges(plot) -> tuple[float, float]:
    r = plot.getViewBox().sceneBoundingRect()
    return r.left(), r.right()


def test_the_strip_and_the_curve_show_the_alignment_beside_the_clip(dev_window, qtbot):
    w = dev_window
    ls, s = w.lipsync, w.session
    tracks = w.waveform.tracks
    assert ls.phones.source == "alignment" and ls.phones.path.name == "LJ001-0002.phones.json"
    item = tracks.item
    assert [p.phone for p in item.phones if p.phone != "sil"][:4] == ["ih", "n", "b", "iy"]
    assert [wd for _, _, wd in item.words] == ["in", "being", "comparatively", "modern"]
    rep = ls.report
    failing = {id(e.phone) for e in rep.failures}
    assert item.failing == failing
    # the lip-gap curve: one step per frame, the report's gap; a mark per failure
    x, y = tracks.curve.getData()
    assert len(x) == rep.n_frames + 1 and np.allclose(y, rep.gap_mm)
    assert np.allclose(x[:3], np.arange(3) / s.fps)
    mx, my = tracks.marks.getData()
    assert len(mx) == len(rep.failures) and np.allclose(my, [e.gap_mm for e in rep.failures])
    assert tracks.closed_line.value() == 2.5
    assert tracks.plot.getAxis("left").labelText == "lip gap (mm)"
    assert tracks.plot.getAxis("bottom").labelText == "time"          # (s): the unit
    # one time axis: the same seconds, the data areas one above the other
    for p in (tracks.strip, tracks.plot):
        assert p.getViewBox().viewRange()[0] == pytest.approx(w.waveform.plot.getViewBox().viewRange()[0])
        assert _x_edges(p) == pytest.approx(_x_edges(w.waveform.plot), abs=1.0)
    # ... and the playhead on all three
    s.seek(20)
    for line in (w.waveform.playhead, tracks.strip_playhead, tracks.playhead):
        assert line.value() == pytest.approx(20 / s.fps)


def test_the_mel_spectrogram_keeps_the_rows_aligned(dev_window, qtbot):
    w = dev_window
    w.waveform.set_mel(True)
    qtbot.wait(100)
    tracks = w.waveform.tracks
    for p in (tracks.strip, tracks.plot):
        assert _x_edges(p) == pytest.approx(_x_edges(w.waveform.plot), abs=1.0)
    w.waveform.set_mel(False)


def test_hover_reads_out_phone_word_and_gap(dev_window):
    w = dev_window
    tracks = w.waveform.tracks
    got = []
    w.waveform.readout.connect(got.append)
    hover(tracks.strip, 0.53, 0.5)                       # the /m/ of "comparatively"
    rep = w.lipsync.report
    m = next(e for e in rep.events if e.phone.phone == "m" and e.phone.word == "comparatively")
    assert got[-1].startswith("'m' of \"comparatively\"   0.500-0.560 s") and "bilabial: tightest" in got[-1]
    assert f"{m.gap_mm:.2f} mm at frame {m.frame}" in got[-1] and got[-1].endswith("[alignment]")
    hover(tracks.plot, (m.frame + 0.5) / rep.fps, 3.0)
    assert got[-1].startswith(f"{m.frame / rep.fps:.3f} s   frame {m.frame} / {rep.n_frames}")
    assert f"lip gap {rep.gap_mm[m.frame]:.2f} mm" in got[-1] and "in 'm' of \"comparatively\"" in got[-1]
    assert w.docks["waveform"].titleBarWidget().readout.text() == got[-1]


def test_the_check_lists_failures_and_a_row_click_seeks(dev_window, qtbot):
    w = dev_window
    panel, s = w.lipsync_panel, w.session
    rep = w.lipsync.report
    assert "phones from the alignment LJ001-0002.phones.json: 23 phones, 4 words" in panel.source.text()
    summary = panel.summary.text()
    assert "bilabials closed (&lt;= 2.5 mm)" in summary and "leading silence" in summary
    assert panel.table.rowCount() == len(rep.failures)
    panel.show_all.setChecked(True)
    assert panel.table.rowCount() == len(rep.events) == 5
    assert [panel.table.item(r, 3).text() for r in range(5)] == ["b", "m", "p", "m", "aa"]
    assert [panel.table.item(r, 2).text() for r in range(5)] == ["being", "comparatively",
                                                                 "comparatively", "modern", "modern"]
    assert panel.table.item(4, 6).text() == "\u2265 4"
    for r in (0, 3):
        panel.table.cellClicked.emit(r, 0)
        assert s.frame == rep.events[r].frame
        assert panel.table.item(r, 1).text() == str(rep.events[r].frame)
    got = []
    panel.readout.connect(got.append)
    panel.table.cellEntered.emit(2, 0)
    assert got[-1].startswith(f"frame {rep.events[2].frame} / {rep.n_frames}") and "'p' of" in got[-1]


def test_a_style_override_is_checked_again(dev_window, qtbot):
    w = dev_window
    before = w.lipsync.report
    w.session.set_style_scale(3.5)
    qtbot.waitUntil(lambda: w.lipsync.report is not before and w.lipsync.report is not None
                    and w.session.result.overrides.style_scale == 3.5, timeout=30000)
    wait_idle(qtbot, w)
    x, y = w.waveform.tracks.curve.getData()
    assert np.allclose(y, w.lipsync.report.gap_mm) and not np.allclose(y, before.gap_mm)


def test_sources_from_the_menus(dev_window, qtbot, errors, tmp_path, monkeypatch):
    w = dev_window
    ls = w.lipsync
    w.commands.trigger("lipsync.content_head")
    qtbot.waitUntil(lambda: ls.report is not None and ls.report.phones.source == "content head", timeout=60000)
    assert "content head" in w.lipsync_panel.source.text() and w.waveform.tracks.item.words == []
    good = tmp_path / "LJ001-0002.phones.json"
    monkeypatch.setattr("memorytalker_studio.window.QFileDialog.getOpenFileName", lambda *a, **k: (str(good), ""))
    w.commands.trigger("lipsync.open_alignment")
    qtbot.waitUntil(lambda: ls.report is not None and ls.report.phones.source == "alignment", timeout=30000)
    pytest.importorskip("pocketsphinx")
    monkeypatch.setattr("PySide6.QtWidgets.QInputDialog.getMultiLineText",
                        lambda *a, **k: ("in being comparatively modern", True))
    w.commands.trigger("lipsync.align_transcript")
    qtbot.waitUntil(lambda: ls.report is not None and ls.report.phones.source == "transcript", timeout=60000)
    assert [p.word for p in ls.phones.phones if p.phone == "p"] == ["comparatively"]
    assert "transcript, aligned by pocketsphinx" in w.lipsync_panel.source.text() and not errors


def test_help_for_the_strip_the_curve_and_the_check(window):
    from memorytalker_studio.help import PANEL_HELP

    title, text = PANEL_HELP["lipsync"]
    assert title == "Lip sync" and "did not close" in text and "2.5 mm" in text
    wave = PANEL_HELP["waveform"][1]
    assert "Phone strip" in wave and "Lip gap" in wave and "2.5 mm" in wave
    bar = window.docks["lipsync"].titleBarWidget()
    assert bar.help.objectName() == "help.lipsync"
    assert "lip-sync check" in window.lipsync_panel.whatsThis()


def test_the_closure_step_is_a_switch_and_the_curve_shades_where_it_sealed(window, qtbot, tmp_path):
    """Style > Bilabial Closure (C) switches the decode's closure step; the lip-gap curve is
    shaded by its weights; a checkpoint it does not apply to leaves the switch disabled."""
    from memorytalker.phonetics.phones import PHONES
    from memorytalker.testing import tiny_checkpoint

    s, act = window.session, window.commands["style.closure"]
    wait_idle(qtbot, window)
    assert not act.isEnabled() and s.result.closure is None          # 8 slots: not a phone head
    s.open_checkpoint(tiny_checkpoint(tmp_path / "phones", output_scale=0.0003, n_slots=len(PHONES)))
    qtbot.waitUntil(lambda: s.engine is not None and s.engine.config.n_slots == len(PHONES)
                    and s.result is not None and s.result.closure is not None
                    and window.lipsync.report is not None, timeout=60000)
    wait_idle(qtbot, window)
    assert act.isEnabled() and act.isChecked()
    tracks = window.waveform.tracks
    qtbot.waitUntil(lambda: len(tracks.sealed.getData()[1]) == s.result.n_frames, timeout=30000)
    top = tracks.plot.getViewBox().viewRange()[1][1]
    np.testing.assert_allclose(tracks.sealed.getData()[1], np.asarray(s.result.closure) * top, rtol=1e-5)
    act.trigger()
    qtbot.waitUntil(lambda: not s.decode_pending and s.result.closure is None, timeout=30000)
    assert s.overrides.closure == "off" and not act.isChecked()
    qtbot.waitUntil(lambda: len(tracks.sealed.getData()[1]) == 0, timeout=30000)
    s.reset_overrides()
    qtbot.waitUntil(lambda: not s.decode_pending and s.result.closure is not None, timeout=30000)
    assert act.isChecked()
