"""memorytalker: speech-driven 3D facial animation (infer, export, lipsync, import-release, train, eval, data synth).

Thin: a table of subcommands over :mod:`memorytalker.commands`, one light module each with
``add_arguments(parser)`` and ``run(args) -> int`` (the convention is in that package's
docstring), so building the parser loads no model code and no torch. Every subcommand
catches :class:`MemoryTalkerError` and prints its message (exit code 2); anything else is a
bug and shows a traceback. Ctrl-C, SIGTERM and SIGHUP interrupt cleanly
(:mod:`memorytalker.utils.signals`: partial output removed, exit 128 + signal number).
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable

from memorytalker import __version__
from memorytalker.errors import MemoryTalkerError
from memorytalker.utils.signals import exit_status, signals_as_exceptions

#: A subcommand: (name, one-line help, add_arguments(parser), run(args) -> exit code).
Command = tuple[str, str, Callable[[argparse.ArgumentParser], object], Callable[[argparse.Namespace], int]]


def commands() -> tuple[tuple[Command, ...], tuple[Command, ...]]:
    """The subcommands of ``memorytalker`` and of ``memorytalker data``, in --help order."""
    # Imported here, not at the top: main() builds the parser inside its signal handling, so
    # that Ctrl-C while they load numpy is a clean interruption (tests/test_faults_cli.py).
    from memorytalker.commands import eval as evaluate  # `eval` alone would shadow the builtin
    from memorytalker.commands import export, import_release, infer, lipsync, synth, train

    top: tuple[Command, ...] = (
        ("infer", "animate an audio clip; write vertices and internals (.npz)", infer.add_arguments, infer.run),
        ("export", "render a clip (or a comparison) to mp4 and files", export.add_arguments, export.run),
        ("lipsync", "check a clip's lip sync: bilabials that do not close, open vowels that do not open",
         lipsync.add_arguments, lipsync.run),
        ("import-release", "convert a checkpoint of the authors' release code (.pth)",
         import_release.add_arguments, import_release.run),
        ("train", "train stage 1 (memorizing) or 2 (animating)", train.add_arguments, train.run),
        ("eval", "evaluate checkpoints on a dataset split (paper metrics)", evaluate.add_arguments, evaluate.run),
    )
    data: tuple[Command, ...] = (
        ("synth", "generate the synthetic multi-speaker corpus", synth.add_arguments, synth.run),
    )
    return top, data


def _add_commands(sub: argparse._SubParsersAction, table: tuple[Command, ...]) -> None:
    for name, help_text, add_arguments, run in table:
        p = sub.add_parser(name, help=help_text)
        add_arguments(p)
        p.set_defaults(func=run)


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``memorytalker`` (each subcommand's ``func`` is its ``run``)."""
    top, data = commands()
    parser = argparse.ArgumentParser(prog="memorytalker", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"memorytalker {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="-v info, -vv debug")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_commands(sub, top)
    p = sub.add_parser("data", help="datasets")
    _add_commands(p.add_subparsers(dest="data_command", required=True), data)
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
