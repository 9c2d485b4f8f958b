"""The training loop of a stage: :func:`fit` runs an objective over an epoch plan.

It does not know which stage it runs: the objective (``forward(batch) -> (loss, {name:
float})``, :mod:`memorytalker.training.objectives`), the plan
(:class:`~memorytalker.training.plans.EpochPlan`), the validation and the folder it writes
(:class:`~memorytalker.training.run_folder.StageFolder`) say that. Per epoch: the learning
rate (:func:`learning_rate`), one optimizer step per batch, each weighted term's share of the
gradient on the first batch (:func:`gradient_shares`), then on rank 0 the validation, the
checkpoints, one ``log.jsonl`` line, ``state.pt`` and the report's line.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from typing import Any, cast

import torch
from torch import nn

from memorytalker.config import TrainConfig
from memorytalker.training.distributed import Dist
from memorytalker.training.plans import EpochPlan
from memorytalker.training.report import EpochReport
from memorytalker.training.run_folder import StageFolder
from memorytalker.utils.progress import Progress

__all__ = ["fit", "gradient_shares", "learning_rate"]

log = logging.getLogger(__name__)


def learning_rate(tc: TrainConfig, epoch: int) -> float:
    """The learning rate of ``epoch``: ``tc.lr`` throughout (``lr_schedule = "constant"``, the
    release's Adam) or a cosine decay to 5 % of it over the stage's epochs."""
    if tc.lr_schedule == "constant":
        return tc.lr
    return tc.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * epoch / max(tc.epochs, 1))))


def gradient_shares(terms: dict[str, torch.Tensor], params: Sequence[torch.Tensor]) -> dict[str, float]:
    """Each weighted loss term's share of the gradient: ``||grad term|| / sum_k ||grad term_k||``
    over the trainable parameters (the graph is kept for the step's own backward)."""
    norms = {}
    for name, value in terms.items():
        if not value.requires_grad:
            continue
        grads = torch.autograd.grad(value, params, retain_graph=True, allow_unused=True)
        square = cast(torch.Tensor, sum((g.double() ** 2).sum() for g in grads if g is not None))
        norms[name] = float(torch.sqrt(square))
    total = sum(norms.values()) or 1.0
    return {name: round(v / total, 6) for name, v in norms.items()}


def fit(objective: nn.Module, plan: EpochPlan, optimizer: torch.optim.Optimizer, *, tc: TrainConfig,
        params: Sequence[torch.Tensor], first_epoch: int, best: float,
        validate: Callable[[], dict[str, float]], folder: StageFolder, dist_info: Dist,
        report: EpochReport, progress: Progress, on_improved: Callable[[], None] | None = None) -> float:
    """Epochs ``first_epoch .. tc.epochs - 1`` of one stage; returns the best validation MSE.

    Args:
        objective: ``objective(batch) -> (loss, {name: float})`` (DDP-wrapped or not); its
            module's ``last_terms`` give the gradient shares.
        plan: the epochs' batches; ``plan.rng`` goes into ``state.pt``.
        optimizer: over ``params``, the trainable parameters (clipped to ``tc.grad_clip``).
        best: the best validation MSE so far (``inf``, or a resumed run's).
        validate: ``() -> {"val_mse": m^2, ...}`` on rank 0; a lower ``val_mse`` is an
            improvement: ``on_improved()``, then ``best.safetensors``.
        folder: where rank 0 writes the checkpoints, the log line and the state.
        report: the epoch's line; ``progress``: advanced once per epoch.
    """
    for epoch in range(first_epoch, tc.epochs):
        t_epoch = time.perf_counter()
        for group in optimizer.param_groups:
            group["lr"] = learning_rate(tc, epoch)
        sums: dict[str, float] = {}
        shares: dict[str, float] = {}
        steps = 0
        for batch in plan.epoch(epoch):
            loss, parts = objective(batch)
            if steps == 0 and dist_info.main:  # once per epoch: each term's share of the gradient
                inner = getattr(objective, "module", objective)   # DDP holds the objective as .module
                shares = gradient_shares(cast(dict[str, torch.Tensor], inner.last_terms), params)
            optimizer.zero_grad()
            loss.backward()
            if tc.grad_clip:
                torch.nn.utils.clip_grad_norm_(params, tc.grad_clip)
            optimizer.step()
            for kk, vv in parts.items():
                sums[kk] = sums.get(kk, 0.0) + float(vv)
            steps += 1
        record: dict[str, Any] = {"epoch": epoch, **{kk: dist_info.mean(vv / max(steps, 1)) for kk, vv in sums.items()},
                                  "seconds": time.perf_counter() - t_epoch}
        if dist_info.main and steps:
            record["grad_share"] = shares
        if dist_info.main:
            record.update(validate())
            improved = record["val_mse"] < best
            if improved:
                best = record["val_mse"]
            info_now = {**folder.info, "epoch": epoch, "best_val_mse": best, "val": record,
                        "train_seconds": time.perf_counter() - folder.started}
            if improved and on_improved is not None:
                on_improved()
            if improved:
                folder.checkpoint("best", info_now)
            if (epoch + 1) % tc.checkpoint_every == 0 or epoch + 1 == tc.epochs:
                folder.checkpoint("last", info_now)
            folder.log(record)
            folder.save_state(optimizer, epoch, best, plan.rng)   # every epoch: resumable
            report.epoch(epoch, record, improved=improved)
            log.debug("stage %d epoch %d: %s", report.stage, epoch, record)
        dist_info.barrier()
        progress.advance()
    return best
