"""The 3D view: the animated head of a :class:`Session` in a
:class:`memorytalker_studio.vtk_widget.RasterPlotter` (VTK renders off screen, the widget paints the frame).

:class:`FaceView` is a reusable widget: it observes one session (its ``result`` and ``frame``
events) and draws through :func:`memorytalker.media.render.setup_scene` and
:class:`memorytalker.media.render.FaceScene`, the scene setup the headless export uses (same
lights, material, camera and mouth centre: ``tests/gui/test_render_parity.py`` compares the
pixels). Each frame only the mesh points (and normals / scalars) are rewritten in place and
the view re-rendered on the GUI thread; no actor is re-created. Several FaceViews may observe
several sessions that share one clock (comparison panes); a subclass colours the mesh by its
own per-vertex values through the public hook :meth:`FaceView.frame_scalars`.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import pyvista as pv
from PySide6.QtWidgets import QVBoxLayout, QWidget
from pyvista.plotting import BasePlotter

from memorytalker.media.face import load_face_asset
from memorytalker.media.render import (
    CAMERA_PRESETS,
    DEFAULT_BACKGROUND,
    DEFAULT_LIGHTING,
    LIGHTING_STYLES,
    FaceScene,
    camera_position,
    setup_scene,
)
from memorytalker_studio.covered import FrameGate
from memorytalker_studio.vtk_widget import RasterPlotter

if TYPE_CHECKING:
    from memorytalker.studio.compare import ComparisonPane
    from memorytalker.studio.session import Session

log = logging.getLogger(__name__)

class FaceView(QWidget):
    """3D view of ``session``'s current result at its playhead.

    Args:
        session: the :class:`memorytalker.studio.session.Session` to observe.
        camera: initial camera preset name (``memorytalker.media.render.CAMERA_PRESETS``).
        label: optional text in the upper-left corner of the view.
        lighting: one of ``memorytalker.media.render.LIGHTING_STYLES``; default the export's
            ("studio": a headlight and a key light).
        scalars: colour the mesh by per-vertex values from the start (default: displacement
            |v - template| in mm; a subclass supplies others with :meth:`frame_scalars`).
        clim: colour limits of the scalars; scalar_title, scalar_bar_args: the colour bar's
            title and pyvista options.
    Attributes:
        plotter: the :class:`memorytalker_studio.vtk_widget.RasterPlotter` (a pyvista ``BasePlotter``).
        scene: the current ``FaceScene`` (None until a result exists).
        frames_rendered: count of frame renders (benchmarks, tests).
        frames_skipped: frames not rendered because a tool window covered the view.
    """

    def __init__(self, session: Session | ComparisonPane, parent: QWidget | None = None, *,
                 camera: str = "front",
                 label: str | None = None, lighting: str = DEFAULT_LIGHTING,
                 scalars: bool = False, clim: tuple[float, float] = (0.0, 5.0),
                 scalar_title: str = "displacement (mm)",
                 scalar_bar_args: dict[str, Any] | None = None) -> None:
        super().__init__(parent)
        self.session = session
        self.camera = camera if camera in CAMERA_PRESETS else "front"
        self.label = label
        self.wireframe = False
        self.flat = False
        self.displacement = bool(scalars)
        self.difference = False          # colour by |v - predicted| (the session's reference)
        self._diff_clim = (0.0, 1.0)
        self.clim = clim
        self.scalar_title = scalar_title
        self.scalar_bar_args = scalar_bar_args
        self.scene: FaceScene | _PointScene | None = None
        self._template: np.ndarray | None = None
        self._triangles: np.ndarray | None = None
        self.frames_rendered = 0
        self._gate = FrameGate(self, self._catch_up)   # skips renders while a tool window covers it
        self.last_render_s = 0.0
        self._camera_applied_size: tuple[int, int] | None = None
        self._camera_applied_pose: tuple | None = None    # the preset's pose as applied

        self._shown: tuple[Any, int] | None = None   # (result, frame) now on screen
        self.live = False     # True: live mode draws (show_vertices); frame events do not
        self.setMinimumSize(320, 240)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.plotter = RasterPlotter(self, multi_samples=0, lighting="none")
        self.lighting = ""
        self.set_lighting(lighting)
        layout.addWidget(self.plotter.interactor)
        self._unsubscribe = [session.subscribe("result", self._on_result),
                             session.subscribe("frame", self._on_frame)]
        if "reference" in getattr(session, "EVENT_NAMES", ()):
            self._unsubscribe.append(session.subscribe("reference", self._on_reference))
        if session.result is not None:
            self._on_result(session.result)
        else:
            self._show_neutral_face()

    def _show_neutral_face(self) -> None:
        """Before any result: the bundled face at rest, so the view is never blank."""
        try:
            asset = load_face_asset()
        except Exception as err:  # noqa: BLE001 - no asset: an empty view is fine
            log.debug("no face asset for the empty view: %s", err)
            return
        self._template = np.asarray(asset.neutral, dtype=np.float32)
        self._triangles = np.asarray(asset.triangles)
        self._build_scene(reset_camera=True)
        self.plotter.render()

    # -- session events ------------------------------------------------------------------
    def _on_result(self, result) -> None:
        template = np.asarray(result.template, dtype=np.float32)
        engine = self.session.engine
        tri = getattr(engine, "triangles", None) if engine is not None else None
        tri = None if tri is None else np.asarray(tri)
        same = (self.scene is not None and self._template is not None
                and template.shape == self._template.shape and np.array_equal(template, self._template)
                and ((tri is None and self._triangles is None)
                     or (tri is not None and self._triangles is not None
                         and tri.shape == self._triangles.shape)))
        if not same:
            self._shown = None
            self._template, self._triangles = template, tri
            self._build_scene(reset_camera=True)
        elif self.difference:
            self._shown = None
            self._build_scene(reset_camera=False)   # the colour scale follows the new result
        self._on_frame(self.session.frame)

    def _on_frame(self, frame: int) -> None:
        result = self.session.result
        if result is None or self.scene is None or self.live:
            return
        frame = min(max(0, int(frame)), result.n_frames - 1)
        if self._shown is not None and self._shown[0] is result and self._shown[1] == frame:
            return                       # already on screen (result + frame events coalesce)
        if self._gate.skip():
            self._shown = None           # drawn when the covering tool window moves away
            return
        self._shown = (result, frame)
        t0 = time.perf_counter()
        values = self.frame_scalars(frame) if self.scene.scalars_enabled else None
        self.scene.set_vertices(result.vertices[frame], update_scalars=values is None)
        if values is not None:
            self.scene.set_scalars(values)
        self.plotter.render()
        self.frames_rendered += 1
        self.last_render_s = time.perf_counter() - t0

    # -- hidden behind a tool window --------------------------------------------------------
    @property
    def frames_skipped(self) -> int:
        """Frames not rendered because a tool window covered the view (:mod:`memorytalker_studio.covered`)."""
        return self._gate.skipped

    def _catch_up(self) -> None:
        if self._unsubscribe and not self.live:
            self._on_frame(self.session.frame)

    def redraw(self) -> None:
        """Draw the session's result at its playhead again (e.g. after live mode)."""
        self._shown = None
        self._on_frame(self.session.frame)

    def show_vertices(self, vertices: np.ndarray) -> None:
        """Draw (V, 3) vertices now, outside the session's playhead (a live stream's newest
        frame; with :attr:`live` set the session's frame events then leave the view alone)."""
        if self.scene is None:
            return
        t0 = time.perf_counter()
        self._shown = None
        self.scene.set_vertices(vertices)
        self.plotter.render()
        self.frames_rendered += 1
        self.last_render_s = time.perf_counter() - t0

    def frame_scalars(self, frame: int) -> np.ndarray | None:
        """Per-vertex values (V,) to colour ``frame`` by (with ``clim``), or None for the
        displacement |v - template| in mm. The hook for subclasses (comparison error maps).
        In difference mode: |v - v_predicted| in mm against the session's ``reference``."""
        if not self.difference:
            return None
        r, ref = self.session.result, getattr(self.session, "reference", None)
        if r is None or ref is None or ref.vertices.shape != r.vertices.shape:
            return np.zeros(r.vertices.shape[1] if r is not None else 0, np.float32)
        return np.linalg.norm(r.vertices[frame] - ref.vertices[frame], axis=1) * 1000.0

    def difference_range_mm(self) -> float:
        """The top of the difference colour scale (mm): the 99.5th percentile of
        |v - v_predicted| over the 10 s around the playhead (frames a long clip has computed
        for the view anyway), at least 0.05 mm."""
        r, ref = self.session.result, getattr(self.session, "reference", None)
        if r is None or ref is None or ref.vertices.shape != r.vertices.shape:
            return 1.0
        half = int(5 * r.fps)
        a = max(0, min(int(self.session.frame), r.n_frames - 1) - half)
        b = min(r.n_frames, a + 2 * half)
        d = np.linalg.norm(np.asarray(r.vertices[a:b]) - np.asarray(ref.vertices[a:b]), axis=-1) * 1000.0
        return float(max(0.05, np.percentile(d, 99.5)))

    def _on_reference(self, _ref) -> None:
        if self.difference:
            self._rebuild()

    # -- scene -----------------------------------------------------------------------------
    def _build_scene(self, reset_camera: bool) -> None:
        cam = None if reset_camera or self.scene is None else self.plotter.camera_position
        if self.scene is not None:
            self.plotter.remove_actor(self.scene.actor, render=False)
            self.scene = None
        if self._template is None:
            return
        if self._triangles is None or len(self._triangles) == 0:
            self.scene = _PointScene(self.plotter, self._template)
        else:
            scalars = self.displacement or self.difference
            clim, title = self.clim, self.scalar_title
            if self.difference:
                clim, title = (0.0, self.difference_range_mm()), "|override - predicted| (mm)"
            self.scene = FaceScene(self.plotter, self._template, self._triangles,
                                   shading="flat" if self.flat else "smooth",
                                   wireframe=self.wireframe, scalars=scalars,
                                   clim=clim, camera=self.camera, label=self.label,
                                   show_scalar_bar=scalars, scalar_title=title,
                                   scalar_bar_args=self.scalar_bar_args)
        if cam is not None:
            self.plotter.camera_position = cam
        else:
            self._apply_camera()

    def _apply_camera(self) -> None:
        if self.scene is None:
            return
        self.scene.set_camera(self.camera)
        self._camera_applied_size = (self.plotter.width(), self.plotter.height())
        self._camera_applied_pose = self._camera_pose()

    def _camera_pose(self) -> tuple:
        cam = self.plotter.renderer.GetActiveCamera()
        return tuple(np.round(np.concatenate([cam.GetPosition(), cam.GetFocalPoint(),
                                              cam.GetViewUp()]), 9))

    def resizeEvent(self, event) -> None:  # noqa: N802
        super().resizeEvent(event)
        size = (self.plotter.width(), self.plotter.height())
        if self.scene is not None and size != self._camera_applied_size:
            if self._camera_pose() == self._camera_applied_pose:
                self._apply_camera()   # keep the preset framed for the new aspect ...
            else:                      # ... unless the user orbited it: that view stays
                self._camera_applied_size = size

    # -- commands --------------------------------------------------------------------------
    def set_camera(self, preset: str) -> None:
        """Use a camera preset: front, three_quarter, side, mouth."""
        if preset not in CAMERA_PRESETS:
            raise ValueError(f"unknown camera preset {preset!r}")
        self.camera = preset
        self._apply_camera()
        self.plotter.render()

    def set_lighting(self, lighting: str) -> None:
        """One of ``LIGHTING_STYLES``: "studio" (the export's), "light_kit" (five lights,
        slower in software GL) or "headlight"."""
        if lighting not in LIGHTING_STYLES:
            raise ValueError(f"unknown lighting {lighting!r}; one of {', '.join(LIGHTING_STYLES)}")
        if lighting == self.lighting:
            return
        setup_scene(self.plotter, lighting=lighting, background=DEFAULT_BACKGROUND)
        self.lighting = lighting
        self.plotter.render()

    def set_wireframe(self, on: bool) -> None:
        self.wireframe = bool(on)
        if self.scene is not None:
            self.scene.actor.prop.style = "wireframe" if on else "surface"
            self.plotter.render()

    def set_flat_shading(self, on: bool) -> None:
        self.flat = bool(on)
        self._rebuild()

    def set_displacement(self, on: bool) -> None:
        """Colour the head by per-vertex displacement |v - template| (mm)."""
        self.displacement = bool(on)
        if on:
            self.difference = False
        self._rebuild()

    def set_difference(self, on: bool) -> None:
        """Colour the head by |v - v_predicted| (mm): how far the current overrides move each
        vertex from the model's own prediction for the clip (scale: its 99.5th percentile)."""
        self.difference = bool(on)
        if on:
            self.displacement = False
        self._rebuild()

    def _rebuild(self) -> None:
        self._shown = None
        if self._template is not None:
            self._build_scene(reset_camera=False)
            self._on_frame(self.session.frame)

    def points(self) -> np.ndarray:
        """A copy of the mesh points now shown (V, 3) metres (tests, benchmarks)."""
        if self.scene is None:
            return np.zeros((0, 3), np.float32)
        return np.array(self.scene.mesh.points, copy=True)

    def screenshot(self, path: str) -> None:
        """Save the 3D view (re-rendered first) as a PNG."""
        self.plotter.render()
        self.plotter.screenshot(str(path))

    def close_view(self) -> None:
        for unsub in self._unsubscribe:
            unsub()
        self._unsubscribe = []
        self._gate.cancel()
        try:
            self.plotter.close()
        except Exception:
            log.debug("closing the plotter failed", exc_info=True)


class _PointScene:
    """Fallback for checkpoints without triangles: the vertices as points, in one colour
    (the face scene's interface: :attr:`scalars_enabled` False, :meth:`set_scalars` ignored)."""

    scalars_enabled = False

    def __init__(self, plotter: BasePlotter, template: np.ndarray) -> None:
        self.plotter = plotter
        self.template = np.array(template, dtype=np.float32)
        self.mesh = pv.PolyData(self.template.copy())
        self.actor = plotter.add_mesh(self.mesh, color="#b07050", point_size=3,
                                      style="points", reset_camera=False)
        self.bounds = tuple(float(x) for x in self.mesh.bounds)

    def set_vertices(self, v: np.ndarray, update_scalars: bool = True) -> None:
        self.mesh.points[:] = v  # type: ignore[index]  # pyvista_ndarray takes slices
        self.mesh.Modified()

    def set_scalars(self, values: np.ndarray) -> None:
        """Points have no colour scale: nothing to do."""

    def set_camera(self, preset: str) -> None:
        ren = self.plotter.renderer
        w, h = ren.GetSize()
        pos, focal, up = camera_position(preset, self.bounds, aspect=(w / h) if h else 1.0)
        self.plotter.camera_position = [pos, focal, up]
        ren.ResetCameraClippingRange()
