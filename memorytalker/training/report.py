"""What training says per epoch: one readable line, "epoch k/N", every loss term by name, the
time per epoch and an ETA, for the terminal and for logs that are not a terminal.

    stage 1 epoch 3/20: total 1.21e-02 | align 3.1e-03  vertex 8.8e-03 | val_mse 2.05e-03 (best)
        val_lve 4.1e-05 | 12.4 s/epoch, ETA 3 min 31 s

(one line). On a terminal the line is written above the tqdm bar (whose postfix shows the
last loss); without a terminal (a log file, CI: tqdm shows no bar) or with ``--no-progress``
it goes to the log (INFO, stderr), one line per epoch. ``log.jsonl`` keeps the raw record of
every epoch.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from typing import Any

from memorytalker.utils.progress import Progress

__all__ = ["EpochReport", "format_duration", "epoch_line"]

log = logging.getLogger(__name__)

_NOT_TERMS = ("epoch", "seconds", "grad_share")


def format_duration(seconds: float) -> str:
    """``"42 s"``, ``"3 min 31 s"``, ``"2 h 05 min"`` (``"?"`` when not finite)."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {(s % 3600) // 60:02d} min"


def _num(v: Any) -> str:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return str(v)
    return f"{x:.3g}" if 1e-3 <= abs(x) < 1e4 or x == 0 else f"{x:.2e}"


def epoch_line(stage: int, epoch: int, n_epochs: int, record: Mapping[str, Any], *,
               improved: bool, seconds: float, eta_s: float) -> str:
    """The line of one epoch (``epoch`` from 0; shown from 1 as "epoch k/N"): the total loss,
    the other training terms by name (sorted), the validation terms (``val_*``; "(best)" when
    ``improved``), the epoch's wall time and the ETA of the stage."""
    train = {k: v for k, v in record.items() if k not in _NOT_TERMS and not k.startswith("val_")}
    val = {k: v for k, v in record.items() if k.startswith("val_")}
    parts = []
    if "total" in train:
        parts.append(f"total {_num(train.pop('total'))}")
    if train:
        parts.append("  ".join(f"{k} {_num(v)}" for k, v in sorted(train.items())))
    if val:
        items = [f"{k} {_num(v)}" + (" (best)" if k == "val_mse" and improved else "")
                 for k, v in sorted(val.items(), key=lambda kv: (kv[0] != "val_mse", kv[0]))]
        parts.append("  ".join(items))
    parts.append(f"{seconds:.1f} s/epoch, ETA {format_duration(eta_s)}")
    return f"stage {stage} epoch {epoch + 1}/{n_epochs}: " + " | ".join(parts)


class EpochReport:
    """Reports the epochs ``first_epoch .. n_epochs - 1`` of one stage.

    Args:
        stage: 1 or 2; n_epochs: the stage's epochs (``epoch k/N`` counts to it);
        first_epoch: where this run starts (a resumed run: the ETA counts from there).
        progress: the stage's Progress (a tqdm bar, or a NullProgress: lines only).
        clock: ``() -> seconds`` (tests pass their own).
    """

    def __init__(self, stage: int, n_epochs: int, *, first_epoch: int = 0,
                 progress: Progress | None = None, clock=time.perf_counter) -> None:
        self.stage, self.n_epochs, self.first_epoch = int(stage), int(n_epochs), int(first_epoch)
        self.progress = progress
        self.clock = clock
        self._t0 = self._last = clock()
        self.lines: list[str] = []

    def epoch(self, epoch: int, record: Mapping[str, Any], *, improved: bool) -> str:
        """Report epoch ``epoch`` (its ``log.jsonl`` record); returns the line."""
        now = self.clock()
        seconds, self._last = now - self._last, now
        done = epoch + 1 - self.first_epoch
        per = (now - self._t0) / max(done, 1)
        line = epoch_line(self.stage, epoch, self.n_epochs, record, improved=improved,
                          seconds=seconds, eta_s=per * (self.n_epochs - epoch - 1))
        self.lines.append(line)
        if self.progress is None or not self.progress.write(line):
            log.info("%s", line)
        if self.progress is not None:
            loss = record.get("total")
            self.progress.note(f"loss {_num(loss)}, val {_num(record.get('val_mse'))}"
                               if loss is not None else f"val {_num(record.get('val_mse'))}")
        return line
