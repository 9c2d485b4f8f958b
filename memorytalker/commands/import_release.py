"""``memorytalker import-release RELEASE.pth -o OUT.safetensors``: convert a checkpoint of the
authors' release code; the conversion is :mod:`memorytalker.model.release_import`."""

from __future__ import annotations

import argparse
from pathlib import Path

from memorytalker.model.release_import import RELEASE_DATASETS
from memorytalker.utils.files import output_path_arg


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``CHECKPOINT -o OUT --dataset D --template T [--stage S] [--hubert-config C]``."""
    parser.add_argument("checkpoint", type=Path, help="a .pth the release's training scripts saved (state dict)")
    parser.add_argument("-o", "--output", type=output_path_arg, required=True,
                        help="the project checkpoint to write (.safetensors)")
    parser.add_argument("--dataset", required=True, choices=RELEASE_DATASETS,
                        help="the dataset mode it was trained in (frame rule, fps, PPE period)")
    parser.add_argument("--template", required=True, metavar="T.npy|templates.pkl:SUBJECT",
                        help="the subject's neutral face (.npy (V,3), templates.pkl:SUBJECT, or .obj/.ply, "
                             "whose faces are kept for rendering)")
    parser.add_argument("--stage", default="auto", choices=("auto", "1", "2"),
                        help="stage-1 (memorizing) or stage-2 (with style encoder) model; auto: from the keys")
    parser.add_argument("--hubert-config", type=Path, metavar="CONFIG.json",
                        help="the HuBERT's transformers config; default: inferred from the tensor shapes")


def run(args: argparse.Namespace) -> int:
    """Convert ``args.checkpoint`` to ``args.output`` (:func:`~memorytalker.model.release_import.run_import`)."""
    from memorytalker.model.release_import import run_import

    return run_import(args)
