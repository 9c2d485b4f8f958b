"""The options of every command that decodes audio (``memorytalker infer``, ``memorytalker
export``, ``memorytalker-studio``): which checkpoint, which neutral template, which overrides.

One argparse group (:func:`add_decode_arguments`) and one reader of it (:func:`decode_options`),
so ``--checkpoint --template --style-scale --slot K=W --generic --closure --device`` mean the same
everywhere.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from memorytalker.config import parse_assignments
from memorytalker.errors import OverrideError
from memorytalker.media.face import load_template_file
from memorytalker.model.closure import CLOSURE_MODES
from memorytalker.model.inference import Engine, Overrides
from memorytalker.utils.device import add_device_argument, resolve_device

__all__ = ["DecodeOptions", "add_decode_arguments", "decode_options", "decode_argv", "parse_slot_weights"]


@dataclass(frozen=True)
class DecodeOptions:
    """``checkpoint`` (None: the bundled default), ``template`` path (None: the checkpoint's)
    and the :class:`~memorytalker.model.inference.Overrides` to decode with."""

    checkpoint: Path | None = None
    template: Path | None = None
    overrides: Overrides = field(default_factory=Overrides)
    device: str | None = None        # "cpu" (None) | "cuda"

    def load_engine(self) -> Engine:
        """The :class:`~memorytalker.model.inference.Engine` of ``checkpoint`` on ``device``
        (CheckpointError; MemoryTalkerError for an unusable device), checked against the
        overrides (SlotError for a slot it does not have)."""
        engine = Engine.from_checkpoint(self.checkpoint, device=self.device)
        engine.check_overrides(self.overrides)
        return engine

    def load_template(self, engine: Engine) -> np.ndarray | None:
        """The ``--template`` file checked against ``engine`` ((V, 3) float32), or None.

        Raises TemplateError (unreadable file, wrong vertex count, NaN)."""
        if self.template is None:
            return None

        return engine.check_template(load_template_file(self.template), name=str(self.template))


def add_decode_arguments(parser: argparse.ArgumentParser, device: bool = True) -> argparse.ArgumentParser:
    """Add ``--checkpoint --template --style-scale --slot K=W --generic --closure`` (and,
    with ``device``, ``--device``) to ``parser``."""
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="model checkpoint (.safetensors); default: the bundled one")
    parser.add_argument("--template", type=Path, default=None,
                        help="neutral template (.npy (V,3), .obj, .ply or templates.pkl:SUBJECT); "
                             "default: the checkpoint's")
    parser.add_argument("--style-scale", type=float, default=None,
                        help="replace the predicted style scale")
    parser.add_argument("--slot", action="append", default=[], metavar="K=W",
                        help="replace the style weight of memory slot K by W (repeatable)")
    parser.add_argument("--generic", action="store_true",
                        help="generic (stage-1) motion memory, no stylisation")
    parser.add_argument("--closure", choices=CLOSURE_MODES, default="auto",
                        help="bilabial closure: seal the lips where the model hears m/b/p "
                             "(auto: where the checkpoint has it; off: the decoder's output as it is)")
    if device:
        add_device_argument(parser, "cpu")
    return parser


def decode_argv(options: DecodeOptions) -> list[str]:
    """The arguments that :func:`decode_options` reads back as ``options`` (the device
    aside): ``--checkpoint C --template T --style-scale S --slot K=W ... --generic
    --closure off``, each only when set (not the default); numbers as ``repr`` so that they
    survive exactly (1/3 stays 1/3)."""
    argv: list[str] = []
    if options.checkpoint is not None:
        argv += ["--checkpoint", str(options.checkpoint)]
    if options.template is not None:
        argv += ["--template", str(options.template)]
    ov = options.overrides.applied()       # --generic alone: the style overrides do not apply
    if ov.style_scale is not None:
        argv += ["--style-scale", repr(float(ov.style_scale))]
    for slot, weight in ov.slot_weights:
        argv += ["--slot", f"{int(slot)}={float(weight)!r}"]
    if ov.generic:
        argv.append("--generic")
    if ov.closure != "auto":
        argv += ["--closure", ov.closure]
    return argv


def parse_slot_weights(items: list[str] | tuple[str, ...]) -> tuple[tuple[int, float], ...]:
    """``["3=0.5", "7=2"]`` -> ``((3, 0.5), (7, 2.0))`` sorted by slot.

    Raises MemoryTalkerError naming the item that is not ``K=W`` with an integer K and a
    number W, or that gives a slot a second time (``--slot 3=1 --slot 3=2``); the values
    themselves are checked by :class:`Overrides`."""
    weights = parse_assignments(items, "--slot", "K=W with a slot index K and a weight W, e.g. --slot 3=0.5",
                                what="slot", key=int, value=float)
    return tuple(sorted(weights.items()))


def decode_options(args: argparse.Namespace) -> DecodeOptions:
    """The :class:`DecodeOptions` of parsed arguments (see :func:`add_decode_arguments`).

    ``--generic`` with ``--style-scale`` or ``--slot`` is an OverrideError: the unstylised
    memory has no style to scale or slots to weight, and the output would silently be the
    same as without them."""
    if getattr(args, "generic", False) and (getattr(args, "style_scale", None) is not None
                                            or getattr(args, "slot", None)):
        given = " and ".join(x for x, on in (("--style-scale", getattr(args, "style_scale", None) is not None),
                                             ("--slot", bool(getattr(args, "slot", None)))) if on)
        raise OverrideError(f"--generic decodes with the unstylised (stage-1) memory, which {given} "
                            f"cannot change: give --generic or {given}, not both")
    overrides = Overrides(style_scale=getattr(args, "style_scale", None),       # OverrideError
                          slot_weights=parse_slot_weights(getattr(args, "slot", []) or []),
                          generic=bool(getattr(args, "generic", False)),
                          closure=getattr(args, "closure", None) or "auto")
    device = getattr(args, "device", None)
    if device is not None:
        resolve_device(device)  # a clear error before anything loads
    return DecodeOptions(getattr(args, "checkpoint", None), getattr(args, "template", None), overrides, device)
