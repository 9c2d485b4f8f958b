"""Speaker map: do per-utterance style features cluster by speaker?

Pick a folder of clips (speaker from the file name, ``A_sentence01.wav`` -> ``A``) or a
dataset root + split; :func:`memorytalker.studio.speaker_map.collect_clip_features` then runs
every clip through the main session's engine OFF the GUI thread (progress dialog with
cancel), :func:`memorytalker.studio.speaker_map.build_speaker_map` projects the style features
``f_s`` (n,) and the mean recalled memory features (c,) to 2-D (PCA), and two scatter plots
show them coloured by speaker with a legend and the silhouette score of each projection
(full-dimensional and 2-D).
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QObject, Qt, Signal
from PySide6.QtWidgets import (
    QComboBox,
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QMessageBox,
    QProgressDialog,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

from memorytalker.data.datasets import open_dataset
from memorytalker.errors import MemoryTalkerError
from memorytalker.studio.speaker_map import build_speaker_map, collect_clip_features
from memorytalker.utils.progress import Cancelled
from memorytalker_studio.help import help_button, install_help

if TYPE_CHECKING:
    from memorytalker.studio.jobs import Runner
    from memorytalker.studio.session import Session
    from memorytalker.studio.speaker_map import SpeakerMap

log = logging.getLogger(__name__)


class _Signals(QObject):
    progress = Signal(int, int)


def _fmt(x: float) -> str:
    return "n/a" if not np.isfinite(x) else f"{x:.3f}"


class SpeakerMapWindow(QWidget):
    """The speaker-map tool window.

    Args:
        session: the main Session (its engine encodes the clips).
        parent: parent widget (the main window).
        runner: where the collection runs (default ``session.runner``).
    Signals:
        finished(object): the new :class:`~memorytalker.studio.speaker_map.SpeakerMap`, or None
            when the job was cancelled or failed.
    Attributes:
        map: the last SpeakerMap (None before); scatter: {"style"|"retrieved": [items]}.
    """

    finished = Signal(object)

    def __init__(self, session: Session, parent: QWidget | None = None, *, runner: Runner | None = None) -> None:
        super().__init__(parent, Qt.WindowType.Window)
        self.setWindowTitle("MemoryTalker Studio - Speaker map")
        self.session = session
        self.runner = runner if runner is not None else session.runner
        self.map: SpeakerMap | None = None
        self.errors: list[str] = []
        self.skipped: list[str] = []        # clips the last map left out, with the reason
        self.running = False
        self.dialogs_enabled = True
        self._cancel = threading.Event()
        self._signals = _Signals()
        self._signals.progress.connect(self._on_progress)
        self.progress_dialog: QProgressDialog | None = None
        self.scatter: dict[str, list[pg.ScatterPlotItem]] = {"style": [], "retrieved": []}
        self._last_dir = str(Path.cwd())

        lay = QVBoxLayout(self)
        bar = QHBoxLayout()
        self.folder_btn = QPushButton("Folder of clips...", self)
        self.folder_btn.clicked.connect(self._folder_dialog)
        bar.addWidget(self.folder_btn)
        self.dataset_btn = QPushButton("Dataset root...", self)
        self.dataset_btn.clicked.connect(self._dataset_dialog)
        bar.addWidget(self.dataset_btn)
        bar.addWidget(QLabel("split", self))
        self.split_combo = QComboBox(self)
        self.split_combo.addItems(["test", "val", "train", "all"])
        bar.addWidget(self.split_combo)
        bar.addStretch(1)
        self.status = QLabel("choose a folder of clips (SPEAKER_sentenceNN.wav) or a dataset", self)
        bar.addWidget(self.status)
        bar.addWidget(help_button("speaker_map", self))
        install_help(self, "speaker_map")
        lay.addLayout(bar)
        self.glw = pg.GraphicsLayoutWidget(self)
        self.plots = {"style": self.glw.addPlot(row=0, col=0), "retrieved": self.glw.addPlot(row=0, col=1)}
        self.legends = {}
        for key, title in (("style", "Style features f_s of each clip (PCA)"),
                           ("retrieved", "Mean retrieved memory of each clip (PCA)")):
            p = self.plots[key]
            p.setMenuEnabled(False)
            p.setTitle(title)
            p.setLabel("bottom", "PC 1")
            p.setLabel("left", "PC 2")
            for ax in ("bottom", "left"):
                p.getAxis(ax).enableAutoSIPrefix(False)
            p.showGrid(x=True, y=True, alpha=0.2)
            self.legends[key] = p.addLegend(offset=(5, 5))
        self.glw.ci.layout.setColumnStretchFactor(0, 1)
        self.glw.ci.layout.setColumnStretchFactor(1, 1)
        lay.addWidget(self.glw, 1)
        self.scores = QLabel("", self)
        self.scores.setWordWrap(True)
        lay.addWidget(self.scores)
        self.resize(1100, 600)

    # -- dialogs ---------------------------------------------------------------------------
    def _folder_dialog(self) -> None:
        d = QFileDialog.getExistingDirectory(self, "Folder of clips", self._last_dir)
        if d:
            self._last_dir = d
            self.compute(d)

    def _dataset_dialog(self) -> None:
        d = QFileDialog.getExistingDirectory(self, "Dataset root", self._last_dir)
        if d:
            self._last_dir = d
            self.compute(d, split=self.split_combo.currentText())

    def _error(self, msg: str) -> None:
        self.errors.append(str(msg))
        self.status.setText(f"error: {msg}")
        log.warning("speaker map: %s", msg)
        if self.dialogs_enabled:
            QMessageBox.critical(self, "Speaker map", str(msg))

    # -- the job ---------------------------------------------------------------------------
    def compute(self, source: str | Path, split: str | None = None, *, kind: str = "auto") -> bool:
        """Collect + project ``source`` (a folder of wavs; with ``split``: a dataset root)
        off the GUI thread; returns False (after a dialog) when it cannot start."""
        if self.running:
            return False
        engine = self.session.engine
        if engine is None:
            self._error("open a checkpoint first: the speaker map runs the clips through it")
            return False
        src = Path(source)
        self._cancel.clear()
        cancel = self._cancel
        emit = self._signals.progress.emit

        skipped: list[str] = []

        def job():
            data: Any = src
            if split is not None:
                data = open_dataset(src, split, kind, check_audio=False)
                skipped.extend(data.skipped)
            try:
                points = collect_clip_features(engine, data, progress=emit, cancelled=cancel.is_set,
                                               on_skip=lambda n, m: skipped.append(m))
            except Cancelled:
                return None
            return build_speaker_map(points)

        def done(smap) -> None:
            self._finish_job()
            if smap is None:
                self.status.setText("cancelled")
                self.finished.emit(None)
                return
            self.skipped = list(skipped)
            self.show_map(smap)
            if skipped:      # shown, not hidden: the map is of the clips that could be used
                self.scores.setText(self.scores.text() + f"\nSkipped {len(skipped)} clip(s): "
                                    + "; ".join(skipped[:3]) + (" ..." if len(skipped) > 3 else ""))
                log.warning("speaker map: skipped %d clip(s): %s", len(skipped), "; ".join(skipped))
            self.finished.emit(smap)

        def failed(err) -> None:
            self._finish_job()
            if isinstance(err, MemoryTalkerError):
                self._error(str(err))
            else:
                log.error("speaker map failed", exc_info=err)
                self._error(f"speaker map failed with an internal error: {type(err).__name__}: {err}")
            self.finished.emit(None)

        self.running = True
        self.status.setText(f"collecting {src.name}...")
        dlg = QProgressDialog(f"Encoding the clips of {src.name}...", "Cancel", 0, 0, self)
        dlg.setWindowTitle("Speaker map")
        # not modal: a modal dialog's setValue runs a nested event loop, in which the job's
        # end deletes the dialog under the running setValue (a crash, seen under Xvfb)
        dlg.setWindowModality(Qt.WindowModality.NonModal)
        dlg.setMinimumDuration(0)
        dlg.canceled.connect(self.cancel)
        dlg.show()
        self.progress_dialog = dlg
        self.runner.submit(job, done, failed, "speaker map")
        return True

    def cancel(self) -> None:
        """Stop the running collection before its next clip."""
        self._cancel.set()
        self.status.setText("cancelling...")

    def _on_progress(self, done: int, total: int) -> None:
        dlg = self.progress_dialog
        if dlg is not None and self.running:
            dlg.setMaximum(max(1, total))
            dlg.setLabelText(f"Encoding clip {min(done + 1, total)} of {total}...")
            dlg.setValue(done)
        self.status.setText(f"{done}/{total} clips")

    def _finish_job(self) -> None:
        self.running = False
        if self.progress_dialog is not None:
            self.progress_dialog.canceled.disconnect(self.cancel)
            self.progress_dialog.close()
            self.progress_dialog.deleteLater()
            self.progress_dialog = None

    # -- drawing ---------------------------------------------------------------------------
    def show_map(self, smap: SpeakerMap) -> None:
        """Draw a SpeakerMap: one scatter item per speaker in each projection."""
        self.map = smap
        speakers = list(smap.speakers)
        labels = np.asarray(smap.labels)
        names = np.asarray(smap.names)
        summary = smap.summary()
        for key, xy, ratio in (("style", smap.style_xy, smap.style_ratio),
                               ("retrieved", smap.retrieved_xy, smap.retrieved_ratio)):
            plot = self.plots[key]
            for it in self.scatter[key]:
                plot.removeItem(it)
            self.legends[key].clear()
            self.scatter[key] = []
            for i, spk in enumerate(speakers):
                sel = labels == spk
                color = pg.intColor(i, hues=max(len(speakers), 2), values=1, maxValue=220)
                item = pg.ScatterPlotItem(x=xy[sel, 0], y=xy[sel, 1], size=11,
                                          brush=pg.mkBrush(color), pen=pg.mkPen("k", width=0.5),
                                          data=list(names[sel]), hoverable=True,
                                          tip="{data}\nx={x:.3g} y={y:.3g}".format)
                plot.addItem(item)
                self.legends[key].addItem(item, f"{spk} ({int(sel.sum())})")
                self.scatter[key].append(item)
            sil = summary[f"{key}_silhouette"]
            sil2 = summary[f"{key}_silhouette_2d"]
            title = ("Style features f_s of each clip" if key == "style"
                     else "Mean retrieved memory of each clip")
            plot.setTitle(f"{title}<br><span style='font-size:9pt'>PCA {100 * ratio[0]:.0f}% + "
                          f"{100 * ratio[1]:.0f}% of the variance; silhouette {_fmt(sil)} (full) / "
                          f"{_fmt(sil2)} (2-D)</span>")
            plot.autoRange()
        self.scores.setText(
            f"{len(smap.points)} clips, {len(speakers)} speakers.  Silhouette by speaker (1 = "
            f"tight separate clusters, 0 = no structure): style f_s {_fmt(summary['style_silhouette'])}"
            f" full / {_fmt(summary['style_silhouette_2d'])} 2-D;  retrieved "
            f"{_fmt(summary['retrieved_silhouette'])} full / "
            f"{_fmt(summary['retrieved_silhouette_2d'])} 2-D.")
        self.status.setText(f"{len(smap.points)} clips")

    def n_points(self, which: str = "style") -> int:
        """How many points the ``which`` scatter shows."""
        return int(sum(len(it.data) for it in self.scatter[which]))

    @property
    def closed(self) -> bool:
        """Never: closing the window only hides it (and cancels a running collection), and
        Tools > Speaker Map shows it again with its map."""
        return False

    def shutdown(self) -> None:
        """Cancel a running collection (it stops before its next clip)."""
        if self.running:
            self.cancel()

    def closeEvent(self, ev) -> None:  # noqa: N802
        self.shutdown()
        super().closeEvent(ev)

