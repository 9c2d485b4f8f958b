"""Time navigation of a long clip in the studio: the time panels show a window that pages with
the playhead, zoom and pan with the mouse, an overview strip of the whole clip; heatmaps draw
only what is visible."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QPoint, QPointF, Qt

from tests.gui.helpers import wait_idle

pytestmark = pytest.mark.gui


@pytest.fixture
def long_window(window, gui_assets, qtbot, tmp_path):
    """The studio on a 70 s clip (a repeated short clip)."""
    import soundfile as sf

    wav, sr = sf.read(str(gui_assets["clip"]), dtype="float32")
    reps = int(np.ceil(70.0 * sr / wav.size))
    path = tmp_path / "long.wav"
    sf.write(str(path), np.tile(wav, reps)[: int(70.0 * sr)], sr)
    s = window.session
    s.open_audio(path)
    qtbot.waitUntil(lambda: s.audio_path == path and s.n_frames == 2100, timeout=120000)
    wait_idle(qtbot, window)
    return window


def _x_range(plot):
    return plot.getViewBox().viewRange()[0]


@pytest.mark.slow
def test_time_panels_show_a_window_that_pages_with_the_playhead(long_window, qtbot):
    w = long_window
    s, nav = w.session, w.time_navigator
    fps = s.fps
    lo, hi = nav.visible()
    assert (lo, hi) == (0.0, 10.0) and nav.follow
    # every time panel shows the same seconds, in its own units
    assert _x_range(w.waveform.plot) == pytest.approx([0.0, 10.0])
    assert _x_range(w.keys.heat.plot) == pytest.approx([0.0, 10.0 * fps])
    assert _x_range(w.retrieved.diff.plot) == pytest.approx([0.0, 10.0 * fps])
    s.seek(int(5 * fps))
    assert nav.visible() == (0.0, 10.0)              # inside the page: nothing moves
    s.seek(int(35 * fps))
    lo, hi = nav.visible()
    assert hi - lo == pytest.approx(10.0) and lo < 35.0 < hi and 35.0 - lo == pytest.approx(5.0)
    assert _x_range(w.keys.heat.plot) == pytest.approx([lo * fps, hi * fps])    # a seek: centred
    s.seek(int(39.5 * fps))                          # playing on past the margin: the next page
    lo, hi = nav.visible()
    assert 39.5 - lo == pytest.approx(1.0) and hi - lo == pytest.approx(10.0)
    # the heatmaps hold only the visible frames as an image
    img = w.keys.heat.image.image
    assert img.shape[1] <= 10 * fps + 4 and w.keys.heat.data.shape[1] == 2100
    s.seek(s.n_frames - 1)
    assert nav.visible()[1] == pytest.approx(70.0)
    # the overview strip: the whole clip, the visible range, the playhead
    ov = w.waveform.overview
    assert ov.region.getRegion() == pytest.approx(nav.visible())
    assert ov.playhead.value() == pytest.approx((s.n_frames - 1) / fps)
    # ... over a time axis labelled in clock time, from the start to the end of the clip
    assert ov.plot.getAxis("bottom") is ov.axis and ov.axis.isVisible() and ov.axis.minutes
    width = ov.plot.getViewBox().width()
    texts = [t for spacing, values in ov.axis.tickValues(0.0, 70.0, width)
             for t in ov.axis.tickStrings(values, 1.0, spacing)]
    assert "0:00" in texts and any(t.startswith("1:") for t in texts), texts
    assert all(":" in t for t in texts)


@pytest.mark.slow
def test_wheel_zooms_drag_pans_and_follow_comes_back_on_play(long_window, qtbot):
    w = long_window
    s, nav = w.session, w.time_navigator
    s.seek(int(20 * s.fps))
    lo0, hi0 = nav.visible()
    view = w.waveform.widget
    vb = w.waveform.plot.getViewBox()
    centre = view.mapFromScene(vb.mapViewToScene(QPointF((lo0 + hi0) / 2, 0.0)))
    from PySide6.QtGui import QWheelEvent
    from PySide6.QtWidgets import QApplication

    ev = QWheelEvent(QPointF(centre), QPointF(view.mapToGlobal(centre)), QPoint(0, 0), QPoint(0, 240),
                     Qt.MouseButton.NoButton, Qt.KeyboardModifier.NoModifier, Qt.ScrollPhase.NoScrollPhase,
                     False)
    QApplication.sendEvent(view.viewport(), ev)
    qtbot.waitUntil(lambda: nav.visible()[1] - nav.visible()[0] < (hi0 - lo0) * 0.95, timeout=5000)
    assert not nav.follow and not w.waveform.follow_box.isChecked()
    lo1, hi1 = nav.visible()
    assert _x_range(w.keys.heat.plot) == pytest.approx([lo1 * s.fps, hi1 * s.fps], abs=1e-3)
    # a drag pans by as much as the mouse moved
    a = view.mapFromScene(vb.mapViewToScene(QPointF(lo1 + 0.75 * (hi1 - lo1), 0.0)))
    b = view.mapFromScene(vb.mapViewToScene(QPointF(lo1 + 0.25 * (hi1 - lo1), 0.0)))
    qtbot.mousePress(view.viewport(), Qt.MouseButton.LeftButton, pos=a)
    for i in range(1, 11):
        qtbot.mouseMove(view.viewport(), a + (b - a) * (i / 10))
    qtbot.mouseRelease(view.viewport(), Qt.MouseButton.LeftButton, pos=b)
    lo2, hi2 = nav.visible()
    assert lo2 == pytest.approx(lo1 + 0.5 * (hi1 - lo1), rel=0.1) and hi2 - lo2 == pytest.approx(hi1 - lo1)
    s.seek(int(60 * s.fps))                           # not following: the range stays
    assert nav.visible() == (lo2, hi2)
    s.play()                                          # playback follows again
    qtbot.waitUntil(lambda: nav.follow and nav.visible()[0] < 60 < nav.visible()[1], timeout=5000)
    s.pause()
    w.waveform.all_btn.click()
    assert nav.visible() == pytest.approx((0.0, 70.0))
    assert w.keys.heat.image.image.shape[1] <= 1500


def test_overview_click_seeks_and_region_drag_pans(long_window, qtbot):
    w = long_window
    s, nav = w.session, w.time_navigator
    ov = w.waveform.overview
    vb = ov.plot.getViewBox()
    pos = ov.mapFromScene(vb.mapViewToScene(QPointF(50.0, 0.0)))
    qtbot.mouseClick(ov.viewport(), Qt.MouseButton.LeftButton, pos=pos)
    assert s.frame == pytest.approx(50 * s.fps, abs=s.fps)
    assert nav.visible()[0] < 50.0 < nav.visible()[1]
    ov.region.setRegion((20.0, 30.0))                 # as a drag of the region does
    assert nav.visible() == pytest.approx((20.0, 30.0)) and not nav.follow


def test_clock_text():
    from memorytalker_studio.time_axis import clock_text

    assert clock_text(90.0, 10.0, True) == "1:30"
    assert clock_text(0.0, 30.0, True) == "0:00"
    assert clock_text(90.5, 0.5, True) == "1:30.5"
    assert clock_text(599.96, 0.05, True) == "9:59.96"
    assert clock_text(12.0, 2.0, False) == "12 s"
    assert clock_text(2.5, 0.5, False) == "2.5 s"


def _pixels(img):
    from PySide6.QtGui import QImage

    img = img.convertToFormat(QImage.Format.Format_RGB32)
    rows = np.frombuffer(img.constBits(), np.uint8).reshape(img.height(), img.bytesPerLine())
    return rows[:, :4 * img.width()].reshape(img.height(), img.width(), 4)[..., :3].copy()


def _on_screen_and_uncached(win, view):
    """(what the X server shows of ``view``'s viewport after the incremental repaints, a
    full repaint of it with every item cache off): a stale cache differs."""
    from PySide6.QtCore import QPoint
    from PySide6.QtWidgets import QApplication, QGraphicsItem

    vp = view.viewport()
    for _ in range(5):
        QApplication.processEvents()
    at = vp.mapTo(win, QPoint(0, 0))
    shown = win.screen().grabWindow(win.winId(), at.x(), at.y(), vp.width(), vp.height()).toImage()
    cached = [it for it in view.scene().items() if it.cacheMode() != QGraphicsItem.CacheMode.NoCache]
    for it in cached:
        it.setCacheMode(QGraphicsItem.CacheMode.NoCache)
    fresh = vp.grab().toImage()
    for it in cached:
        it.setCacheMode(QGraphicsItem.CacheMode.DeviceCoordinateCache)
    return _pixels(shown), _pixels(fresh)


def test_time_panels_cache_curves_and_repaint_a_narrow_playhead_strip(window, qtbot):
    """Curves are drawn from pixmaps (memorytalker_studio.time_axis.cache_static), the playhead repaints a
    strip a few pixels wide; what is on screen equals an uncached repaint after frames,
    a zoom, a new result and a switch to the mel view (no stale pixmap, no trail)."""
    from PySide6.QtWidgets import QApplication, QGraphicsItem

    w = window
    s, wf = w.session, w.waveform
    dc = QGraphicsItem.CacheMode.DeviceCoordinateCache
    assert wf.curve.curve.cacheMode() == dc and wf.overview.curve.cacheMode() == dc
    assert wf.tracks.curve.cacheMode() == dc and wf.tracks.item.cacheMode() == dc
    assert wf.playhead.cacheMode() == QGraphicsItem.CacheMode.NoCache
    for view, head in ((wf.widget, wf.playhead), (wf.overview, wf.overview.playhead),
                       (w.keys.glw, w.keys.heat.playhead)):
        assert view.mapFromScene(head.sceneBoundingRect()).boundingRect().width() <= 10

    def step(frames):
        for f in frames:
            s.seek(f)
            QApplication.processEvents()

    def same():
        for view in (wf.widget, wf.overview):
            shown, fresh = _on_screen_and_uncached(w, view)
            assert shown.shape == fresh.shape and (shown != fresh).any(axis=2).sum() == 0

    step(range(0, 25))
    same()
    w.time_navigator.set_range(0.2, 1.0, manual=True)      # a zoom: a new range
    step(range(10, 20))
    same()
    before = wf.tracks.curve.getData()[1].copy()
    w.style_panel.set_slider_scale(3.0)                    # a new result: a new lip-gap curve
    qtbot.waitUntil(lambda: s.result is not None and s.result.overrides.style_scale == 3.0
                    and not s.decode_pending, timeout=30000)
    wait_idle(qtbot, w)
    assert not np.array_equal(before, wf.tracks.curve.getData()[1])
    step(range(20, 28))
    same()
    wf.set_mel(True)                                       # the curve hidden, the playhead's pen
    step(range(28, 34))
    same()
