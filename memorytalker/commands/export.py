"""``memorytalker export AUDIO -o OUT.mp4 ...``: the command's arguments and its entry point.

Light (:mod:`memorytalker.commands`): at the top only argparse-level helpers; the export plan
and its writers (:func:`memorytalker.media.export.run_export`) are imported inside
:func:`run`, the rendering module's camera presets inside :func:`add_arguments`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from memorytalker.model.decode_options import add_decode_arguments
from memorytalker.utils.files import output_path_arg

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``export`` subcommand's arguments to ``parser``; returns it."""
    from memorytalker.media.render import CAMERA_PRESETS  # here: no rendering import at the top

    parser.add_argument("audio", type=Path, help="speech audio file (any rate; mixed to mono)")
    parser.add_argument("-o", "--output", type=output_path_arg, default=None,
                        help="output; the suffix picks the format: .mp4/.mov/.mkv video, "
                             ".npy FaceFormer vertices (T, 3V), .npz internals, .glb glTF 2.0 "
                             "(morph targets + animation, audio as .wav beside it), or a "
                             "folder (no suffix) for PNG frames")
    add_decode_arguments(parser)
    parser.add_argument("--compare", type=Path, nargs="+", default=[], metavar="AUDIO2",
                        help="more audio files rendered side by side (2-4 panes in all), "
                             "decoded with the same options as the first")
    parser.add_argument("--pane", action="append", default=[], metavar="'AUDIO [OPTIONS]'",
                        help="one more pane side by side with its own decode options, quoted "
                             "as one argument: 'AUDIO [--checkpoint C] [--template T] "
                             "[--style-scale S] [--slot K=W ...] [--generic] [--name LABEL]' "
                             "(repeatable; after the --compare panes)")
    parser.add_argument("--name", default=None, metavar="LABEL",
                        help="the first pane's label (with --labels; default: the audio's "
                             "name and style)")
    parser.add_argument("--sound", type=int, default=1, metavar="K",
                        help="the pane whose audio is the video's sound track (1: the first; "
                             "0: no sound)")
    parser.add_argument("--width", type=int, default=720, help="pane width in pixels")
    parser.add_argument("--height", type=int, default=640, help="pane height in pixels")
    parser.add_argument("--camera", default="front", choices=sorted(CAMERA_PRESETS),
                        help="camera preset")
    parser.add_argument("--labels", action="store_true", help="label each pane")
    parser.add_argument("--internals", action="store_true",
                        help="draw the key-address / style-weight strip under each pane")
    parser.add_argument("--displacement", action="store_true",
                        help="colour by per-vertex displacement (mm, fixed 0-5 mm scale)")
    parser.add_argument("--flat", action="store_true", help="flat shading")
    parser.add_argument("--png-dir", type=output_path_arg, default=None, help="also write PNG frames here")
    parser.add_argument("--npy", type=output_path_arg, default=None,
                        help="also write vertices (T, 3V) float32 .npy (first clip), "
                             "FaceFormer's layout: pass its render.py --vertice_dim 3V "
                             "(14118 for the bundled 4,706-vertex head) and the mesh's PLY as "
                             "the template (docs/cli.md: 'FaceFormer .npy')")
    parser.add_argument("--obj-dir", type=output_path_arg, default=None,
                        help="also write per-frame OBJ meshes here (first clip)")
    parser.add_argument("--ply-dir", type=output_path_arg, default=None,
                        help="also write per-frame binary PLY meshes here (first clip)")
    parser.add_argument("--npz", type=output_path_arg, default=None,
                        help="also write the internals .npz (first clip)")
    parser.add_argument("--arkit", type=output_path_arg, default=None, metavar="OUT.csv",
                        help="also write the 52 ARKit blendshape curves (first clip; meshes "
                             "with the bundled head's ARKit basis): .csv in Live Link Face's "
                             "layout, .a2f.json in NVIDIA Audio2Face's blendshape JSON, or "
                             ".json with the fit error")
    parser.add_argument("--arkit-timecode-start", default=None, metavar="HH:MM:SS:FF",
                        help="the first frame's timecode in the Live Link Face .csv (a time of "
                             "day; FF: frames at 30 fps, 60 for clips above 30 fps; default "
                             "00:00:00:00)")
    parser.add_argument("--arkit-smoothness", type=float, default=0.0, metavar="S",
                        help="temporal smoothness of the ARKit solve (0: each frame exact)")
    parser.add_argument("--glb", type=output_path_arg, default=None,
                        help="also write a glTF 2.0 .glb (first clip)")
    parser.add_argument("--glb-basis", default="auto", choices=("auto", "arkit", "pca"),
                        help="morph targets of the .glb: the 52 ARKit shapes (auto: when the "
                             "mesh has them) or a per-clip PCA basis")
    parser.add_argument("--run-json", type=output_path_arg, default=None,
                        help="run.json sidecar path (default: beside the first output)")
    return parser


def run(args: argparse.Namespace) -> int:
    """Run ``memorytalker export`` with parsed ``args`` (:func:`memorytalker.media.export.
    run_export`); returns the exit status (0)."""
    from memorytalker.media.export import run_export  # the implementation: rendering, writers

    return run_export(args)
