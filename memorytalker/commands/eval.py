"""``memorytalker eval --checkpoint C --data DIR``: evaluate checkpoints on a dataset split (the
paper's metrics, one table row per checkpoint); the evaluation is :mod:`memorytalker.evaluation.evaluate`."""

from __future__ import annotations

import argparse
from pathlib import Path

from memorytalker.utils.device import add_device_argument
from memorytalker.utils.files import output_path_arg

#: The epilog of ``eval --help``: what each metric of the table is.
METRICS_HELP = (
    "Metrics: LVE = mean over frames of the largest squared lip-vertex error; FVE = mean squared "
    "error over all vertices (VOCASET tables print it x1e-6); FDD = CodeTalker's upper-face "
    "dynamics deviation: per upper-face vertex the temporal std of the squared motion norm "
    "||v_t - template||^2, mean over vertices, GT minus prediction, averaged over sequences "
    "(squared units; VOCASET x1e-7). Lip max L2 (mean over frames of the largest lip-vertex L2 "
    "error) and LDTW (DTW between the lip trajectories, divided by the warping-path length) are "
    "this project's definitions: the paper names them but gives no formula or code.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--checkpoint C [--checkpoint C2 ...] --data DIR`` and the table's options."""
    parser.epilog = METRICS_HELP
    parser.add_argument("--checkpoint", type=Path, action="append", required=True,
                        help="checkpoint(s); one table row each")
    parser.add_argument("--name", action="append", help="row name for each --checkpoint")
    parser.add_argument("--data", type=Path, required=True, help="dataset root")
    parser.add_argument("--kind", default="auto", help="synthetic | vocaset | biwi | auto")
    parser.add_argument("--split", default="test")
    parser.add_argument("--lip-indices", help="lip vertex indices (.npy/.txt or FLAME_masks.pkl)")
    parser.add_argument("--upper-face-indices", help="upper-face vertex indices")
    parser.add_argument("--oracle", action="store_true", help="add the oracle-style row for the last checkpoint")
    parser.add_argument("--generic", action="store_true", help="evaluate every checkpoint with the generic memory")
    parser.add_argument("--closure-row", action="store_true",
                        help="evaluate every checkpoint (and the oracle and sweep) with the bilabial closure "
                             "off, and add a row for the last checkpoint with it (--closure auto)")
    parser.add_argument("--sweep", default=None, metavar="S1,S2,...",
                        help="style-scale sweep of the last checkpoint, e.g. 0,0.5,1,1.5,2,2.5,3: mean "
                             "mouth-opening amplitude per scale against the speakers' true range")
    parser.add_argument("--json", type=output_path_arg, help="write the results as JSON")
    parser.add_argument("--markdown", type=output_path_arg, help="write the table as Markdown")
    parser.add_argument("--no-progress", action="store_true")
    add_device_argument(parser, "cpu")


def run(args: argparse.Namespace) -> int:
    """Evaluate and print the table (:func:`~memorytalker.evaluation.evaluate.run_eval`)."""
    from memorytalker.evaluation.evaluate import run_eval

    return run_eval(args)
