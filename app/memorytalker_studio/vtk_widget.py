"""A pyvista plotter in a plain Qt widget: VTK renders off screen in its own GL context, the
widget paints the frame with Qt's raster engine.

Why not pyvistaqt's ``QtInteractor``: it is a ``QOpenGLWidget``, so VTK renders into an FBO,
Qt copies it into its own texture and then composites the WHOLE top-level window with OpenGL;
in software GL (Mesa llvmpipe, this project's CI and servers) that cost as much as the render
itself. A native-window VTK view (``vtkmodules.qt.QVTKRenderWindowInteractor`` on ``QWidget``)
drops the compositing but VTK then blits its render framebuffer to a display framebuffer and
that to the X window's back buffer before the swap: ~5 ms CPU per 1018x558 frame in llvmpipe
(measured, ``bench/gui.py``). Here VTK renders to its off-screen framebuffer (exactly as the
headless export does), the pixels are read once (``GetRGBACharPixelData``, ~1 ms) and painted
by the widget; Qt flushes them with the rest of the window (raster backing store, MIT-SHM).

Render early, read late: the window does not swap buffers (an off-screen window has nothing to
show; VTK's swap ends with ``glFinish``, which made every ``Render()`` wait for the rasteriser).
After a render the GL commands are flushed, so llvmpipe's threads rasterise the frame while the
GUI thread goes on (the time panels' updates, Qt's scene processing, the other comparison panes'
renders); the pixels are read when the widget paints (or :attr:`frame_image` is asked for), by
which time the frame is mostly done. The image is the same as with a swap (the readback is of
the same back buffer); only the waiting moves.

:class:`RasterPlotter` keeps the pyvista ``Plotter`` API (``add_mesh``, ``renderer``,
``camera_position``, ``screenshot``, ``iren``, ...), so the one scene setup of
:mod:`memorytalker.media.render` (``setup_scene``, ``FaceScene``) drives it as it drives the
export. ``render()`` renders synchronously on the GUI thread and schedules a repaint; renders
that VTK starts itself (mouse interaction) are shown the same way. Mouse and wheel events go
to VTK's trackball camera (orbit: left button; pan: middle or Shift+left; zoom: right button
or the wheel); VTK's own keys (``q``, ``e``, ``w``, ...) are not installed, so the studio's
shortcuts stay the only keys. File drops are not accepted here: they reach the main window.
``QWidget.grab()`` of a window includes the view (it is an ordinary painted widget).
"""

from __future__ import annotations

import ctypes
import functools
import inspect
import logging
from collections.abc import Callable
from typing import Any, ParamSpec, TypeVar

import numpy as np
import pyvista
from PySide6.QtCore import QSize, Qt, QTimer
from PySide6.QtGui import QCloseEvent, QColor, QImage, QMouseEvent, QPainter, QPaintEvent, QResizeEvent, QWheelEvent
from PySide6.QtWidgets import QSizePolicy, QWidget
from pyvista.plotting import BasePlotter
from pyvista.plotting.render_window_interactor import RenderWindowInteractor
from pyvista.plotting.utilities.regression import run_image_filter
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonCore import vtkCommand, vtkUnsignedCharArray
from vtkmodules.vtkRenderingCore import vtkRenderWindow, vtkWindowToImageFilter
from vtkmodules.vtkRenderingUI import vtkGenericRenderWindowInteractor

from memorytalker.media.render import GL_LOCK, raise_observer_error

log = logging.getLogger(__name__)

__all__ = ["RasterPlotter"]


_P = ParamSpec("_P")
_R = TypeVar("_R")


def _gl_locked(method: Callable[_P, _R]) -> Callable[_P, _R]:
    """Run ``method`` holding :data:`memorytalker.media.render.GL_LOCK` (an export renders in
    a worker thread meanwhile)."""
    @functools.wraps(method)
    def locked(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        with GL_LOCK:
            return method(*args, **kwargs)
    return locked


class _EndOfQtInit:
    """Where PySide's cooperative ``__init__`` chain stops: ``QWidget.__init__`` goes on to
    the next class of the MRO with no arguments, which would be ``BasePlotter.__init__``;
    this no-op comes first (:class:`RasterPlotter` then runs ``BasePlotter.__init__`` itself,
    with its options)."""

    def __init__(self, *_args: object, **_kwargs: object) -> None:
        pass


@functools.cache
def _gl_flush() -> Callable[[], None]:
    """``glFlush`` of the calling thread's current GL context (GLVND's libOpenGL, else
    libGL), or a no-op when neither library loads (the readback then does all the waiting)."""
    for name in ("libOpenGL.so.0", "libGL.so.1"):
        try:
            return ctypes.CDLL(name).glFlush
        except (OSError, AttributeError):
            continue
    return lambda: None


@functools.cache
def _egl_available() -> bool:
    try:
        ctypes.CDLL("libEGL.so.1")
    except OSError:
        return False
    return True


def _offscreen_window() -> vtkRenderWindow:
    """A new off-screen VTK render window: EGL (no X connection of its own, so nothing is
    left open on the X server and llvmpipe renders without X round trips), else the
    platform's default window (GLX under X) rendering off screen."""
    rw: vtkRenderWindow
    if _egl_available():
        from vtkmodules.vtkRenderingOpenGL2 import vtkEGLRenderWindow  # here: not in every VTK build

        rw = vtkEGLRenderWindow()
    else:
        rw = vtkRenderWindow()
    rw.SetOffScreenRendering(1)
    rw.SetSwapBuffers(0)      # no swap, no glFinish: the readback waits (module docstring)
    return rw


_BUTTONS: dict[Qt.MouseButton, tuple[str, str]] = {
    Qt.MouseButton.LeftButton: ("LeftButtonPressEvent", "LeftButtonReleaseEvent"),
    Qt.MouseButton.RightButton: ("RightButtonPressEvent", "RightButtonReleaseEvent"),
    Qt.MouseButton.MiddleButton: ("MiddleButtonPressEvent", "MiddleButtonReleaseEvent")}


# QWidget.update (schedule a paint) and BasePlotter.update (pyvista's interactive update loop)
# clash; QWidget's comes first in the MRO and is the one this widget means.
class RasterPlotter(QWidget, _EndOfQtInit, BasePlotter):  # type: ignore[misc]
    """A pyvista ``BasePlotter`` drawn by a plain (raster-painted) Qt widget.

    Args:
        parent: the Qt parent widget.
        multi_samples: MSAA samples (0: off; anti-aliasing costs ~3x in software GL).
        **kwargs: ``pyvista.BasePlotter`` options (``lighting``, ``shape``, ...).
    Attributes:
        interactor: the widget itself (for layouts; pyvistaqt's name).
        iren: pyvista's ``RenderWindowInteractor`` (observers: ``InteractionEvent``, ...).
        frame_image: the last rendered frame, (H, W, 4) uint8 RGBA, top row first (read
            from the render window when first asked for after a render).
    """

    def __init__(self, parent: QWidget | None = None, *, multi_samples: int = 0,
                 **kwargs: Any) -> None:
        self._closed = True            # until BasePlotter.__init__ has run
        QWidget.__init__(self, parent)
        BasePlotter.__init__(self, **kwargs)
        self.interactor = self
        rw = _offscreen_window()
        rw.SetMultiSamples(int(multi_samples))
        rw.SetSize(max(1, self.width()), max(1, self.height()))
        render_window = inspect.getattr_static(BasePlotter, "render_window")   # the property
        if render_window.fset is not None:                    # pyvista >= 0.50
            render_window.fset(self, rw)
        else:
            self.ren_win = rw
        for renderer in self.renderers:
            rw.AddRenderer(renderer)
        self.background_color = pyvista.global_theme.background
        self._iren = vtkGenericRenderWindowInteractor()
        self._iren.SetRenderWindow(rw)
        self.iren = RenderWindowInteractor(self, interactor=self._iren)
        self.iren.interactor.RemoveObservers("MouseMoveEvent")   # pyvista's hover observer
        self.iren.initialize()
        self.enable_trackball_style()
        self._timer = QTimer(self)
        self._timer.timeout.connect(self._iren.TimerEvent)
        self._iren.AddObserver(vtkCommand.CreateTimerEvent, lambda *_a: self._timer.start(10))
        self._iren.AddObserver(vtkCommand.DestroyTimerEvent, lambda *_a: self._timer.stop())
        self._pixels = vtkUnsignedCharArray()
        self._frame_image: np.ndarray | None = None
        self._unread = False           # a render whose pixels are not read yet
        self._qimage: QImage | None = None
        rw.AddObserver(vtkCommand.EndEvent, self._on_rendered)     # every render: ours and VTK's
        self.setAttribute(Qt.WidgetAttribute.WA_OpaquePaintEvent)
        self.setMouseTracking(False)
        self.setFocusPolicy(Qt.FocusPolicy.WheelFocus)
        self.setSizePolicy(QSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding))
        self.setAcceptDrops(False)     # file drops go to the main window
        self._first_time = False       # BasePlotter: render() may draw now

    # -- rendering -------------------------------------------------------------------------
    # pyvista's render(), not QWidget.render(target): the plotter API is what this class keeps
    @_gl_locked
    def render(self) -> None:  # type: ignore[override]
        """Render now (GUI thread) and repaint the widget with the new frame."""
        if self._closed:
            return
        BasePlotter.render(self)
        raise_observer_error()      # what a scene's observer raised inside the render

    def _on_rendered(self, *_args: object) -> None:
        """After any render of the VTK window (ours and VTK's): start rasterising it now and
        schedule a paint, which reads the pixels."""
        if self.render_window is None or self._closed:
            return
        _gl_flush()()
        self._unread = True
        self.update()

    @property
    def frame_image(self) -> np.ndarray | None:
        """The last rendered frame (H, W, 4) uint8 RGBA, top row first, or None before any."""
        self._read_pixels()
        return self._frame_image

    @_gl_locked
    def _read_pixels(self) -> None:
        """Read the last render's pixels into :attr:`frame_image` (once per render; waits for
        the rasteriser to finish it)."""
        rw = self.render_window
        if not self._unread or rw is None or self._closed:
            return
        self._unread = False
        w, h = rw.GetSize()
        if w < 1 or h < 1:
            return
        rw.MakeCurrent()               # another view may have rendered since
        rw.GetRGBACharPixelData(0, 0, w - 1, h - 1, 0, self._pixels, 0)   # back buffer
        rgba = vtk_to_numpy(self._pixels).reshape(h, w, 4)[::-1]     # top row first
        if self._frame_image is None or self._frame_image.shape != rgba.shape:
            self._frame_image = np.empty_like(rgba)      # one buffer per size, not per frame
            self._qimage = QImage(self._frame_image.data, w, h, 4 * w,
                                  QImage.Format.Format_RGBX8888)       # alpha ignored
            self._qimage.setDevicePixelRatio(self.devicePixelRatioF())
        np.copyto(self._frame_image, rgba)

    # pyvista annotates BasePlotter.image as a pyvista_ndarray; its own read returns the plain
    # ndarray of run_image_filter (np.ascontiguousarray), as this one does.
    @property
    def image(self) -> np.ndarray:  # type: ignore[override]
        """The window's image as pyvista's ``image`` / ``screenshot`` give it, read from the
        back buffer: this window does not swap, so pyvista's front-buffer read would be stale."""
        rw = self.render_window
        if rw is None:
            return super().image
        self._check_rendered()
        self._check_has_ren_win()
        f = vtkWindowToImageFilter()
        f.SetInput(rw)
        f.SetScale(self.image_scale)
        f.FixBoundaryOn()
        f.ShouldRerenderOff()
        f.ReadFrontBufferOff()
        if self.image_transparent_background:
            f.SetInputBufferTypeToRGBA()
        else:
            f.SetInputBufferTypeToRGB()
        with GL_LOCK:
            return run_image_filter(f)

    @_gl_locked
    def paintEvent(self, ev: QPaintEvent) -> None:  # noqa: N802
        rw = self.render_window
        if not self._closed and rw is not None and (
                self.frame_image is None or self.frame_image.shape[1::-1] != tuple(rw.GetSize())):
            BasePlotter.render(self)      # first paint, or a resize since the last frame
        self._read_pixels()
        painter = QPainter(self)
        if self._qimage is not None:
            painter.drawImage(0, 0, self._qimage)
        else:
            painter.fillRect(self.rect(), QColor(*[int(255 * c) for c in self.background_color]))
        painter.end()

    @_gl_locked
    def resizeEvent(self, ev: QResizeEvent) -> None:  # noqa: N802
        super().resizeEvent(ev)
        rw = self.render_window
        if self._closed or rw is None:
            return
        dpr = self.devicePixelRatioF()
        w, h = max(1, round(self.width() * dpr)), max(1, round(self.height() * dpr))
        if (w, h) != tuple(rw.GetSize()):
            self._unread = False          # that render's pixels went with the old size
        rw.SetSize(w, h)
        self._iren.SetSize(w, h)
        self._iren.ConfigureEvent()
        self.update()                     # paintEvent renders at the new size

    def sizeHint(self) -> QSize:  # noqa: N802 - the QWidget name
        return QSize(400, 400)

    def _check_has_ren_win(self) -> None:
        rw = self.render_window
        if rw is not None:
            rw.MakeCurrent()
        BasePlotter._check_has_ren_win(self)

    # -- mouse -> VTK's trackball camera ------------------------------------------------------
    def _event_info(self, ev: QMouseEvent | QWheelEvent, repeat: int = 0) -> None:
        dpr = self.devicePixelRatioF()
        pos = ev.position()
        mods = ev.modifiers()
        # keysym None: VTK's wrapping passes NULL for a char* (no key); the stub says str only
        self._iren.SetEventInformation(  # type: ignore[call-overload]
            int(round(pos.x() * dpr)), int(round((self.height() - pos.y() - 1) * dpr)),
            int(bool(mods & Qt.KeyboardModifier.ControlModifier)),
            int(bool(mods & Qt.KeyboardModifier.ShiftModifier)), "\0", repeat, None)

    @_gl_locked
    def mousePressEvent(self, ev: QMouseEvent) -> None:  # noqa: N802
        names = _BUTTONS.get(ev.button())
        if names is None or self._closed:
            return
        self._event_info(ev, repeat=int(ev.type() == ev.Type.MouseButtonDblClick))
        getattr(self._iren, names[0])()
        ev.accept()

    @_gl_locked
    def mouseReleaseEvent(self, ev: QMouseEvent) -> None:  # noqa: N802
        names = _BUTTONS.get(ev.button())
        if names is None or self._closed:
            return
        self._event_info(ev)
        getattr(self._iren, names[1])()
        ev.accept()

    @_gl_locked
    def mouseMoveEvent(self, ev: QMouseEvent) -> None:  # noqa: N802
        if self._closed:
            return
        self._event_info(ev)
        self._iren.MouseMoveEvent()
        ev.accept()

    @_gl_locked
    def wheelEvent(self, ev: QWheelEvent) -> None:  # noqa: N802
        if self._closed:
            return
        self._event_info(ev)
        delta = ev.angleDelta().y()
        if delta > 0:
            self._iren.MouseWheelForwardEvent()
        elif delta < 0:
            self._iren.MouseWheelBackwardEvent()
        ev.accept()

    # -- shutdown ----------------------------------------------------------------------------
    def closeEvent(self, ev: QCloseEvent) -> None:  # noqa: N802
        self.close()
        ev.accept()

    # pyvista's close() (-> None), not QWidget.close() (-> bool): closeEvent calls it
    @_gl_locked
    def close(self) -> None:  # type: ignore[override]
        """Release the VTK window and its GL context (idempotent)."""
        if getattr(self, "_closed", True):
            return
        self._timer.stop()
        BasePlotter.close(self)
