"""Screenshots of the real comparison window (docs/compare.png and the checks of issue 22).

Run under an X server of the size to show (software GL is fine):

    xvfb-run -a -s "-screen 0 1920x1080x24" .venv/bin/python scripts/compare_screenshots.py --out DIR
        [--corpus SYNTH_CORPUS]

Opens the studio on the bundled default checkpoint and sample clip, then the comparison window
as large as the screen allows (as *Tools > Compare* does, over the main window) with three
panes: the main clip, the tiny release VOCASET-mode checkpoint of ``tests/data/release_tiny``
(its 100-vertex template as an OBJ: another mesh) on the same clip, and a 3 s clip on the
default model, which has ended at the playhead. Writes ``DIR/compare_WxH.png``. With
``--corpus`` (a ``memorytalker data synth`` corpus) it also writes ``DIR/compare_gt_WxH.png``:
a test sequence's prediction beside its ground truth, without the main clip, and the error
over time. Prints what it opened; not a test.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "xcb")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
RELEASE = ROOT / "tests" / "data" / "release_tiny"


def _hull_obj(path: Path) -> Path:
    """The release template as an OBJ with faces (its convex hull)."""
    import numpy as np
    from scipy.spatial import ConvexHull

    v = np.load(RELEASE / "template.npy")
    path.write_text("".join(f"v {x:.7f} {y:.7f} {z:.7f}\n" for x, y, z in v) +
                    "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in ConvexHull(v).simplices))
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--corpus", type=Path, default=None, help="a synthetic corpus (ground-truth shot)")
    p.add_argument("--frame", type=int, default=120, help="the playhead of the first shot")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    import numpy as np
    import pyvista as pv
    import soundfile as sf
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from memorytalker.media.audio import load_audio
    from memorytalker.paths import default_checkpoint, sample_audio
    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.session import Session
    from memorytalker_studio.plotkit import configure_pyqtgraph
    from memorytalker_studio.runner import QtRunner
    from memorytalker_studio.tools import COMPARE
    from memorytalker_studio.window import MainWindow

    tmp = Path(tempfile.mkdtemp(prefix="compare-shots-"))
    os.environ["MEMORYTALKER_CACHE"] = str(tmp / "cache")
    pv.global_theme.multi_samples = 0
    configure_pyqtgraph()
    app = QApplication.instance() or QApplication([])
    runner = QtRunner()
    session = Session(runner, TimerClock())
    win = MainWindow(session, settings=QSettings(str(tmp / "shots.ini"), QSettings.Format.IniFormat))
    win.dialogs_enabled = False
    geo = app.primaryScreen().availableGeometry()
    win.setGeometry(geo)
    win.show()
    session.open_checkpoint(default_checkpoint())
    session.open_audio(sample_audio())

    def spin(cond, timeout=600.0):
        t0 = time.perf_counter()
        while not cond():
            app.processEvents()
            if win.errors:
                raise SystemExit(f"failed: {win.errors[-1]}")
            if time.perf_counter() - t0 > timeout:
                raise TimeoutError("step timed out")
            time.sleep(0.002)

    def settle(seconds=1.0):
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            app.processEvents()
            time.sleep(0.01)

    spin(lambda: session.result is not None and runner.idle)
    cw = win.tools.open(COMPARE)
    short = tmp / "quiet_3s.wav"
    sf.write(str(short), load_audio(sample_audio().with_name("sample_quiet.wav"))[:48000], 16000)
    cw.add_checkpoint(RELEASE / "vocaset" / "state_dict.pth",
                      {"dataset": "vocaset", "template": str(_hull_obj(tmp / "release_head.obj")),
                       "hubert_config": str(RELEASE / "hubert_config.json")})
    spin(lambda: len(cw.panes) == 2 and cw.idle)
    cw.add_audio(short)
    spin(lambda: len(cw.panes) == 3 and cw.idle)
    if cw.errors:
        raise SystemExit(f"failed: {cw.errors[-1]}")
    cw.model.seek(min(args.frame, cw.model.n_frames - 1))
    settle()
    size = f"{geo.width()}x{geo.height()}"
    shot = args.out / f"compare_{size}.png"
    cw.grab().save(str(shot))
    print(f"screen {size}: compare window {cw.width()}x{cw.height()}, panes "
          + ", ".join(f"{p.name} ({p.n_vertices} vertices, {p.n_frames} frames"
                      + (", ended" if p.ended else "") + ")" for p in cw.panes)
          + f"; frame {cw.model.frame} / {cw.model.n_frames} -> {shot}")

    if args.corpus is not None:
        from memorytalker.data.datasets import open_dataset

        ds = open_dataset(args.corpus, "test")
        seq_id = ds.infos[0].id
        for _ in range(len(cw.panes)):
            cw.model.remove(0)
        cw.add_dataset_sequence(args.corpus, "test", seq_id, dataset=ds)
        spin(lambda: len(cw.panes) == 2 and cw.idle)
        curves, notes = cw.model.error_curves()
        worst = int(np.argmax(curves[0].values)) if curves else 0
        cw.model.seek(worst)
        settle()
        shot = args.out / f"compare_gt_{size}.png"
        cw.grab().save(str(shot))
        print(f"ground truth of {seq_id}: {len(curves)} error curve(s) "
              + ", ".join(f"{c.pane.name}: {c.what} median {np.median(c.values):.2f} mm, "
                          f"max {c.values.max():.2f} mm" for c in curves)
              + (f"; {'; '.join(notes)}" if notes else "") + f"; at its worst frame {worst} -> {shot}")
    cw.close()
    win.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
