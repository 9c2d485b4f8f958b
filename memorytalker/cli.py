"""memorytalker: speech-driven 3D facial animation (infer, export, lipsync, import-release, train, eval, data synth).

Thin: each subcommand's arguments and implementation live beside the code they drive
(``--checkpoint --template --style-scale --slot --generic`` in
:mod:`memorytalker.model.decode_options` for every command that decodes). Every subcommand
catches :class:`MemoryTalkerError` and prints its message (exit code 2); anything else is a
bug and shows a traceback. Ctrl-C, SIGTERM and SIGHUP interrupt cleanly
(:mod:`memorytalker.utils.signals`: partial output removed, exit 128 + signal number).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from memorytalker import __version__
from memorytalker.errors import MemoryTalkerError
from memorytalker.utils.signals import exit_status, signals_as_exceptions

log = logging.getLogger("memorytalker")


def cmd_infer(args) -> int:
    """``memorytalker infer AUDIO -o OUT.npz``: vertices, template and every internal."""
    from memorytalker.errors import ExportError
    from memorytalker.media.audio import load_audio
    from memorytalker.media.export import export_internals_npz
    from memorytalker.model.decode_options import decode_options
    from memorytalker.model.inference import implausible_motion
    from memorytalker.utils.files import check_not_an_input, check_output_path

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


def build_parser() -> argparse.ArgumentParser:
    from memorytalker.data import synth
    from memorytalker.evaluation import evaluate, lipsync
    from memorytalker.media import export
    from memorytalker.model import release_import
    from memorytalker.model.decode_options import add_decode_arguments
    from memorytalker.training import train
    from memorytalker.utils.files import output_path_arg

    parser = argparse.ArgumentParser(prog="memorytalker", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"memorytalker {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="-v info, -vv debug")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("infer", help="animate an audio clip; write vertices and internals (.npz)")
    p.add_argument("audio", type=Path)
    p.add_argument("-o", "--output", type=output_path_arg, required=True, help="output .npz")
    p.add_argument("--float16", action="store_true",
                   help="store 'offsets' (vertices - template) as float16 instead of float32 "
                        "'vertices': half the file, error <= ~0.008 mm")
    add_decode_arguments(p)
    p.set_defaults(func=cmd_infer)

    p = sub.add_parser("export", help="render a clip (or a comparison) to mp4 and files")
    export.add_export_arguments(p)
    p.set_defaults(func=export.run_export)

    p = sub.add_parser("lipsync", help="check a clip's lip sync: bilabials that do not close, "
                                       "open vowels that do not open")
    lipsync.add_lipsync_arguments(p)
    p.set_defaults(func=lipsync.run_lipsync)

    p = sub.add_parser("import-release", help="convert a checkpoint of the authors' release code (.pth)")
    release_import.add_import_arguments(p)
    p.set_defaults(func=release_import.run_import)

    p = sub.add_parser("train", help="train stage 1 (memorizing) or 2 (animating)")
    train.add_train_arguments(p)
    p.set_defaults(func=train.run_train)

    p = sub.add_parser("eval", help="evaluate checkpoints on a dataset split (paper metrics)")
    evaluate.add_eval_arguments(p)
    p.set_defaults(func=evaluate.run_eval)

    p = sub.add_parser("data", help="datasets")
    dsub = p.add_subparsers(dest="data_command", required=True)
    s = dsub.add_parser("synth", help="generate the synthetic multi-speaker corpus")
    synth.add_synth_arguments(s)
    s.set_defaults(func=synth.run_synth)
    return parser


def main(argv: list[str] | None = None) -> int:
    started = False
    try:
        with signals_as_exceptions():     # from the first moment: Ctrl-C during the imports too
            args = build_parser().parse_args(argv)
            level = logging.WARNING - 10 * min(args.verbose + 1, 2)
            logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
            started = True
            return int(args.func(args) or 0)
    except MemoryTalkerError as err:
        print(f"memorytalker: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        what = "partial output was removed" if started else "before it started; nothing was written"
        print(f"memorytalker: {str(err) or 'interrupted'}; {what}", file=sys.stderr)
        return exit_status(err)


if __name__ == "__main__":
    sys.exit(main())
