"""One render path for the GUI and for headless export (PyVista/VTK, imported lazily).

PyVista/VTK (about a second) and scipy.sparse are imported inside the functions that draw:
the studio's window and the exports that draw nothing (npz, ARKit, glTF) import this module.

* :func:`setup_scene` (background and lights) and :class:`FaceScene` (one animated face, its
  material and camera, the mouth centre of the "mouth" preset) are the one scene setup of the
  GUI view and the export: the GUI passes its ``memorytalker_studio.vtk_widget.RasterPlotter`` (a pyvista
  ``BasePlotter`` rendering off screen), export the off-screen plotter of :func:`make_offscreen_plotter`, so a frame
  looks the same in both (``tests/gui/test_render_parity.py`` compares their pixels). Frames are
  updated in place (``mesh.points[:] = verts`` and our own vertex normals): no actor is re-added.
  With smooth shading the face is lit per vertex (:func:`vertex_lighting`: VTK's own lighting
  terms, evaluated at the vertices before each render that needs it) and VTK only interpolates
  the colours: its per-pixel shader was ~30% of a frame's CPU in software GL. The image stays
  within ~1 grey level (mean over the face) of VTK's per-pixel lighting
  (``tests/test_render.py``); colour-mapped scalars blend between vertices instead of being
  looked up per pixel, so a sharp colour step in the map is a little softer.
* :data:`CAMERA_PRESETS` and :func:`camera_position` place the camera from the template's
  bounds (head Y up, looking along +Z, metres), so the view never jitters with the jaw.
* :func:`make_offscreen_plotter` picks EGL when there is no X display and refuses with an
  :class:`~memorytalker.errors.ExportError` (instead of a segfault) when no off-screen GL
  works: it first renders one tiny frame in a subprocess (:func:`ensure_offscreen_rendering`).
* :func:`render_frames` yields (H, W, 3) uint8 frames for one clip or 2-4 clips side by
  side (shared camera, shared frame clock), optionally with an internals strip per pane.
  It always renders the VTK window before reading pixels (``Plotter.render()`` is a no-op
  before ``show()`` and a screenshot alone does not re-render after the points change).
"""

from __future__ import annotations

import logging
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Generator, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from memorytalker.errors import ExportError
from memorytalker.media.face import mouth_center as lip_centroid
from memorytalker.model.vertex_track import vertex_frames
from memorytalker.utils import timeline

if TYPE_CHECKING:  # pragma: no cover
    import pyvista as pv

    from memorytalker.model.clip import MotionClip
    from memorytalker.model.inference import InferenceResult
    from memorytalker.utils.progress import Progress

log = logging.getLogger(__name__)

__all__ = [
    "CameraPreset", "CAMERA_PRESETS", "camera_position", "FaceScene", "vertex_normals",
    "vertex_lighting", "raise_observer_error", "make_offscreen_plotter", "ensure_offscreen_rendering",
    "offscreen_available",
    "check_topology", "render_frames", "InternalsStrip", "DEFAULT_COLOR", "DEFAULT_BACKGROUND",
    "grab_frame", "apply_lighting", "setup_scene", "LIGHTING_STYLES", "DEFAULT_LIGHTING",
    "PANE_COLORS", "ViewPose",
]

DEFAULT_COLOR = "#e0bfa8"      # skin-ish, lit by pyvista's light kit
DEFAULT_BACKGROUND = "#f4f4f4"
DISPLACEMENT_ARRAY = "displacement_mm"
LIT_ARRAY = "lit_rgb"          # per-vertex lit colours (FaceScene, smooth shading)
MAX_PANES = 4
PANE_COLORS = ("#3b6ea5", "#d62728", "#2ca02c", "#9467bd")
"""The colour of comparison pane 1..4: its frame in the studio, its band in the strip."""
ENDED_COLOR = "#b03030"        # the "ended" note of a pane past its last frame

# --------------------------------------------------------------------------------------------
# Camera presets
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraPreset:
    """A view direction and framing, turned into a camera by :func:`camera_position`.

    ``azimuth``: degrees about +Y from the front (0 = camera on +Z looking at the face,
    90 = camera on +X). ``elevation``: degrees above the horizontal. ``fill``: fraction of
    the view height the framed extent takes. ``extent``: framed extent as a fraction of the
    head's size. ``focus_y``: focal point height as a fraction of the bounds (0 = bottom).
    ``mouth``: focus on the mouth (``mouth_center`` if given, else a bounds estimate).
    """

    name: str
    title: str
    azimuth: float = 0.0
    elevation: float = 0.0
    fill: float = 0.85
    extent: float = 1.0
    focus_y: float = 0.5
    mouth: bool = False


CAMERA_PRESETS: dict[str, CameraPreset] = {
    "front": CameraPreset("front", "Front"),
    "three_quarter": CameraPreset("three_quarter", "Three-quarter", azimuth=35.0, elevation=8.0),
    "side": CameraPreset("side", "Side", azimuth=90.0),
    "mouth": CameraPreset("mouth", "Mouth close-up", elevation=3.0, fill=0.9, extent=0.5,
                          mouth=True),
}
_PRESET_ALIASES = {"mouth_closeup": "mouth", "mouth-close-up": "mouth", "closeup": "mouth",
                   "three-quarter": "three_quarter", "3/4": "three_quarter", "profile": "side"}


def _preset(preset: str | CameraPreset) -> CameraPreset:
    if isinstance(preset, CameraPreset):
        return preset
    key = _PRESET_ALIASES.get(str(preset), str(preset))
    try:
        return CAMERA_PRESETS[key]
    except KeyError:
        raise ExportError(f"unknown camera preset {preset!r}; choose one of "
                          f"{', '.join(CAMERA_PRESETS)}") from None


def camera_position(preset: str | CameraPreset, bounds: Sequence[float], *,
                    aspect: float = 1.0, view_angle: float = 30.0,
                    mouth_center: Sequence[float] | np.ndarray | None = None,
                    ) -> tuple[tuple[float, float, float], tuple[float, float, float],
                               tuple[float, float, float]]:
    """Camera ``(position, focal_point, view_up)`` in metres for a preset.

    ``bounds`` = (xmin, xmax, ymin, ymax, zmin, zmax) of the neutral template; ``aspect`` =
    pane width / height; ``view_angle`` = vertical field of view in degrees (VTK's 30).
    """
    p = _preset(preset)
    b = np.asarray(bounds, dtype=np.float64).reshape(3, 2)
    lo, hi = b[:, 0], b[:, 1]
    size = np.maximum(hi - lo, 1e-6)
    center = (lo + hi) / 2.0
    if p.mouth:
        if mouth_center is not None:
            focal = np.asarray(mouth_center, dtype=np.float64).reshape(3)
        else:  # mouth estimate: lower third of the head, on the front surface
            focal = np.array([center[0], lo[1] + 0.25 * size[1], hi[2] - 0.1 * size[2]])
    else:
        focal = np.array([center[0], lo[1] + p.focus_y * size[1], center[2]])
    az, el = np.radians(p.azimuth), np.radians(p.elevation)
    direction = np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
    # framed extent: height, or the visible width divided by the aspect if that is larger
    visible_w = abs(np.cos(az)) * size[0] + abs(np.sin(az)) * size[2]
    extent = p.extent * max(size[1], visible_w / max(aspect, 1e-6))
    dist = (extent / 2.0) / (p.fill * np.tan(np.radians(view_angle) / 2.0))
    if not p.mouth:  # the focal point is the head's centre: add the depth to its front
        dist += (abs(np.cos(az)) * size[2] + abs(np.sin(az)) * size[0]) / 2.0
    position = focal + dist * direction
    (px, py, pz), (fx, fy, fz) = position.tolist(), focal.tolist()
    return (px, py, pz), (fx, fy, fz), (0.0, 1.0, 0.0)


# --------------------------------------------------------------------------------------------
# Geometry helpers
# --------------------------------------------------------------------------------------------


def _incidence(triangles: np.ndarray, n_vertices: int):
    """Sparse (V, F) vertex-face incidence matrix (scipy CSR), for vertex normals."""
    from scipy import sparse  # lazy: see the module docstring

    f = triangles.shape[0]
    rows = triangles.reshape(-1)
    cols = np.repeat(np.arange(f), 3)
    data = np.ones(rows.shape[0], dtype=np.float32)
    return sparse.csr_matrix((data, (rows, cols)), shape=(n_vertices, f))


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray, incidence=None) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3) float32 of a triangle mesh (V, 3) / (F, 3).

    Per frame of every 3D view: the cross product is written out per component (``np.cross``
    costs ~3x as much on (F, 3) arrays), ~0.45 ms for the bundled head's 9,276 triangles."""
    v = np.asarray(vertices, dtype=np.float32)
    tri = np.asarray(triangles)
    p0 = v[tri[:, 0]]
    e1 = v[tri[:, 1]]
    e1 -= p0
    e2 = v[tri[:, 2]]
    e2 -= p0
    fn = np.empty_like(e1)
    fn[:, 0] = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
    fn[:, 1] = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
    fn[:, 2] = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    if incidence is None:
        incidence = _incidence(tri, v.shape[0])
    vn = np.asarray(incidence @ fn, dtype=np.float32)
    norm = np.sqrt(np.einsum("ij,ij->i", vn, vn))[:, None]
    vn /= np.maximum(norm, 1e-20)
    return vn


_observer_errors = threading.local()


def raise_observer_error() -> None:
    """Raise what one of this module's VTK observers raised during the last ``Render()`` of
    this thread. VTK does not pass an exception out of a Python observer: a
    ``KeyboardInterrupt`` there (Ctrl-C, or a SIGTERM as
    :class:`memorytalker.utils.signals.Terminated`) ends the process at once with status 1,
    before any cleanup, and other errors are printed and dropped. So the observers keep it and
    whoever called ``Render()`` raises it afterwards (:class:`_PixelReader`, the studio's
    ``RasterPlotter.render``)."""
    err = getattr(_observer_errors, "error", None)
    if err is not None:
        _observer_errors.error = None
        raise err


def vertex_lighting(vertices: np.ndarray, normals: np.ndarray, renderer: Any, prop: Any,
                    base_rgb: np.ndarray | None = None) -> np.ndarray:
    """Colours (V, 3) uint8 of a lit mesh, VTK's own lighting formula evaluated per vertex.

    The terms of VTK's OpenGL2 fragment shader for directional lights: ambient, diffuse
    ``max(0, n.-l)`` and specular ``pow(max(0, reflect(l, n).e), power)`` for every light that
    is on (headlight, camera or scene light; colour x intensity), with the property's
    ambient / diffuse / specular weights and colours, and two-sided lighting (a normal facing
    away from the eye is flipped) when the renderer has it. ``base_rgb`` (V, 3) in 0..1
    replaces the ambient and diffuse colours (colour-mapped scalars, as VTK does). With no
    light on, VTK's shader does not light at all (ambient + diffuse colour): so here too, and
    a colour-mapped face shows its colour bar's colours (``plotter.clear()`` removes the lights).

    Args:
        vertices: (V, 3) world coordinates (metres).
        normals: (V, 3) unit vertex normals, world coordinates.
        renderer: the ``vtkRenderer`` (its active camera and lights).
        prop: the material, a ``vtkProperty`` (ambient, diffuse, specular, their colours).
        base_rgb: optional (V, 3) float colours in 0..1.
    """
    m = renderer.GetActiveCamera().GetViewTransformMatrix()
    view = np.array([[m.GetElement(i, j) for j in range(4)] for i in range(4)], np.float32)
    rot = view[:3, :3]
    n = np.asarray(normals, np.float32) @ rot.T                     # view coordinates
    e = np.asarray(vertices, np.float32) @ -rot.T - view[:3, 3]    # towards the eye
    e /= np.maximum(np.sqrt(np.einsum("ij,ij->i", e, e)), 1e-12)[:, None]
    ne = np.einsum("ij,ij->i", n, e)
    sign = np.where(ne < 0, -1.0, 1.0).astype(np.float32) if renderer.GetTwoSidedLighting() \
        else np.ones_like(ne)
    ne *= sign                                  # the normal used: n * sign
    diffuse = np.zeros((n.shape[0], 3), np.float32)
    specular = np.zeros((n.shape[0], 3), np.float32)
    power = prop.GetSpecularPower()
    lights = renderer.GetLights()
    lights.InitTraversal()
    on = [lt for lt in (lights.GetNextItem() for _ in range(lights.GetNumberOfItems()))
          if lt.GetSwitch()]
    base_a = np.asarray(prop.GetAmbientColor(), np.float32) if base_rgb is None else base_rgb
    base_d = np.asarray(prop.GetDiffuseColor(), np.float32) if base_rgb is None else base_rgb
    if not on:    # VTK's "light complexity 0": the material's colours, unlit
        rgb = prop.GetAmbient() * base_a + prop.GetDiffuse() * base_d
        rgb = np.broadcast_to(rgb, (n.shape[0], 3))
        return (np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    headlight_only = len(on) == 1 and on[0].LightTypeIsHeadlight()
    for light in on:
        colour = np.asarray(light.GetDiffuseColor(), np.float32) * light.GetIntensity()
        d = np.asarray(light.GetFocalPoint(), np.float32) - np.asarray(light.GetPosition(), np.float32)
        if light.LightTypeIsHeadlight():
            d = np.array([0.0, 0.0, -1.0], np.float32)
        elif light.LightTypeIsSceneLight():
            d = rot @ d
        d = d / max(float(np.linalg.norm(d)), 1e-12)     # camera lights: already in view space
        nd = (n @ d) * sign
        df = np.maximum(0.0, -nd)
        diffuse += df[:, None] * colour
        # reflect(d, n) . e; VTK's shader for a lone headlight takes the eye along the light
        re = df if headlight_only else (e @ d) - 2.0 * nd * ne
        sf = np.where(df > 0, np.power(np.maximum(0.0, re), power), 0.0).astype(np.float32)
        specular += sf[:, None] * colour
    rgb = (prop.GetAmbient() * base_a + prop.GetDiffuse() * diffuse * base_d
           + prop.GetSpecular() * specular * np.asarray(prop.GetSpecularColor(), np.float32))
    return (np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def _check_mesh(i: int, result: MotionClip, triangles: Any) -> np.ndarray:
    """(F, 3) int64 faces of clip ``i`` (0-based), checked against its vertices."""
    verts = vertex_frames(result)
    if len(verts.shape) != 3 or verts.shape[2] != 3 or verts.shape[0] == 0:
        raise ExportError(f"clip {i + 1}: vertices must be (T, V, 3) with T >= 1, got "
                          f"{verts.shape}")
    if triangles is None:
        raise ExportError(f"clip {i + 1}: no mesh triangles to render its {verts.shape[1]} vertices with")
    tri = np.asarray(triangles)
    if tri.ndim != 2 or tri.shape[1] != 3 or tri.shape[0] == 0:
        raise ExportError(f"triangles must be an (F, 3) integer array, got shape {tri.shape}")
    if not np.issubdtype(tri.dtype, np.integer):
        raise ExportError(f"triangles must be integers, got {tri.dtype}")
    n_v = verts.shape[1]
    if tri.min() < 0 or tri.max() >= n_v:
        raise ExportError(f"clip {i + 1}: triangles index vertices 0..{int(tri.max())} but the mesh has "
                          f"{n_v} vertices")
    return tri.astype(np.int64, copy=False)


def check_topology(results: Sequence[MotionClip], triangles: np.ndarray | Sequence[np.ndarray | None],
                   ) -> np.ndarray | list[np.ndarray]:
    """Check the clips' meshes before anything is rendered; returns their (F, 3) int64 faces.

    ``triangles`` is one (F, 3) array shared by all clips (they must then have the same
    vertex count; returns that array), or a list with one array per clip: each clip on its own
    mesh, e.g. a model of another topology side by side (returns the list). Raises
    :class:`ExportError` naming the offending clip.
    """
    if len(results) == 0:
        raise ExportError("nothing to render: no inference results given")
    if isinstance(triangles, (list, tuple)):
        if len(triangles) != len(results):
            raise ExportError(f"got {len(triangles)} triangle arrays for {len(results)} clips")
        return [_check_mesh(i, r, t) for i, (r, t) in enumerate(zip(results, triangles, strict=True))]
    n_v = None
    for i, r in enumerate(results):
        shape = vertex_frames(r).shape
        if len(shape) == 3 and n_v is not None and shape[1] != n_v:
            raise ExportError(f"clip {i + 1} has {shape[1]} vertices but clip 1 has "
                              f"{n_v}: give one triangle array per clip for clips on different meshes")
        n_v = shape[1] if len(shape) == 3 else n_v
    return [_check_mesh(i, r, triangles) for i, r in enumerate(results)][0]


# --------------------------------------------------------------------------------------------
# FaceScene
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ViewPose:
    """A camera relative to a scene's preset framing, portable between meshes:
    ``direction`` (unit vector from the focal point to the camera), ``up`` (view up),
    ``zoom`` (distance / the preset's distance), ``pan`` (focal point offset from the
    preset's, in head sizes: the template's bounding-box diagonal)."""

    direction: tuple[float, float, float]
    up: tuple[float, float, float]
    zoom: float
    pan: tuple[float, float, float]



class FaceScene:
    """One face mesh in a plotter (pane ``subplot``), updated in place frame by frame.

    Parameters
    ----------
    plotter: a ``pyvista.Plotter`` (off-screen) or the studio's ``RasterPlotter``.
    template: (V, 3) float neutral vertices, metres; fixes the camera and displacement origin.
    triangles: (F, 3) int vertex indices.
    subplot: (row, col) pane of a multi-pane plotter, or None for the current one.
    shading: "smooth" (per-vertex normals recomputed each frame, the face lit per vertex:
        :func:`vertex_lighting`) or "flat" (VTK's own lighting).
    wireframe: draw triangle edges only.
    scalars: colour by per-vertex displacement magnitude |v - template| in millimetres with
        the fixed colour limits ``clim`` (mm) and colour map ``cmap`` (or by other per-vertex
        values through :meth:`set_scalars`); ``scalar_title`` names them in the colour bar
        (``scalar_bar_args``: more pyvista scalar-bar options, e.g. its position).
    label: text drawn in the pane's upper-left corner.
    mouth_center: (3,) focal point of the "mouth" camera preset; default the lip centroid of
        the template when the bundled face's lip set applies (:func:`memorytalker.media.face.
        mouth_center`), else an estimate from the bounds.
    """

    def __init__(self, plotter: pv.BasePlotter, template: np.ndarray, triangles: np.ndarray, *,
                 subplot: tuple[int, int] | None = None, shading: str = "smooth",
                 wireframe: bool = False, scalars: bool = False,
                 clim: tuple[float, float] = (0.0, 5.0), cmap: str = "viridis",
                 color: str = DEFAULT_COLOR, label: str | None = None, label_color: str = "black", font_size: int = 11,
                 mouth_center: Sequence[float] | None = None, camera: str = "front",
                 show_scalar_bar: bool = False, scalar_title: str = "displacement (mm)",
                 scalar_bar_args: Mapping[str, Any] | None = None) -> None:
        import pyvista as pv  # lazy: see the module docstring

        if shading not in ("smooth", "flat"):
            raise ExportError(f"shading must be 'smooth' or 'flat', got {shading!r}")
        self.plotter = plotter
        self.subplot = subplot
        self.template = np.array(template, dtype=np.float32, copy=True)
        if self.template.ndim != 2 or self.template.shape[1] != 3:
            raise ExportError(f"template must be (V, 3), got {self.template.shape}")
        self.triangles = np.asarray(triangles, dtype=np.int64)
        n_v = self.template.shape[0]
        if self.triangles.size and (self.triangles.min() < 0 or self.triangles.max() >= n_v):
            raise ExportError(f"triangles index beyond the template's {n_v} vertices")
        self.shading = shading
        self.scalars_enabled = bool(scalars)
        self.clim = (float(clim[0]), float(clim[1]))
        center: Sequence[float] | np.ndarray | None = mouth_center
        if center is None:
            center = lip_centroid(self.template)
        self.mouth_center = None if center is None else np.asarray(center, float)
        self._incidence = _incidence(self.triangles, n_v) if shading == "smooth" else None

        faces = np.empty((self.triangles.shape[0], 4), dtype=np.int64)
        faces[:, 0] = 3
        faces[:, 1:] = self.triangles
        mesh = pv.PolyData(self.template.copy(), faces.reshape(-1))
        if self._incidence is not None:
            mesh.point_data.set_array(vertex_normals(self.template, self.triangles,
                                                     self._incidence), "Normals")
            mesh.point_data.active_normals_name = "Normals"
        if self.scalars_enabled:
            mesh.point_data.set_array(np.zeros(n_v, dtype=np.float32),  # type: ignore[arg-type]  # pyvista: float64 only
                                  DISPLACEMENT_ARRAY)
        self.mesh = mesh
        self._select()
        kwargs: dict[str, Any] = dict(
            style="wireframe" if wireframe else "surface",
            smooth_shading=False,  # we provide the normals ourselves (pyvista would copy)
            reset_camera=False, ambient=0.15, diffuse=0.85, specular=0.15,
            specular_power=15.0, name=f"face-{id(self)}",
        )
        if self.scalars_enabled:
            kwargs.update(scalars=DISPLACEMENT_ARRAY, clim=self.clim, cmap=cmap,
                          show_scalar_bar=show_scalar_bar,
                          scalar_bar_args={"title": scalar_title, **(scalar_bar_args or {})})
        else:
            kwargs.update(color=color)
        self.actor = plotter.add_mesh(mesh, **kwargs)
        self.actor.prop.interpolation = "gouraud" if shading == "smooth" else "flat"
        self._lit_key: tuple | None = None
        self._version = 0                  # bumped by every change of points or scalars
        if self._incidence is not None:
            self._light_per_vertex()
        self.label_actor = None
        if label:
            self.label_actor = plotter.add_text(str(label), position="upper_left",
                                                font_size=font_size, color=label_color)
        self.bounds = tuple(float(x) for x in mesh.bounds)
        self.ended = False
        self._ended_actor: Any = None          # the "ended" text actor, made when first shown
        self.set_camera(camera)

    # -- lighting --------------------------------------------------------------------------
    def _light_per_vertex(self) -> None:
        """Smooth shading: light the mesh per vertex (:func:`vertex_lighting`, Gouraud) and let
        VTK interpolate the colours. VTK's OpenGL2 shader lights every pixel; in software GL that
        was ~30% of the render's CPU (``bench/gui.py``). The colours are recomputed before a
        render when the points, the scalars, the camera, the lights or the material changed;
        the scalar bar keeps the mapper's lookup table. ``self.material`` holds the face's
        material (the actor's own property then only passes the colours through)."""
        n_v = self.template.shape[0]
        self.mesh.point_data.set_array(np.zeros((n_v, 3), np.uint8), LIT_ARRAY)
        mapper = self.actor.GetMapper()
        mapper.SetScalarModeToUsePointFieldData()
        mapper.SelectColorArray(LIT_ARRAY)
        mapper.SetColorModeToDirectScalars()
        mapper.ScalarVisibilityOn()
        from vtkmodules.vtkRenderingCore import vtkProperty  # lazy: see the module docstring

        prop = self.actor.GetProperty()
        self.material = vtkProperty()              # the face's material, lit by us
        self.material.DeepCopy(prop)
        prop.LightingOff()                         # VTK then draws (ambient + diffuse) x colour:
        prop.SetAmbient(1.0)                       # the lit colours exactly
        prop.SetDiffuse(0.0)
        prop.SetSpecular(0.0)
        ren = self.renderer
        self._observer = ren.AddObserver("StartEvent", self._before_render)

    def _before_render(self, renderer, _event=None) -> None:
        """The renderer's StartEvent: nothing may escape into VTK (:func:`raise_observer_error`)."""
        try:
            self._relight(renderer)
        except BaseException as err:  # noqa: BLE001 - raised by the caller of Render()
            if getattr(_observer_errors, "error", None) is None:
                _observer_errors.error = err

    def _relight(self, renderer) -> None:
        if not renderer.HasViewProp(self.actor):        # the scene was replaced or removed
            renderer.RemoveObserver(self._observer)
            return
        mapper = self.actor.GetMapper()
        lut = mapper.GetLookupTable()
        if self.scalars_enabled:
            lut.SetRange(*mapper.GetScalarRange())       # as VTK maps the scalars itself
        m = renderer.GetActiveCamera().GetViewTransformMatrix()
        lights = renderer.GetLights()
        lights.InitTraversal()
        light_state = tuple(lights.GetNextItem().GetMTime() for _ in range(lights.GetNumberOfItems()))
        key = (self._version, tuple(m.GetElement(i, j) for i in range(3) for j in range(4)),
               light_state, self.actor.GetProperty().GetMTime(),
               lut.GetMTime() if self.scalars_enabled else 0, renderer.GetTwoSidedLighting())
        if key == self._lit_key:
            return
        base = None
        if self.scalars_enabled:
            from vtkmodules.util.numpy_support import vtk_to_numpy  # lazy: see the module docstring

            rgba = lut.MapScalars(self.mesh.GetPointData().GetArray(DISPLACEMENT_ARRAY), 1, -1)
            base = vtk_to_numpy(rgba)[:, :3].astype(np.float32) / 255.0
        lit = vertex_lighting(self.mesh.points, self.mesh.point_data["Normals"], renderer,
                              self.material, base)
        self.mesh.point_data[LIT_ARRAY][:] = lit  # type: ignore[index]  # pyvista_ndarray takes slices
        self.mesh.Modified()
        self._lit_key = key

    # -- helpers ---------------------------------------------------------------------------
    def _select(self) -> None:
        if self.subplot is not None:
            self.plotter.subplot(*self.subplot)

    @property
    def renderer(self):
        """The VTK renderer of this scene's pane."""
        if self.subplot is None:
            return self.plotter.renderer
        return self.plotter.renderers[self.plotter.renderers.loc_to_index(self.subplot)]

    # -- updates ---------------------------------------------------------------------------
    def set_vertices(self, vertices: np.ndarray, *, update_scalars: bool = True) -> None:
        """Move the mesh to ``vertices`` (V, 3) metres, in place (no actor is re-added).

        Recomputes vertex normals (smooth shading) and, with ``scalars``, the displacement
        magnitude in mm. Then render: the GUI's ``QtInteractor.render()``, or
        :func:`grab_frame` off screen (``Plotter.render()`` is a no-op before ``show()``).
        """
        v = np.asarray(vertices, dtype=np.float32)
        if v.shape != self.template.shape:
            raise ExportError(f"vertices {v.shape} do not match the scene's template "
                              f"{self.template.shape}")
        self.mesh.points[:] = v  # type: ignore[index]  # pyvista_ndarray takes slices
        if self._incidence is not None:
            self.mesh.point_data["Normals"][:] = vertex_normals(v, self.triangles,  # type: ignore[index]  # pyvista_ndarray takes slices
                                                                self._incidence)
        if self.scalars_enabled and update_scalars:
            disp = np.linalg.norm(v - self.template, axis=1) * 1000.0
            self.mesh.point_data[DISPLACEMENT_ARRAY][:] = disp  # type: ignore[index]  # pyvista_ndarray takes slices
        self._version += 1
        self.mesh.Modified()

    def set_scalars(self, values: np.ndarray) -> None:
        """Replace the per-vertex scalars (V,) (mm, shown with the fixed ``clim``)."""
        if not self.scalars_enabled:
            raise ExportError("this scene was built without scalars (scalars=True)")
        vals = np.asarray(values, dtype=np.float32).reshape(-1)
        if vals.shape[0] != self.template.shape[0]:
            raise ExportError(f"{vals.shape[0]} scalars for {self.template.shape[0]} vertices")
        self.mesh.point_data[DISPLACEMENT_ARRAY][:] = vals  # type: ignore[index]  # pyvista_ndarray takes slices
        self._version += 1
        self.mesh.Modified()

    def set_label(self, text: str) -> None:
        """Change the pane's label text."""
        if self.label_actor is not None:
            self.label_actor.SetText(2, str(text))  # 2 = upper left corner
        else:
            self._select()
            self.label_actor = self.plotter.add_text(str(text), position="upper_left",
                                                     font_size=11, color="black")

    def preset_pose(self, preset: str | CameraPreset):
        """``(position, focal_point, view_up)`` of a camera preset framed on this scene's
        own template (:func:`camera_position`, at the pane's aspect)."""
        ren = self.renderer
        w, h = ren.GetSize() if ren.GetSize()[1] > 0 else (1, 1)
        return camera_position(preset, self.bounds, aspect=(w / h) if h else 1.0,
                               view_angle=ren.GetActiveCamera().GetViewAngle(),
                               mouth_center=self.mouth_center)

    def _place_camera(self, pos, focal, up) -> None:
        ren = self.renderer
        cam = ren.GetActiveCamera()
        cam.SetFocalPoint(*focal)
        cam.SetPosition(*pos)
        cam.SetViewUp(*up)
        ren.ResetCameraClippingRange()
        ren.camera_set = True  # else pyvista resets the camera on the first render

    def set_camera(self, preset: str | CameraPreset = "front") -> None:
        """Place this pane's camera by preset (see :data:`CAMERA_PRESETS`), framed on this
        scene's own template."""
        self._place_camera(*self.preset_pose(preset))
        self.camera = _preset(preset).name

    def view_pose(self) -> ViewPose:
        """The camera relative to this scene's preset framing (:class:`ViewPose`): what
        another pane on another mesh takes to look from the same direction
        (:meth:`set_view_pose`)."""
        pos0, focal0, _up = (np.asarray(x, float) for x in self.preset_pose(self.camera))
        cam = self.renderer.GetActiveCamera()
        pos, focal = np.asarray(cam.GetPosition(), float), np.asarray(cam.GetFocalPoint(), float)
        dist = max(float(np.linalg.norm(pos - focal)), 1e-12)
        return ViewPose(tuple((pos - focal) / dist), tuple(cam.GetViewUp()),
                        dist / max(float(np.linalg.norm(pos0 - focal0)), 1e-12),
                        tuple((focal - focal0) / self._size()))

    def set_view_pose(self, pose: ViewPose) -> None:
        """Look from ``pose``'s direction (with its zoom and pan relative to the preset's
        framing) at this scene's own mesh: panes of different meshes linked by view."""
        pos0, focal0, _up = (np.asarray(x, float) for x in self.preset_pose(self.camera))
        focal = focal0 + np.asarray(pose.pan) * self._size()
        dist = float(np.linalg.norm(pos0 - focal0)) * float(pose.zoom)
        self._place_camera(tuple(focal + np.asarray(pose.direction) * dist), tuple(focal), pose.up)

    def _size(self) -> float:
        b = self.bounds
        return max(float(np.linalg.norm([b[1] - b[0], b[3] - b[2], b[5] - b[4]])), 1e-9)

    def set_ended(self, ended: bool) -> None:
        """Mark the pane as ended (the clock is past its last frame, which it holds): an
        "ended" note in its upper-right corner; the GUI pane and the export draw the same."""
        ended = bool(ended)
        if ended == self.ended:
            return
        self.ended = ended
        if self._ended_actor is None:
            self._select()
            self._ended_actor = self.plotter.add_text("ended", position="upper_right", font_size=12,
                                                      color=ENDED_COLOR, name=f"ended-{id(self)}")
        self._ended_actor.SetVisibility(ended)


# --------------------------------------------------------------------------------------------
# Off-screen plotter and its guard
# --------------------------------------------------------------------------------------------

_PROBE_CODE = r"""
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (registers the GL window classes)
from vtkmodules.vtkFiltersSources import vtkSphereSource
from vtkmodules.vtkRenderingCore import (vtkActor, vtkPolyDataMapper, vtkRenderer,
                                         vtkRenderWindow, vtkWindowToImageFilter)
src = vtkSphereSource()
mapper = vtkPolyDataMapper(); mapper.SetInputConnection(src.GetOutputPort())
actor = vtkActor(); actor.SetMapper(mapper)
ren = vtkRenderer(); ren.AddActor(actor)
win = vtkRenderWindow(); win.SetOffScreenRendering(1); win.SetSize(32, 24)
win.SetMultiSamples(0); win.AddRenderer(ren)
win.Render()
grab = vtkWindowToImageFilter(); grab.SetInput(win); grab.Update()
dims = grab.GetOutput().GetDimensions()
assert dims[0] == 32 and dims[1] == 24, dims
print("MT_RENDER_OK", win.GetClassName())
win.Finalize()
"""

GL_LOCK = threading.RLock()
"""Held around every VTK render, pixel read and window release of this process: the studio's
views (GUI thread) and an export's off-screen window (a worker thread) each have their own GL
context, but VTK's OpenGL layer shares state between windows (a render in each thread at once
crashed the studio in an export while it played)."""

_probe_lock = threading.Lock()
_probe_result: ExportError | bool | None = None  # True ok, an error, or None (not probed)

_HINT = ("install the GL libraries (Debian: apt-get install libegl1 libgl1-mesa-dri libgl1 "
         "libglx-mesa0) or run under an X server (xvfb-run)")


def _configure_gl_env() -> None:
    """Prefer EGL when there is no X display; must happen before the first render window."""
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


def ensure_offscreen_rendering(*, force: bool = False, timeout: float = 120.0) -> None:
    """Probe off-screen rendering once per process, in a subprocess; raise if it fails.

    A missing EGL/OSMesa/X makes VTK segfault rather than raise, so the first off-screen
    frame is rendered by ``python -c ...``; if that process dies, :class:`ExportError` says
    what to install. ``MEMORYTALKER_SKIP_RENDER_PROBE=1`` skips the probe.
    """
    global _probe_result
    _configure_gl_env()
    if os.environ.get("MEMORYTALKER_SKIP_RENDER_PROBE") == "1":
        return
    with _probe_lock:
        if _probe_result is None or force:
            _probe_result = _run_probe(timeout)
        result = _probe_result
    if isinstance(result, ExportError):
        raise result


def _run_probe(timeout: float) -> ExportError | bool:
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE_CODE], capture_output=True,
                              text=True, timeout=timeout, env=dict(os.environ))
    except subprocess.TimeoutExpired:
        return ExportError(f"offscreen rendering unavailable: a one-frame test render did "
                           f"not finish in {timeout:.0f} s; {_HINT}")
    except OSError as err:
        return ExportError(f"offscreen rendering unavailable: could not start the test "
                           f"render ({err})")
    if proc.returncode == 0 and "MT_RENDER_OK" in proc.stdout:
        log.debug("offscreen probe ok: %s", proc.stdout.strip())
        return True
    how = (f"killed by signal {-proc.returncode}" if proc.returncode < 0
           else f"exit status {proc.returncode}")
    clean = re.sub(r"\x1b\[[0-9;]*m", "", proc.stderr or "")
    tail = [ln.strip() for ln in clean.strip().splitlines()[-3:]]
    detail = (": " + " | ".join(tail)) if tail else ""
    window = os.environ.get("VTK_DEFAULT_OPENGL_WINDOW", "default")
    hint = _HINT + ("; OSMesa needs libosmesa6" if "OSMesa" in window else "")
    return ExportError(f"offscreen rendering unavailable (test render with {window} window "
                       f"{how}{detail}); {hint}")


def offscreen_available() -> bool:
    """True when off-screen rendering works here (runs the probe once)."""
    try:
        ensure_offscreen_rendering()
    except ExportError:
        return False
    return True


LIGHTING_STYLES = ("studio", "light_kit", "headlight")
DEFAULT_LIGHTING = "studio"


def setup_scene(plotter: pv.BasePlotter, *, lighting: str = DEFAULT_LIGHTING,
                background: str = DEFAULT_BACKGROUND) -> None:
    """Background and lights of every pane of ``plotter``: the one scene setup of the GUI's
    3D view and of the off-screen export."""
    plotter.set_background(background)
    apply_lighting(plotter, lighting)
    for ren in plotter.renderers:
        # no frustum culling: the face is always in view, and the culler recomputed the moving
        # mesh's bounds before every render (~5% of a pane's GUI-thread time)
        ren.GetCullers().RemoveAllItems()


def apply_lighting(plotter: pv.BasePlotter, style: str = DEFAULT_LIGHTING) -> None:
    """Light every pane of ``plotter`` (see :func:`setup_scene`).

    "studio": a headlight plus a key light from the upper left (2 lights; ~2x cheaper than
    "light_kit"'s 5 lights in software GL); "light_kit": pyvista's default; "headlight".
    """
    import pyvista as pv  # lazy: see the module docstring

    if style not in LIGHTING_STYLES:
        raise ExportError(f"lighting must be one of {', '.join(LIGHTING_STYLES)}, got {style!r}")
    plotter.remove_all_lights()
    if style == "light_kit":
        plotter.enable_lightkit()
        return
    for ren in plotter.renderers:
        ren.add_light(pv.Light(light_type="headlight",
                               intensity=0.75 if style == "studio" else 1.0))
        if style == "studio":
            key = pv.Light(light_type="camera light", intensity=0.45)
            key.position = (-1.0, 1.2, 1.0)  # camera coordinates: upper left, in front
            key.focal_point = (0.0, 0.0, 0.0)
            ren.add_light(key)


def make_offscreen_plotter(width: int, height: int, shape: tuple[int, int] = (1, 1), *,
                           background: str = DEFAULT_BACKGROUND, probe: bool = True,
                           lighting: str = DEFAULT_LIGHTING) -> pv.Plotter:
    """An off-screen ``pyvista.Plotter``; ``width`` x ``height`` pixels PER PANE.

    The window is ``(width * cols, height * rows)``; anti-aliasing is off (it costs ~3x in
    software GL); background and ``lighting`` as in :func:`setup_scene`. Raises
    :class:`ExportError` when off-screen rendering is unavailable.
    """
    if probe:
        ensure_offscreen_rendering()
    else:
        _configure_gl_env()
    import pyvista as pv  # lazy: see the module docstring

    rows, cols = int(shape[0]), int(shape[1])
    if rows < 1 or cols < 1 or rows * cols > MAX_PANES:
        raise ExportError(f"layout {rows}x{cols} not supported (1 to {MAX_PANES} panes)")
    theme = pv.themes.Theme()
    theme.multi_samples = 0
    theme.anti_aliasing = None
    theme.background = background
    plotter = pv.Plotter(off_screen=True, window_size=[int(width) * cols, int(height) * rows],
                         shape=(rows, cols), border=False, theme=theme, lighting="none")
    setup_scene(plotter, lighting=lighting, background=background)
    return plotter


class _PixelReader:
    """Render the window and read its RGB pixels; ~1 ms instead of ~8 ms for screenshot().

    Always renders first: ``Plotter.render()`` is a no-op until ``show()`` was called and
    ``screenshot()`` does not re-render after the points change, so we call the VTK render
    window's ``Render()`` ourselves.
    """

    def __init__(self, plotter: pv.Plotter) -> None:
        from vtkmodules.vtkCommonCore import vtkUnsignedCharArray  # lazy: see the module docstring

        self.plotter = plotter
        self._arr = vtkUnsignedCharArray()

    def __call__(self) -> np.ndarray:
        """(H, W, 3) uint8 view, top row first (valid until the next call)."""
        from vtkmodules.util.numpy_support import vtk_to_numpy  # lazy: see the module docstring

        rw = self.plotter.ren_win
        assert rw is not None   # a plotter that renders has its window
        with GL_LOCK:
            rw.Render()
            w, h = rw.GetSize()
            rw.GetPixelData(0, 0, w - 1, h - 1, 0, self._arr, 0)  # back buffer, like screenshot
        raise_observer_error()
        return vtk_to_numpy(self._arr).reshape(h, w, 3)[::-1]


def grab_frame(plotter: pv.Plotter) -> np.ndarray:
    """Render ``plotter`` now and return its pixels (H, W, 3) uint8 (a new array)."""
    return np.array(_PixelReader(plotter)(), copy=True)


# --------------------------------------------------------------------------------------------
# Internals strip
# --------------------------------------------------------------------------------------------

_VIRIDIS_ANCHORS = np.array([[68, 1, 84], [72, 40, 120], [62, 74, 137], [49, 104, 142],
                             [38, 130, 142], [31, 158, 137], [53, 183, 121], [109, 205, 89],
                             [180, 222, 44], [253, 231, 37]], dtype=np.float64)


def _lut(n: int = 256) -> np.ndarray:
    """(n, 3) uint8 viridis-like colour table (interpolated anchors; no matplotlib)."""
    x = np.linspace(0, len(_VIRIDIS_ANCHORS) - 1, n)
    out = np.stack([np.interp(x, np.arange(len(_VIRIDIS_ANCHORS)), _VIRIDIS_ANCHORS[:, c])
                    for c in range(3)], axis=1)
    return out.round().astype(np.uint8)


STRIP_LABEL_MIN = (200, 72)
"""(width, height) in pixels from which an internals strip has room for its labels."""


def _hex_rgb(color: str) -> tuple[int, int, int]:
    c = color.lstrip("#")
    return int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16)


def _strip_font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):  # Pillow without FreeType: the bitmap font
        return ImageFont.load_default()


class InternalsStrip:
    """A (S, W, 3) uint8 image per frame under a pane: key-address heatmap + style bars.

    Left ~72%: the key address (T, n) (slots bottom-to-top) in a window of
    ``window_s`` seconds centred on the current frame, with a red playhead. Right: bars of
    the style weights actually used (n,), with a dark tick at the predicted weight.
    Everything static is drawn once; a frame costs one fancy-index slice.

    ``labelled`` (when the strip is at least :data:`STRIP_LABEL_MIN`): a band in the pane's
    ``color`` on top, titles, slot names (``slot_labels``, as many as fit) on the left, the
    window's time axis (seconds from the current frame) and the current time under it.
    """

    def __init__(self, result: InferenceResult, width: int, height: int, *, window_s: float = 4.0,
                 background: tuple[int, int, int] = (250, 250, 250), labelled: bool = False,
                 slot_labels: Sequence[str] | None = None, color: str = PANE_COLORS[0]) -> None:
        self.width, self.height = int(width), int(height)
        ka = np.asarray(result.key_address, dtype=np.float32)
        if ka.ndim != 2 or ka.shape[0] == 0:
            raise ExportError(f"key_address must be (T, n), got {ka.shape}")
        t_len, n = ka.shape
        fps = float(result.fps)
        self.fps = fps
        self.half = max(1, int(round(window_s * fps / 2)))
        self.labelled = bool(labelled) and self.width >= STRIP_LABEL_MIN[0] \
            and self.height >= STRIP_LABEL_MIN[1]
        pad = 2  # pixel border
        # labelled: colour band + title row on top, slot names left, time axis below
        top, left, bottom = (19, 34, 12) if self.labelled else (0, 0, 0)
        self._top, self._left = top, left
        inner_h = max(1, self.height - 2 * pad - top - bottom)
        self.heat_w = max(8, int(self.width * 0.72) - 2 * pad - left)
        bars_x0 = pad + left + self.heat_w + 2 * pad
        bars_w = max(4, self.width - bars_x0 - pad)
        lut = _lut()
        scale = float(ka.max()) or 1.0
        idx = np.clip(ka / scale * 255.0, 0, 255).astype(np.uint8)        # (T, n)
        rows = np.minimum((np.arange(inner_h)[::-1] * n) // inner_h, n - 1)  # slot per row
        heat = lut[idx[:, rows]].transpose(1, 0, 2)                          # (inner_h, T, 3)
        padded = np.empty((inner_h, t_len + 2 * self.half, 3), dtype=np.uint8)
        padded[:] = np.asarray(background, dtype=np.uint8)
        padded[:, self.half:self.half + t_len] = heat
        self._heat = padded
        self._t_len = t_len
        win = 2 * self.half + 1
        self._cols = (np.arange(self.heat_w) * win) // self.heat_w         # (heat_w,)
        self._pad = pad
        self._inner_h = inner_h
        self._playhead = min(self.heat_w - 1, int(np.searchsorted(self._cols, self.half)))
        self._x0, self._y0 = pad + left, pad + top               # heat area origin

        base = np.empty((self.height, self.width, 3), dtype=np.uint8)
        base[:] = np.asarray(background, dtype=np.uint8)
        w_used = np.asarray(result.style_weights, dtype=np.float64)
        w_pred = result.predicted_style_weights
        top_w = max(1.0, float(np.max(w_used)) if w_used.size else 1.0)
        if w_pred is not None and np.size(w_pred):
            top_w = max(top_w, float(np.max(w_pred)))
        y_end = self._y0 + inner_h
        nb = max(1, w_used.size)
        x_edges = bars_x0 + (np.arange(nb + 1) * bars_w) // nb
        for i in range(w_used.size):
            x0, x1 = x_edges[i], max(x_edges[i] + 1, x_edges[i + 1] - (1 if nb < bars_w // 2 else 0))
            hgt = int(round(np.clip(w_used[i] / top_w, 0, 1) * inner_h))
            if hgt > 0:
                base[y_end - hgt:y_end, x0:x1] = (70, 110, 200)
            if w_pred is not None and i < np.size(w_pred):
                yp = y_end - int(round(np.clip(float(w_pred[i]) / top_w, 0, 1) * inner_h))
                yp = int(np.clip(yp, self._y0, y_end - 1))
                base[yp, x0:x1] = (30, 30, 30)
        base[y_end - 1, bars_x0:bars_x0 + bars_w] = (120, 120, 120)  # baseline
        if self.labelled:
            base = self._draw_labels(base, n, slot_labels, color, bars_x0, bars_w, top_w)
        self._base = base

    def _draw_labels(self, base: np.ndarray, n: int, slot_labels: Sequence[str] | None,
                     color: str, bars_x0: int, bars_w: int, top_w: float) -> np.ndarray:
        """The static labels: colour band, titles, slot names, time-axis ends."""
        img = Image.fromarray(base)
        d = ImageDraw.Draw(img)
        font = _strip_font(10)
        rgb = _hex_rgb(color)
        d.rectangle([0, 0, self.width - 1, 3], fill=rgb)
        d.text((self._x0, 5), "key address: slot read per frame", fill=(20, 20, 20), font=font)
        d.text((bars_x0, 5), f"style weight (0-{top_w:.1f})", fill=(20, 20, 20), font=font)
        names = list(slot_labels) if slot_labels is not None and len(slot_labels) == n \
            else [str(i) for i in range(n)]
        step = max(1, int(np.ceil(11.0 / max(1e-9, self._inner_h / n))))   # 11 px per label
        for k in range(0, n, step):
            yc = self._y0 + self._inner_h - (k + 0.5) * self._inner_h / n
            d.text((self._x0 - 3, yc), names[k][:6], fill=(40, 40, 40), font=font, anchor="rm")
        yb = self._y0 + self._inner_h + 1
        half_s = self.half / self.fps
        d.text((self._x0, yb), f"-{half_s:.0f} s", fill=(60, 60, 60), font=font, anchor="lt")
        d.text((self._x0 + self.heat_w - 1, yb), f"+{half_s:.0f} s", fill=(60, 60, 60),
               font=font, anchor="rt")
        d.text((bars_x0, yb), "bar: used  line: predicted", fill=(60, 60, 60), font=font)
        self._font = font
        return np.asarray(img).copy()

    def frame(self, t: int) -> np.ndarray:
        """The strip image (S, W, 3) uint8 at frame ``t`` (clamped to the clip)."""
        t = int(np.clip(t, 0, self._t_len - 1))
        img = self._base.copy()
        x0, y0 = self._x0, self._y0
        img[y0:y0 + self._inner_h, x0:x0 + self.heat_w] = self._heat[:, t + self._cols]
        img[y0:y0 + self._inner_h, x0 + self._playhead] = (220, 40, 40)
        if self.labelled:   # the current time under the playhead
            y = y0 + self._inner_h + 1
            band = Image.fromarray(img[y:, x0:x0 + self.heat_w])
            ImageDraw.Draw(band).text((self._playhead, 0), f"{t / self.fps:.2f} s",
                                      fill=(200, 30, 30), font=self._font, anchor="mt")
            img[y:, x0:x0 + self.heat_w] = np.asarray(band)
        return img


# --------------------------------------------------------------------------------------------
# Frame iterator
# --------------------------------------------------------------------------------------------


def _even(x: int) -> int:
    x = int(x)
    return x if x % 2 == 0 else x + 1


def render_frames(results: Sequence[MotionClip], triangles: np.ndarray | Sequence[np.ndarray],
                  width: int = 720, height: int = 640, camera: str = "front",
                  labels: Sequence[str] | None = None, *, shading: str = "smooth",
                  wireframe: bool = False, scalars: bool = False,
                  clim: tuple[float, float] = (0.0, 5.0), color: str = DEFAULT_COLOR,
                  background: str = DEFAULT_BACKGROUND, internals_strip: bool = False,
                  strip_height: int | None = None, strip_labels: bool = True,
                  slot_labels: Sequence[str] | None = None,
                  pane_colors: Sequence[str] = PANE_COLORS,
                  mouth_center: Sequence[float] | None = None,
                  lighting: str = DEFAULT_LIGHTING, progress: Progress | None = None,
                  timings: dict[str, float] | None = None) -> Generator[np.ndarray, None, None]:
    """Yield frames (H, W, 3) uint8 of one clip, or 2-4 clips side by side.

    ``results``: InferenceResult-like objects (``vertices`` (T, V, 3) m, ``template``,
    ``fps``; ``key_address`` and ``style_weights`` for the strip). ``triangles``: one (F, 3)
    array for all, or one per clip (each on its own mesh). ``width`` x ``height`` is
    one pane; frames are ``(height + strip, width * len(results))``. Each pane is framed by
    the camera preset on its own template (panes of one template look identical) and all
    share the frame clock of :mod:`memorytalker.utils.timeline`: the iterator renders
    the longest clip's frames and a shorter clip holds its last frame, marked "ended"
    (:meth:`FaceScene.set_ended`, as the studio's comparison pane shows it); ``progress.check()`` is called before each
    (it may raise
    :class:`~memorytalker.utils.progress.Cancelled`). ``timings`` (optional dict) accumulates
    seconds under "setup" (plotter and scenes, incl. pyvista's first import), "render" (VTK
    render + pixel read; the first frame compiles the shaders) and "strip".
    ``strip_labels``: label the strip (titles, ``slot_labels``, time axis, a band in the
    pane's colour from ``pane_colors``) when it has room (see :class:`InternalsStrip`).
    """
    results = list(results)
    if len(results) > MAX_PANES:
        raise ExportError(f"at most {MAX_PANES} clips side by side, got {len(results)}")
    tri = check_topology(results, triangles)
    tris = tri if isinstance(tri, list) else [tri] * len(results)
    if labels is not None and len(labels) not in (0, len(results)):
        raise ExportError(f"{len(labels)} labels for {len(results)} clips")
    width, height = int(width), int(height)
    if width < 16 or height < 16:
        raise ExportError(f"frame size {width}x{height} too small (16x16 at least)")
    _preset(camera)  # validate before opening a window
    k = len(results)
    verts = [vertex_frames(r) for r in results]      # frame by frame: never the whole clip
    n_frames = timeline.common_length(v.shape[0] for v in verts)
    strips: list[InternalsStrip | None] | None = None
    s_h = 0
    if internals_strip:
        s_h = _even(strip_height if strip_height else max(48, height // 5))
        # a ground truth has no internals (no key address): its strip stays empty
        strips = [InternalsStrip(cast("InferenceResult", r), width, s_h, labelled=strip_labels,
                                 slot_labels=slot_labels, color=pane_colors[i % len(pane_colors)])
                  if getattr(r, "key_address", None) is not None else None
                  for i, r in enumerate(results)]
    t_acc = timings if timings is not None else {}
    t_acc.setdefault("render", 0.0)
    t_acc.setdefault("strip", 0.0)
    t_acc.setdefault("setup", 0.0)
    t_setup = time.perf_counter()

    if lighting not in LIGHTING_STYLES:
        raise ExportError(f"lighting must be one of {', '.join(LIGHTING_STYLES)}, got "
                          f"{lighting!r}")
    plotter = make_offscreen_plotter(width, height, shape=(1, k), background=background,
                                     lighting=lighting)
    try:
        scenes = []
        for i, r in enumerate(results):
            template = r.template  # camera + displacement origin
            if template is None or np.shape(template) != tuple(verts[i].shape[1:]):
                template = verts[i][0]
            scenes.append(FaceScene(plotter, template, tris[i], subplot=(0, i), shading=shading,
                                    wireframe=wireframe, scalars=scalars, clim=clim,
                                    color=color, label=(labels[i] if labels else None),
                                    mouth_center=mouth_center, camera=camera))
        grab = _PixelReader(plotter)
        t_acc["setup"] += time.perf_counter() - t_setup
        for t in range(n_frames):
            if progress is not None:
                progress.check()
            t0 = time.perf_counter()
            for i, sc in enumerate(scenes):
                n_i = verts[i].shape[0]
                sc.set_vertices(np.asarray(verts[i][timeline.held_frame(t, n_i)], dtype=np.float32))
                if k > 1:
                    sc.set_ended(t > n_i - 1)
            img = grab()
            out = np.empty((img.shape[0] + s_h, img.shape[1], 3), dtype=np.uint8)
            out[:img.shape[0]] = img
            t1 = time.perf_counter()
            t_acc["render"] += t1 - t0
            if strips is not None:
                for i, st in enumerate(strips):
                    out[img.shape[0]:, i * width:(i + 1) * width] = st.frame(t) if st is not None else 250
                t_acc["strip"] += time.perf_counter() - t1
            yield out
            if progress is not None:
                progress.advance(1)
    finally:
        with GL_LOCK:
            plotter.close()
