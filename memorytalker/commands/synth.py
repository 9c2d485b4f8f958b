"""``memorytalker data synth --out DIR``: generate the synthetic multi-speaker corpus; the
generator is :mod:`memorytalker.data.synth`, its sizes :mod:`memorytalker.data.synth_presets`."""

from __future__ import annotations

import argparse

from memorytalker.data.synth_presets import DEFAULT_SPEAKERS, PRESETS, SENTENCES_PER_TRAIN_SPEAKER


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--out DIR [--preset P] [--speakers N] [--seed S] [--faceformer] [--workers W]
    [--sentences RANGES] [--per-speaker K] [--no-progress]``."""
    parser.add_argument("--out", required=True, help="output folder (new, empty or an earlier corpus)")
    parser.add_argument("--preset", choices=sorted(PRESETS), default=None,
                        help="'smoke': the smallest corpus both training stages run on (4 speakers); "
                             "explicit --speakers/--sentences win")
    parser.add_argument("--speakers", type=int, default=None,
                        help=f"number of speakers (default {DEFAULT_SPEAKERS})")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--faceformer", action="store_true",
                        help="also write vertices_npy/ (T, 3V) float32, FaceFormer layout")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--sentences", type=str, default=None,
                        help="restrict to sentence numbers, e.g. '1-5,61' (train speakers say "
                             "1-60, val/test 61-80)")
    parser.add_argument("--per-speaker", type=int, default=SENTENCES_PER_TRAIN_SPEAKER,
                        help=f"sentences per training speaker (default {SENTENCES_PER_TRAIN_SPEAKER})")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Write the corpus and print its counts (:func:`~memorytalker.data.synth.run_synth`)."""
    from memorytalker.data.synth import run_synth

    return run_synth(args)
