"""A stage's output folder (``out/stage{1,2}/``): what it holds, how a run continues in it.

``best.safetensors`` (best on validation, never on test), ``last.safetensors``, ``state.pt``
(written after every epoch: weights, optimizer, epoch, best loss and random states for
``--resume``; plain tensors, read with ``weights_only=True``), ``log.jsonl`` (one line per
epoch). A folder that holds an earlier run is continued with ``--resume`` or started again
with ``--overwrite``, never silently replaced (:func:`check_run_folder`).
"""

from __future__ import annotations

import json
import logging
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from memorytalker.errors import MemoryTalkerError
from memorytalker.model import MemoryTalker
from memorytalker.model.checkpoint import save_checkpoint
from memorytalker.utils.files import atomic_output

__all__ = ["RUN_FILES", "StageFolder", "check_run_folder", "load_state", "remove_run_files",
           "restore_rng", "state_path", "trim_log"]

log = logging.getLogger(__name__)

#: What a stage's folder holds once an epoch has finished (an earlier run: --resume or --overwrite).
RUN_FILES = ("best.safetensors", "last.safetensors", "state.pt", "log.jsonl")


def state_path(out: Path) -> Path:
    return out / "state.pt"


def check_run_folder(out: Path, *, resume: bool, overwrite: bool) -> None:
    """Before any work: a stage folder holding an earlier run is continued (``resume``) or
    started again (``overwrite``), never silently replaced; MemoryTalkerError otherwise."""
    if resume and overwrite:
        raise MemoryTalkerError("--resume continues the run in the folder, --overwrite starts it "
                                "again: give one of them")
    earlier = [n for n in RUN_FILES if (out / n).exists()]
    if resume and not state_path(out).is_file():
        raise MemoryTalkerError(f"--resume: no training state at {state_path(out)}"
                                + (f" (the folder holds {', '.join(earlier)}: give --overwrite to start "
                                   "again)" if earlier else ": nothing to continue"))
    if earlier and not (resume or overwrite):
        raise MemoryTalkerError(f"{out} holds an earlier run ({', '.join(earlier)}): continue it "
                                "with --resume, start it again with --overwrite, or give another --out")


def remove_run_files(out: Path) -> None:
    """``--overwrite``: the earlier run's files (:data:`RUN_FILES`) removed, each logged."""
    for name in RUN_FILES:
        if (out / name).exists():
            log.info("--overwrite: removing the earlier run's %s", out / name)
            (out / name).unlink()


def save_state(out: Path, optimizer: torch.optim.Optimizer, epoch: int, best: float, model: nn.Module,
               batch_rng: random.Random) -> None:
    """``state.pt`` after ``epoch``: what ``--resume`` continues from exactly (the weights, the
    optimizer, the best validation loss, and the random states: Python's, numpy's, torch's
    and the batch order's). Plain tensors and tuples: read with ``weights_only=True``."""
    name, keys, pos, has_gauss, gauss = np.random.get_state()
    rng = {"python": random.getstate(), "batches": batch_rng.getstate(), "torch": torch.get_rng_state(),
           "numpy": (str(name), torch.from_numpy(np.asarray(keys, dtype=np.int64)), int(pos),
                     int(has_gauss), float(gauss))}
    with atomic_output(state_path(out)) as tmp:
        torch.save({"optimizer": optimizer.state_dict(), "epoch": epoch, "best": best, "rng": rng,
                    "model": {k: v.detach().cpu() for k, v in model.state_dict().items()}}, tmp)


def load_state(out: Path) -> dict[str, Any]:
    """The ``state.pt`` of ``out`` (MemoryTalkerError when missing or unreadable)."""
    p = state_path(out)
    if not p.exists():
        raise MemoryTalkerError(f"--resume: no training state at {p}")
    try:
        return torch.load(p, map_location="cpu", weights_only=True)   # tensors only: no code runs
    except Exception as err:  # noqa: BLE001 - a cut-off or foreign file
        raise MemoryTalkerError(f"--resume: {p} is not a readable training state "
                                f"({type(err).__name__}); start without --resume") from None


def restore_rng(state: dict[str, Any], batch_rng: random.Random) -> None:
    """The random states of a ``state.pt`` (one written before they were kept: left as they are)."""
    rng = state.get("rng")
    if not isinstance(rng, dict):
        log.warning("the training state has no random states (an older state.pt): the resumed "
                    "run's batch order and dropout differ from an uninterrupted one")
        return
    random.setstate(rng["python"])
    batch_rng.setstate(rng["batches"])
    torch.set_rng_state(rng["torch"])
    name, keys, pos, has_gauss, gauss = rng["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, gauss))


def trim_log(path: Path, start_epoch: int) -> None:
    """Drop the lines of epochs >= ``start_epoch`` (logged, then interrupted before the state
    was saved) from ``log.jsonl``: the resumed run logs them again."""
    if not path.is_file():
        return
    lines = path.read_text().splitlines()
    keep = [ln for ln in lines if ln.strip() and json.loads(ln).get("epoch", -1) < start_epoch]
    if len(keep) != len(lines):
        with atomic_output(path) as tmp:
            tmp.write_text("".join(ln + "\n" for ln in keep))


@dataclass
class StageFolder:
    """What one stage writes into ``path`` (rank 0 only): checkpoints of ``model`` with the
    mesh (``template`` (V, 3) float32 m, ``triangles`` (F, 3) int or None) and ``info`` (the
    run's facts: stage, data, seed, configs, backbone; ``started``: ``time.perf_counter()`` at
    the stage's start), the log lines and the training state."""

    path: Path
    model: MemoryTalker
    template: np.ndarray
    triangles: np.ndarray | None
    info: dict[str, Any]
    started: float

    @property
    def log_path(self) -> Path:
        return self.path / "log.jsonl"

    def checkpoint(self, name: str, info: dict[str, Any]) -> None:
        """``NAME.safetensors`` ("best" or "last") with ``info`` (the epoch's facts)."""
        save_checkpoint(self.path / f"{name}.safetensors", self.model, self.template, self.triangles, info)

    def log(self, record: dict[str, Any]) -> None:
        """One line of ``log.jsonl``: the epoch's record."""
        with open(self.log_path, "a") as f:
            f.write(json.dumps(record) + "\n")

    def save_state(self, optimizer: torch.optim.Optimizer, epoch: int, best: float,
                   batch_rng: random.Random) -> None:
        save_state(self.path, optimizer, epoch, best, self.model, batch_rng)
