"""The studio's 3D view (``memorytalker_studio.vtk_widget.RasterPlotter`` in
``memorytalker_studio.view3d.FaceView``): VTK renders off screen and the widget paints the frame.
Mouse orbit and zoom reach VTK's camera, a resize re-renders at the new size, a window grab
contains the face, file drops are left to the main window, and closing a view leaves VTK silent."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtCore import QPoint, QPointF, Qt
from PySide6.QtGui import QMouseEvent, QWheelEvent
from PySide6.QtWidgets import QApplication

BACKGROUND = np.array([0xF4, 0xF4, 0xF4])


@pytest.fixture
def session(sync_session):
    return sync_session


@pytest.fixture
def vtk_messages():
    """Everything VTK prints (warnings, errors) while the test runs."""
    from vtkmodules.vtkCommonCore import vtkOutputWindow, vtkStringOutputWindow

    previous = vtkOutputWindow.GetInstance()
    out = vtkStringOutputWindow()
    vtkOutputWindow.SetInstance(out)
    try:
        yield out
    finally:
        vtkOutputWindow.SetInstance(previous)


@pytest.fixture
def view(qtbot, session):
    import pyvista as pv

    from memorytalker_studio.view3d import FaceView

    pv.global_theme.multi_samples = 0
    v = FaceView(session, camera="front")
    qtbot.addWidget(v)
    v.resize(420, 360)
    v.show()
    qtbot.waitExposed(v)
    qtbot.waitUntil(lambda: v.plotter.frame_image is not None and
                    v.plotter.frame_image.shape[:2] == (v.plotter.height(), v.plotter.width()))
    yield v
    v.close_view()


def _face_fraction(img: np.ndarray) -> float:
    return float(np.any(np.abs(img[..., :3].astype(int) - BACKGROUND) > 12, axis=-1).mean())


def _send_drag(widget, start: QPointF, end: QPointF, button=Qt.MouseButton.LeftButton) -> None:
    def ev(kind, pos, buttons):
        return QMouseEvent(kind, pos, widget.mapToGlobal(pos), button, buttons,
                           Qt.KeyboardModifier.NoModifier)

    QApplication.sendEvent(widget, ev(QMouseEvent.Type.MouseButtonPress, start, button))
    for k in range(1, 9):
        p = start + (end - start) * (k / 8)
        QApplication.sendEvent(widget, ev(QMouseEvent.Type.MouseMove, p, button))
    QApplication.sendEvent(widget, ev(QMouseEvent.Type.MouseButtonRelease, end,
                                      Qt.MouseButton.NoButton))


def test_view_paints_the_rendered_face_and_a_window_grab_contains_it(view, qtbot):
    img = view.plotter.frame_image
    assert img.shape[:2] == (view.plotter.height(), view.plotter.width())
    assert _face_fraction(img) > 0.1
    grabbed = view.grab().toImage().convertToFormat(view.grab().toImage().Format.Format_RGB888)
    w, h = grabbed.width(), grabbed.height()
    arr = np.frombuffer(grabbed.constBits(), np.uint8).reshape(h, grabbed.bytesPerLine())[:, :3 * w]
    arr = arr.reshape(h, w, 3)
    pos = view.plotter.mapTo(view, QPoint(0, 0))
    part = arr[pos.y():pos.y() + img.shape[0], pos.x():pos.x() + img.shape[1]]
    assert np.abs(part.astype(int) - img[..., :3].astype(int)).mean() < 1.0
    # the frame follows the playhead: another frame, other pixels
    before = img.copy()
    view.session.seek(view.session.n_frames - 1)
    assert not np.array_equal(view.plotter.frame_image, before) or \
        np.allclose(view.session.result.vertices[0], view.session.result.vertices[-1])


def test_mouse_drag_orbits_and_wheel_zooms(view, qtbot):
    cam = view.plotter.renderer.GetActiveCamera()
    pos0, focal = np.array(cam.GetPosition()), np.array(cam.GetFocalPoint())
    img0 = view.plotter.frame_image.copy()
    c = QPointF(view.plotter.width() / 2, view.plotter.height() / 2)
    _send_drag(view.plotter, c, c + QPointF(80, 0))
    pos1 = np.array(cam.GetPosition())
    assert np.linalg.norm(pos1 - pos0) > 1e-3, "a left drag orbits the camera"
    assert np.linalg.norm(pos1 - focal) == pytest.approx(np.linalg.norm(pos0 - focal), rel=1e-3)
    assert not np.array_equal(view.plotter.frame_image, img0), "the orbit was rendered and shown"
    d0 = np.linalg.norm(np.array(cam.GetPosition()) - focal)
    for _ in range(2):
        QApplication.sendEvent(view.plotter, QWheelEvent(
            c, QPointF(view.plotter.mapToGlobal(c.toPoint())), QPoint(0, 0), QPoint(0, 120),
            Qt.MouseButton.NoButton, Qt.KeyboardModifier.NoModifier, Qt.ScrollPhase.NoScrollPhase,
            False))
    assert np.linalg.norm(np.array(cam.GetPosition()) - focal) < 0.95 * d0, "the wheel zooms in"
    # an orbited view keeps its pose when a frame is drawn
    pose = np.array(cam.GetPosition())
    view.session.seek(3)
    np.testing.assert_allclose(cam.GetPosition(), pose)


def test_resize_renders_at_the_new_size(view, qtbot):
    view.resize(300, 500)
    qtbot.waitUntil(lambda: view.plotter.frame_image.shape[:2] == (view.plotter.height(),
                                                                   view.plotter.width()))
    assert tuple(view.plotter.ren_win.GetSize()) == (view.plotter.width(), view.plotter.height())
    assert _face_fraction(view.plotter.frame_image) > 0.05


def test_file_drops_are_left_to_the_main_window(window):
    assert not window.view.plotter.acceptDrops()
    assert window.acceptDrops()


def test_closing_views_leaves_vtk_silent(qtbot, session, vtk_messages):
    from memorytalker_studio.view3d import FaceView

    views = [FaceView(session, camera=c) for c in ("front", "side")]
    for v in views:
        qtbot.addWidget(v)
        v.resize(240, 200)
        v.show()
    qtbot.waitUntil(lambda: all(v.plotter.frame_image is not None for v in views))
    session.seek(5)
    for v in views:
        v.close_view()
        v.close()
    session.seek(6)                  # a frame event after close draws nothing, says nothing
    QApplication.processEvents()
    assert vtk_messages.GetOutput() == ""


def test_a_view_covered_by_a_tool_window_skips_frames_and_catches_up(window, qtbot):
    from PySide6.QtWidgets import QWidget

    s, view = window.session, window.view
    tool = QWidget(window, Qt.WindowType.Window)      # a top-level tool window of the studio
    qtbot.addWidget(tool)
    top_left = view.mapToGlobal(QPoint(0, 0))
    tool.setGeometry(top_left.x() - 10, top_left.y() - 10, view.width() + 20, view.height() + 20)
    tool.show()
    tool.activateWindow()                             # a new tool window takes the focus
    qtbot.waitExposed(tool)
    qtbot.waitUntil(lambda: tool.isActiveWindow() and not window.isActiveWindow())
    assert tool.frameGeometry().contains(view.rect().translated(top_left))
    drawn, skipped = view.frames_rendered, view.frames_skipped
    for f in range(1, 6):
        s.seek(f)
    assert view.frames_rendered == drawn and view.frames_skipped == skipped + 5
    tool.move(top_left.x() + view.width() // 2, top_left.y())    # half the view shows again
    qtbot.waitUntil(lambda: view.frames_rendered == drawn + 1)
    np.testing.assert_allclose(view.points(), s.result.vertices[5], atol=1e-6)
    s.seek(6)                                                    # not covered: drawn at once
    assert view.frames_rendered == drawn + 2
    np.testing.assert_allclose(view.points(), s.result.vertices[6], atol=1e-6)
    tool.setGeometry(view.rect().translated(top_left).adjusted(-5, -5, 5, 5))
    s.seek(7)
    assert view.frames_rendered == drawn + 2
    tool.close()                                                 # closing it draws the frame
    qtbot.waitUntil(lambda: view.frames_rendered == drawn + 3)
    np.testing.assert_allclose(view.points(), s.result.vertices[7], atol=1e-6)


def test_renders_are_read_late_and_every_reader_sees_the_last_one(view, qtbot):
    """The window does not swap (no glFinish per render): two renders before a paint show the
    second, and pyvista's image / screenshot read the same back buffer as the widget paints."""
    r = view.session.result
    view.session.seek(0)
    first = view.plotter.frame_image.copy()
    view.scene.set_vertices(r.vertices[r.n_frames // 2])
    view.plotter.render()
    view.scene.set_vertices(r.vertices[-1])
    view.plotter.render()                 # no paint in between
    img = view.plotter.frame_image
    shot = np.asarray(view.plotter.image)
    assert shot.shape == img.shape[:2] + (3,)
    assert np.array_equal(shot, img[..., :3]), "screenshot = the frame the widget paints"
    view.scene.set_vertices(r.vertices[0])
    view.plotter.render()
    assert np.array_equal(view.plotter.frame_image, first), "the same vertices, the same pixels"


def test_the_views_renders_hold_the_gl_lock(view, qtbot):
    """The view's renders (ours, a paint, a mouse orbit) hold ``GL_LOCK``, which an export's
    off-screen renders in a worker thread hold too."""
    from memorytalker.media.render import GL_LOCK

    owned = []
    view.plotter.render_window.AddObserver("StartEvent", lambda *a: owned.append(GL_LOCK._is_owned()))
    view.plotter.render()
    view.plotter.resize(view.plotter.width() + 10, view.plotter.height())
    view.plotter.repaint()
    w = view.plotter
    c = QPointF(w.width() / 2, w.height() / 2)
    for kind, pos in ((QMouseEvent.Type.MouseButtonPress, c), (QMouseEvent.Type.MouseMove, c + QPointF(20, 5)),
                      (QMouseEvent.Type.MouseButtonRelease, c + QPointF(20, 5))):
        QApplication.sendEvent(w, QMouseEvent(kind, pos, pos, Qt.MouseButton.LeftButton,
                                              Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier))
    assert len(owned) >= 3 and all(owned), owned
