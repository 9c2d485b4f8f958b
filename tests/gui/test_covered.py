"""The main window's per-frame widgets (3D view, time panels, transport) skip their updates
while the comparison window covers them and show the current frame once it closes
(``memorytalker_studio.covered``)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.gui.helpers import wait_idle


def _shown_frames(win) -> dict[str, float]:
    """The frame each per-frame widget of the main window shows now."""
    fps = win.session.fps
    r = win.session.result
    keys_bars = int(np.argmin([np.abs(win.keys.bars.values - r.key_address[f]).max()
                               for f in range(r.n_frames)]))
    retrieved = int(np.argmin([np.abs(win.retrieved.curve.values - r.retrieved[f]).max()
                               for f in range(r.n_frames)]))
    return {
        "3d view": int(np.argmin(np.abs(win.view.points()[None] - r.vertices).max(axis=(1, 2)))),
        "waveform playhead": win.waveform.playhead.value() * fps,
        "overview playhead": win.waveform.overview.playhead.value() * fps,
        "key-address playhead": win.keys.heat.playhead.value() - 0.5,
        "key-address bars": keys_bars,
        "retrieved playhead": win.retrieved.heat.playhead.value() - 0.5,
        "retrieved diff playhead": win.retrieved.diff.playhead.value() - 0.5,
        "retrieved curve": retrieved,
        "transport slider": win.transport.slider.value(),
    }


def test_panels_behind_the_compare_window_skip_frames_and_show_the_current_one_after(window, qtbot):
    from memorytalker_studio.tools import COMPARE

    s = window.session
    wait_idle(qtbot, window)                          # the ARKit solve has drawn its curves
    assert s.result is not None and s.result.n_frames > 8
    s.seek(2)
    before = _shown_frames(window)
    assert all(v == pytest.approx(2) for v in before.values()), before
    lip_before = window.style_panel.lip_label.text()

    cw = window.tools.open(COMPARE)
    cw.setGeometry(window.frameGeometry().adjusted(-20, -20, 20, 20))   # covers all of it
    cw.activateWindow()
    qtbot.waitExposed(cw)
    qtbot.waitUntil(lambda: cw.isActiveWindow() and not window.isActiveWindow())
    gated = [window.view, window.waveform, window.waveform.overview, window.keys,
             window.retrieved, window.style_panel, window.transport]
    skipped = [w.frame_gate.skipped if w is not window.view else w.frames_skipped for w in gated]
    for f in range(3, 8):
        s.seek(f)
    assert _shown_frames(window) == before            # nothing drawn behind the compare window
    assert window.style_panel.lip_label.text() == lip_before
    now = [w.frame_gate.skipped if w is not window.view else w.frames_skipped for w in gated]
    assert [n - k for n, k in zip(now, skipped, strict=True)] == [5] * len(gated)
    cw.model.seek(7)                                  # the compare panes play on their own clock
    np.testing.assert_allclose(cw.widgets[0].view.points(), s.result.vertices[7], atol=1e-6)

    cw.close()                                        # the main window shows frame 7 again
    qtbot.waitUntil(lambda: all(v == pytest.approx(7) for v in _shown_frames(window).values()),
                    timeout=5000)
    window.style_panel._show_lip(7)
    lip_now = window.style_panel.lip_label.text()
    s.seek(7)
    assert window.style_panel.lip_label.text() == lip_now
    s.seek(8)                                         # uncovered: drawn at once
    assert all(v == pytest.approx(8) for v in _shown_frames(window).values())


def _seen(w) -> bool:
    return w.isVisible() and not w.visibleRegion().isEmpty()


def test_a_panel_tabbed_away_skips_frames_and_catches_up_when_raised(window, qtbot):
    """A dock behind another tab skips its frame updates and shows the current frame as soon
    as its tab is raised."""
    s = window.session
    arkit, retrieved = window.docks["arkit"], window.docks["retrieved"]
    retrieved.raise_()
    qtbot.waitUntil(lambda: not _seen(window.arkit_panel) and _seen(window.retrieved))
    s.seek(1)
    s.seek(4)
    assert window.retrieved.heat.playhead.value() == pytest.approx(4.5)
    assert window.arkit_panel.frame_gate.stale
    assert window.arkit_panel.playhead.value() != pytest.approx(4)
    arkit.raise_()
    qtbot.waitUntil(lambda: window.arkit_panel.playhead.value() == pytest.approx(4))
    assert not _seen(window.retrieved)
    s.seek(6)
    assert window.retrieved.frame_gate.stale        # tabbed away: skipped ...
    assert window.retrieved.heat.playhead.value() == pytest.approx(4.5)
    assert window.arkit_panel.playhead.value() == pytest.approx(6)
    retrieved.raise_()                                # ... and caught up when raised
    qtbot.waitUntil(lambda: window.retrieved.heat.playhead.value() == pytest.approx(6.5))
    assert not window.retrieved.frame_gate.stale

