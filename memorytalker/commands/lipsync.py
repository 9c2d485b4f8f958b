"""``memorytalker lipsync AUDIO``: check a clip's lip sync (bilabials that do not close, open
vowels that do not open); the check is :mod:`memorytalker.evaluation.lipsync`."""

from __future__ import annotations

import argparse
from pathlib import Path

from memorytalker.model.decode_options import add_decode_arguments
from memorytalker.utils.files import output_path_arg


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``AUDIO [--alignment FILE | --transcript TEXT] [--json OUT]`` and the decode options."""
    parser.add_argument("audio", type=Path, help="the clip (wav/flac/mp3/ogg)")
    src = parser.add_mutually_exclusive_group()
    src.add_argument("--alignment", type=Path, metavar="FILE",
                     help="phone alignment: CLIP.phones.json ([phone, start_s, end_s] or [word, "
                          "PHONE, start_s, end_s] rows), a TextGrid or a .lab (default: one beside "
                          "the clip, else --transcript, else the content head's phones)")
    src.add_argument("--transcript", metavar="TEXT",
                     help="what is said, force-aligned to the audio by pocketsphinx")
    parser.add_argument("--json", type=output_path_arg, metavar="OUT",
                        help="write the figures and every bilabial and open vowel as JSON")
    add_decode_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Print the four figures and the failing phones (:func:`~memorytalker.evaluation.lipsync.run_lipsync`)."""
    from memorytalker.evaluation.lipsync import run_lipsync

    return run_lipsync(args)
