"""``memorytalker infer AUDIO -o OUT.npz``: animate an audio clip; write its vertices, template and
every internal of the model to one ``.npz`` archive (:func:`memorytalker.media.writers.export_internals_npz`).

The decode options (``--checkpoint --template --style-scale --slot --generic --closure --device``)
are :func:`memorytalker.model.decode_options.add_decode_arguments`.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from memorytalker.errors import ExportError
from memorytalker.model.decode_options import add_decode_arguments, decode_options
from memorytalker.utils.files import check_not_an_input, check_output_path, output_path_arg

log = logging.getLogger("memorytalker")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``AUDIO -o OUT.npz [--float16]`` and the decode options."""
    parser.add_argument("audio", type=Path)
    parser.add_argument("-o", "--output", type=output_path_arg, required=True, help="output .npz")
    parser.add_argument("--float16", action="store_true",
                        help="store 'offsets' (vertices - template) as float16 instead of float32 "
                             "'vertices': half the file, error <= ~0.008 mm")
    add_decode_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Decode ``args.audio`` and write ``args.output`` (.npz); returns the exit code (0)."""
    from memorytalker.media.audio import load_audio
    from memorytalker.media.writers import export_internals_npz
    from memorytalker.model.inference import implausible_motion

    check_output_path(args.output)        # before any work: a bad path fails at once
    if args.output.suffix.lower() != ".npz":
        raise ExportError(f"{args.output}: infer writes a .npz archive; name the output OUT.npz "
                          "(memorytalker export writes the other formats)")
    options = decode_options(args)
    check_not_an_input([args.output], {"the audio": [args.audio],
                                       "the checkpoint": [options.checkpoint],
                                       "the template": [options.template]})
    engine = options.load_engine()
    result = engine.infer(load_audio(args.audio), options.overrides,
                          template=options.load_template(engine))
    out = export_internals_npz(result, args.output, vertices=True, slot_labels=engine.slot_labels,
                               float16=args.float16)
    warning = implausible_motion(result)
    if warning:
        log.warning("%s: %s", args.audio, warning)
    t = result.timings
    log.info("%s: %d frames (%.2f s) -> %s  [backbone %.3f s, decode %.3f s]", args.audio,
             result.n_frames, result.duration_s, out, t.get("backbone", 0), t.get("decode", 0))
    return 0
