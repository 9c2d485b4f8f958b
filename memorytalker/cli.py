"""memorytalker: speech-driven 3D facial animation (infer, export, train, eval, data synth).

Every subcommand catches :class:`MemoryTalkerError` and prints its message (exit code 2);
anything else is a bug and shows a traceback.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from memorytalker import __version__
from memorytalker.errors import MemoryTalkerError

log = logging.getLogger("memorytalker")


def _overrides_from_args(args):
    from memorytalker.model.inference import Overrides

    slots = tuple(sorted((int(s), float(w)) for s, w in (item.split("=") for item in args.slot or [])))
    return Overrides(style_scale=args.style_scale, slot_weights=slots, generic=args.generic)


def add_override_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", type=Path, help="checkpoint (.safetensors); default: the bundled one")
    p.add_argument("--template", type=Path, help="neutral template (.npy (V,3), .obj or .ply)")
    p.add_argument("--style-scale", type=float, help="override the predicted style scale")
    p.add_argument("--slot", action="append", metavar="K=W", help="override the style weight of slot K")
    p.add_argument("--generic", action="store_true", help="generic (stage-1) memory, no stylisation")


def load_engine(args):
    """The Engine named by ``--checkpoint`` (bundled default otherwise), with ``--template``."""
    from memorytalker.model.inference import Engine

    engine = Engine.from_checkpoint(args.checkpoint)
    if getattr(args, "template", None):
        from memorytalker.media.face import load_template_file

        engine.set_template(load_template_file(args.template), name=str(args.template))
    return engine


def cmd_infer(args) -> int:
    import numpy as np

    from memorytalker.media.audio import load_audio

    engine = load_engine(args)
    result = engine.infer(load_audio(args.audio), _overrides_from_args(args))
    out = Path(args.output)
    fields = {
        "vertices": result.vertices, "template": result.template, "fps": np.float32(result.fps),
        "content_logits": result.content_logits, "key_address": result.key_address,
        "style_features": result.style_features, "style_weights": result.style_weights,
        "predicted_style_weights": result.predicted_style_weights,
        "style_scale": np.float32(result.style_scale),
        "predicted_style_scale": np.float32(result.predicted_style_scale),
        "stylised_memory": result.stylised_memory, "generic_memory": result.generic_memory,
        "retrieved": result.retrieved, "generic_retrieved": result.generic_retrieved,
        "slot_labels": np.array(engine.slot_labels),
    }
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp.npz")
        np.savez(tmp, **fields)
        tmp.replace(out)
    except OSError as err:
        from memorytalker.errors import ExportError

        raise ExportError(f"{out}: cannot write ({err.strerror or err})") from err
    t = result.timings
    log.info("%s: %d frames (%.2f s) -> %s  [backbone %.3f s, decode %.3f s]", args.audio,
             result.n_frames, result.duration_s, out, t.get("backbone", 0), t.get("decode", 0))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="memorytalker", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"memorytalker {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="-v info, -vv debug")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("infer", help="animate an audio clip; write vertices and internals (.npz)")
    p.add_argument("audio", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True, help="output .npz")
    add_override_arguments(p)
    p.set_defaults(func=cmd_infer)

    _add_optional(sub)
    return parser


def _add_optional(sub) -> None:
    """Subcommands whose arguments live beside their implementation (export, train, eval, data)."""
    from memorytalker.evaluation import evaluate
    from memorytalker.media import export
    from memorytalker.training import train
    from memorytalker.data import synth

    p = sub.add_parser("export", help="render a clip (or a comparison) to mp4 and files")
    export.add_export_arguments(p)
    p.set_defaults(func=lambda a: export.run_export(a, lambda ck: load_engine(
        argparse.Namespace(checkpoint=ck, template=getattr(a, "template", None)))))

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


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose + 1, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except MemoryTalkerError as err:
        print(f"memorytalker: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("memorytalker: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
