"""``memorytalker train``: its options and its entry point, light to import.

:func:`add_arguments` adds the options to an argparse parser; :func:`run` imports the trainer
(:mod:`memorytalker.training.train`, torch with it) only when the command runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from memorytalker.utils.device import add_device_argument

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``--stage`` (required), ``--config``, ``--resume`` / ``--overwrite``, ``--init``, the
    overrides (``--data --out --epochs --set KEY=JSON``), ``--no-progress``, ``--device``."""
    p.add_argument("--stage", type=int, choices=(1, 2), required=True)
    p.add_argument("--config", type=Path, help="run config JSON (see configs/default.json)")
    p.add_argument("--resume", action="store_true", help="continue from out/stageN/state.pt")
    p.add_argument("--overwrite", action="store_true",
                   help="start again in a stage folder that holds an earlier run (its checkpoints, "
                        "state and log are removed when training begins)")
    p.add_argument("--init", type=Path, help="stage 2: the stage-1 checkpoint (default out/stage1/<stage1.select>)")
    p.add_argument("--data", help="override data.root")
    p.add_argument("--out", help="override the output folder")
    p.add_argument("--epochs", type=int, help="override stageN.epochs")
    p.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                   help='override any config key, e.g. --set model.no_memory=true')
    p.add_argument("--no-progress", action="store_true")
    add_device_argument(p)


def run(args: argparse.Namespace) -> int:
    """Train the stage ``args`` name (:func:`memorytalker.training.train.run_train`)."""
    from memorytalker.training.train import run_train

    return run_train(args)
