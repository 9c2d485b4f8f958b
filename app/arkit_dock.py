"""ARKit dock: the solved blendshape curves of the session's result, with the playhead.

For a mesh with the bundled head's ARKit basis the panel solves the 52 curves
(:class:`memorytalker.media.arkit.ArkitSolver`, off the GUI thread, latest result wins) and
draws the ``TOP`` curves that move most over the clip, named, against the frame, with the
playhead; a click seeks. The title gives the fit error over the lip vertices. A live stream's
window is solved at most every ``LIVE_INTERVAL_S`` (the solve shares the two cores with the
stream); for any other mesh the panel says that there is no ARKit basis.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget

from app.panels import PLAYHEAD_PEN, _click_to_seek, _Panel, _small_font
from memorytalker.studio.jobs import LatestJob

log = logging.getLogger(__name__)

TOP = 8
LIVE_INTERVAL_S = 1.0
COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf")


class ArkitPanel(_Panel):
    """Top-moving ARKit curves of the current result (see the module docstring)."""

    def __init__(self, session: Any, parent: QWidget | None = None) -> None:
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
        self.plot.getAxis("bottom").setStyle(tickFont=_small_font())
        self.plot.getAxis("left").setStyle(tickFont=_small_font())
        self.legend = self.plot.addLegend(offset=(-4, 4), labelTextSize="8pt", colCount=2)
        self.curves = [self.plot.plot(pen=pg.mkPen(c, width=2), name=" ") for c in COLORS[:TOP]]
        self.playhead = pg.InfiniteLine(0.0, angle=90, pen=PLAYHEAD_PEN, movable=False)
        self.playhead.setZValue(10)
        self.plot.addItem(self.playhead)
        _click_to_seek(self.plot, lambda x: session.seek(int(np.floor(max(0.0, x)))))
        lay.addWidget(self.widget, 1)
        self.fit = None            # ArkitFit of the result shown
        self.top: list[int] = []
        self._solver = None
        self._solver_n: int | None = None
        self._built = None          # (factory, ArkitSolver), made in the first job
        self._job = LatestJob(session.runner, coalesce=True)
        self._shown_result = None
        self._pending = None
        self._last_live = 0.0
        self.live = False          # set by live mode: solve its windows at most once a second
        self.on("result", self._on_result)
        self.on("frame", self._on_frame)
        if session.result is not None:
            self._on_result(session.result)

    def _solver_for(self, n_vertices: int):
        """The solver for this mesh (built in the job: scipy loads there), or None when the
        mesh has no ARKit basis."""
        from memorytalker.media.arkit import ArkitSolver, arkit_face_for

        face = arkit_face_for(n_vertices)
        if face is None:
            return None
        if self._solver_n != n_vertices:
            self._solver = lambda: ArkitSolver(face)
            self._solver_n = n_vertices
        return self._solver

    def showEvent(self, ev) -> None:  # noqa: N802
        super().showEvent(ev)
        r = self.session.result
        if r is not None and r is not self._shown_result and r is not self._pending:
            self._on_result(r)       # solved when it was hidden? no: it waited for this

    def _on_result(self, result) -> None:
        if not self.isVisible():     # a tabbed-away dock does not solve (it shares 2 cores)
            return
        self._pending = result
        solver = self._solver_for(int(np.asarray(result.template).shape[0]))
        if solver is None:
            self.fit = None
            self.note.setText("this mesh has no ARKit basis (only the bundled head's topology has one)")
            for c in self.curves:
                c.setData([], [])
            return
        now = time.monotonic()
        if self.live and (self._job.busy or now - self._last_live < LIVE_INTERVAL_S):
            return                   # live windows: at most one solve a second
        self._last_live = now
        if self.fit is None:
            self.note.setText("solving the ARKit curves...")

        def done(fit) -> None:
            self._show(result, fit)

        def job():
            if not isinstance(self._built, tuple) or self._built[0] is not solver:
                self._built = (solver, solver())
            return self._built[1].fit(result.vertices, result.template, float(result.fps))

        self._job.submit(job, done, lambda err: self.note.setText(f"ARKit solve failed: {err}"),
                         label="arkit")

    def _show(self, result, fit) -> None:
        from memorytalker.media.arkit import ARKIT_NAMES

        self.fit = fit
        self._shown_result = result
        self.top = fit.top_moving(TOP)
        x = np.arange(fit.n_frames)
        self.legend.clear()
        for curve, i in zip(self.curves, self.top):
            curve.setData(x, fit.weights[:, i])
            self.legend.addItem(curve, ARKIT_NAMES[i])
        self.plot.setXRange(0, max(1, fit.n_frames - 1), padding=0.01)
        e = fit.lip_error_mm
        self.plot.setTitle(f"ARKit curves: top {len(self.top)} of 52 by range  |  lip fit error "
                           f"mean {e['mean']:.2f} / max {e['max']:.2f} mm")
        self.note.setText("")
        self._on_frame(self.session.frame)

    def _on_frame(self, frame: int) -> None:
        self.playhead.setValue(float(frame))

    def detach(self) -> None:
        self._job.drop()
        super().detach()
