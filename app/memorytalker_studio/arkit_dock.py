"""ARKit dock: the solved blendshape curves of the session's result, with the playhead.

For a mesh with the bundled head's ARKit basis the panel solves the 52 curves
(:class:`memorytalker.media.arkit.ArkitSolver`, its fast ADMM path: weights to ~1e-3; the
exports solve exactly), off the GUI thread (latest result wins), and
draws the ``TOP`` curves that move most over the clip, named, against the frame, with the
playhead; a click seeks. The title gives the fit error over the lip vertices. In live mode
only the stream's frames not solved before are solved, at most ``LIVE_MAX_NEW`` (the
newest) once a second (the solve shares the two cores with the stream); a tabbed-away dock does not solve.
For any other mesh the panel says that there is no ARKit basis.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget

from memorytalker.media.arkit import ARKIT_NAMES, ArkitFit, ArkitSolver, arkit_face_for
from memorytalker.studio.jobs import LatestJob
from memorytalker_studio.panels.base import Panel
from memorytalker_studio.plotkit import PLAYHEAD_PEN, click_to_seek, set_title, small_font

if TYPE_CHECKING:
    from memorytalker.studio.live import LiveMode
    from memorytalker.studio.session import Session

log = logging.getLogger(__name__)

TOP = 8
LIVE_INTERVAL_S = 1.0      # live: at most one solve a second,
LIVE_MAX_NEW = 60          # of at most this many new frames (2 s at 30 fps: no gaps)
LIVE_KEEP = 600            # solved live frames kept
COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf")


class ArkitPanel(Panel):
    """Top-moving ARKit curves of the current result (see the module docstring)."""

    def __init__(self, session: Session, parent: QWidget | None = None) -> None:
        super().__init__(session, parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        self.note = QLabel("", self)
        lay.addWidget(self.note)
        self.widget = pg.PlotWidget(self)
        self.plot = self.widget.getPlotItem()
        self.plot.setMenuEnabled(False)
        self.plot.hideButtons()
        self.plot.setMouseEnabled(x=False, y=False)
        self.plot.setLabel("bottom", "frame")
        self.plot.setLabel("left", "weight")
        self.plot.setYRange(0.0, 1.0, padding=0.02)
        self.plot.getAxis("bottom").setStyle(tickFont=small_font())
        self.plot.getAxis("left").setStyle(tickFont=small_font())
        self.legend = self.plot.addLegend(offset=(-4, 4), labelTextSize="8pt", colCount=2)
        self.curves = [self.plot.plot(pen=pg.mkPen(c, width=2), name=" ") for c in COLORS[:TOP]]
        self.playhead = pg.InfiniteLine(0.0, angle=90, pen=PLAYHEAD_PEN, movable=False)
        self.playhead.setZValue(10)
        self.plot.addItem(self.playhead)
        click_to_seek(self.plot, lambda x: session.seek(int(np.floor(max(0.0, x)))))
        lay.addWidget(self.widget, 1)
        self.fit = None            # ArkitFit of the result shown
        self.top: list[int] = []
        self._factory: Callable[[], ArkitSolver] | None = None
        self._factory_n: int | None = None
        self._built: tuple[Any, ArkitSolver] | None = None   # (factory, ArkitSolver), made in the first job
        self._job = LatestJob(session.runner, coalesce=True)
        self._shown_result = None
        self._pending = None
        self.shown = True          # the window tells it when its dock is tabbed away (set_shown)
        self._last_live = 0.0
        self.live: LiveMode | None = None   # the LiveMode while live: solve its new frames only
        self._live_cache: dict[int, tuple] = {}     # stream frame -> (weights, lip mean, lip max)
        self._clear()
        self.on("result", self._on_result)
        self.on("engine", lambda _e: self._clear())     # another model: nothing of the last one
        self.on_frame(self._on_frame, when_hidden=True)   # mostly a tab behind another
        if session.result is not None:
            self._on_result(session.result)

    def _clear(self, note: str = "") -> None:
        """No curves, no fit error: a new model, or a mesh without the ARKit basis."""
        self.fit = None
        self.top = []
        self._shown_result = None
        for c in self.curves:
            c.setData([], [])
        self.legend.setVisible(False)           # the last model's curve names
        set_title(self.plot, "ARKit curves", "the 52 blendshape weights solved from the vertices")
        self.note.setText(note)

    def _solver_for(self, n_vertices: int):
        """The solver for this mesh (built in the job, off the GUI thread), or None when the
        mesh has no ARKit basis."""
        face = arkit_face_for(n_vertices)
        if face is None:
            return None
        if self._factory_n != n_vertices:
            self._factory = lambda: ArkitSolver(face)
            self._factory_n = n_vertices
        return self._factory

    def set_shown(self, shown: bool) -> None:
        """The dock became visible (or was tabbed away): solve the current result now."""
        self.shown = bool(shown)
        r = self.session.result
        if self.shown and r is not None and r is not self._shown_result and r is not self._pending:
            self._on_result(r)

    def set_live(self, mode) -> None:
        """Live mode on (``mode``: the LiveMode whose windows the session shows) or off."""
        self.live = mode
        self._live_cache.clear()
        self._last_live = 0.0

    def _solver(self, factory):
        """The ArkitSolver of ``factory`` (built once, in a job thread)."""
        if not isinstance(self._built, tuple) or self._built[0] is not factory:
            self._built = (factory, factory())
        return self._built[1]

    def _on_result(self, result) -> None:
        if not self.shown:           # a tabbed-away dock does not solve (it shares 2 cores)
            return
        self._pending = result
        factory = self._solver_for(int(np.asarray(result.template).shape[0]))
        if factory is None:
            self._clear("this mesh has no ARKit basis (only the bundled head's topology has one)")
            return
        if self.live is not None:
            self._on_live_window(result, factory)
            return
        if self.fit is None:
            self.note.setText("solving the ARKit curves...")
        self._job.submit(lambda: self._solver(factory).fit(result.vertices, result.template,
                                                           float(result.fps), fast=True),
                         lambda fit: self._show(result, fit),
                         lambda err: self.note.setText(f"ARKit solve failed: {err}"), label="arkit")

    # -- live windows: only the frames not solved before, at most once a second -------------
    def _on_live_window(self, result, factory) -> None:
        assert self.live is not None   # live windows come only while live
        stream_index = np.arange(result.n_frames) + int(self.live.window_start)
        self._draw_live(result, stream_index)
        now = time.monotonic()
        if self._job.busy or now - self._last_live < LIVE_INTERVAL_S:
            return
        todo = [i for i, g in enumerate(stream_index) if int(g) not in self._live_cache][-LIVE_MAX_NEW:]
        if not todo:
            return
        self._last_live = now
        verts = np.asarray(result.vertices)[todo]
        tpl = np.asarray(result.template)

        def job():
            solver = self._solver(factory)
            w = solver.solve(verts - tpl[None], fast=True)
            err = np.linalg.norm(solver.blend(w, tpl) - verts, axis=-1)[:, solver.lip_indices] * 1000.0
            return [(int(stream_index[i]), w[k], float(err[k].mean()), float(err[k].max()))
                    for k, i in enumerate(todo)]

        def done(rows) -> None:
            for g, w, mean, mx in rows:
                self._live_cache[g] = (w, mean, mx)
            for g in sorted(self._live_cache)[:-LIVE_KEEP]:
                del self._live_cache[g]
            self._draw_live(result, stream_index)

        self._job.submit(job, done, lambda err: self.note.setText(f"ARKit solve failed: {err}"),
                         label="arkit live")

    def _draw_live(self, result, stream_index: np.ndarray) -> None:
        rows = [self._live_cache.get(int(g)) for g in stream_index]
        solved = [r for r in rows if r is not None]
        if not solved:
            self.note.setText("solving the ARKit curves...")
            return
        # frames not solved yet are gaps (NaN), so no line is drawn across them
        w = np.stack([np.full(len(ARKIT_NAMES), np.nan, np.float32) if r is None else r[0] for r in rows])
        lip = {"mean": float(np.mean([r[1] for r in solved])), "max": float(max(r[2] for r in solved))}
        self._show(result, ArkitFit(w, float(result.fps), 0.0, lip, lip))

    def _show(self, result, fit) -> None:
        """Draw ``fit``'s top-moving curves against the frames of ``result``."""
        self.fit = fit
        self._shown_result = result
        self.top = fit.top_moving(TOP)
        x = np.arange(fit.n_frames)
        for (_, label), curve, i in zip(self.legend.items, self.curves, self.top, strict=False):
            curve.setData(x, fit.weights[:, i], connect="finite")
            label.setText(ARKIT_NAMES[i])          # the legend rows stay; their names change
        self.legend.setVisible(True)
        self.plot.setXRange(0, max(1, fit.n_frames - 1), padding=0.01)
        e = fit.lip_error_mm
        set_title(self.plot, f"ARKit curves, lip fit error mean {e['mean']:.2f} / max "
                             f"{e['max']:.2f} mm", f"the {len(self.top)} of 52 that move most")
        self.note.setText("")
        self._on_frame(self.session.frame)

    def _on_frame(self, frame: int) -> None:
        self.playhead.setValue(float(frame))

    def detach(self) -> None:
        self._job.drop()
        super().detach()
