"""The studio's 3D view and the off-screen export render one frame alike (reference-image test).

One scene setup (``memorytalker.media.render.setup_scene`` + ``FaceScene``: lights, material,
camera, mouth centre) serves both paths; here the same frame of a real (tiny) model's result is
rendered through the GUI's 3D view (``memorytalker_studio.vtk_widget.RasterPlotter``) under Xvfb
and through ``render_frames`` off screen, and the pixels are compared. A negative control (other
lights) shows the comparison can fail.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

FRAME = 12


@pytest.fixture
def session(sync_session):
    sync_session.seek(FRAME)
    return sync_session


def _offscreen(result, triangles, size, camera, **kw) -> np.ndarray:
    from memorytalker.media import render

    one = SimpleNamespace(vertices=result.vertices[FRAME:FRAME + 1], template=result.template,
                          fps=result.fps)
    return next(iter(render.render_frames([one], triangles, size[0], size[1], camera, **kw)))


@pytest.mark.parametrize("camera", ["three_quarter", "mouth"])
def test_gui_view_and_export_render_the_same_frame(qtbot, session, camera):
    import pyvista as pv

    from memorytalker_studio.view3d import FaceView

    pv.global_theme.multi_samples = 0
    view = FaceView(session, camera=camera)
    qtbot.addWidget(view)
    view.setFixedSize(360, 300)
    view.show()
    qtbot.waitExposed(view)
    try:
        view.set_camera(camera)                    # framed for the final size
        gui = np.asarray(view.plotter.screenshot(return_img=True))[..., :3]
        size = (gui.shape[1], gui.shape[0])
        np.testing.assert_allclose(view.points(), session.result.vertices[FRAME], atol=1e-6)
        tri = np.asarray(session.engine.triangles)
        ref = _offscreen(session.result, tri, size, camera)
        assert ref.shape == gui.shape

        background = np.array([0xF4, 0xF4, 0xF4])
        face = np.any(np.abs(ref.astype(int) - background) > 12, axis=-1)
        assert face.mean() > 0.15, "the face should fill a good part of the frame"
        diff = np.abs(gui.astype(np.int16) - ref.astype(np.int16))
        changed = np.any(diff > 24, axis=-1).mean()
        assert diff.mean() < 1.5 and changed < 0.01, (diff.mean(), changed)

        # negative control: other lights are told apart by the same comparison
        other = _offscreen(session.result, tri, size, camera, lighting="headlight")
        d_other = np.abs(gui.astype(np.int16) - other.astype(np.int16))
        assert d_other.mean() > 3 * max(diff.mean(), 0.5), (d_other.mean(), diff.mean())
    finally:
        view.close_view()
