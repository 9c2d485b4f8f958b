"""Training under ``torchrun --nproc_per_node N``: this process's rank in the group
(:class:`Dist`), its device, and the DistributedDataParallel wrapping of an objective.

One process (``WORLD_SIZE`` unset or 1) is a group of one: :class:`Dist` then does nothing
and :func:`wrap` returns the objective as it is.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel

from memorytalker.utils.device import resolve_device

__all__ = ["Dist", "init_distributed", "device_for", "wrap"]


@dataclass
class Dist:
    """This process's place in the group: rank 0 (``main``) validates, logs and writes."""

    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0

    def barrier(self) -> None:
        if self.world > 1:
            dist.barrier()

    def mean(self, value: float) -> float:
        """``value`` averaged over the ranks (itself in a group of one)."""
        if self.world == 1:
            return value
        t = torch.tensor([value], dtype=torch.float64)
        dist.all_reduce(t)
        return float(t.item()) / self.world


def init_distributed(device: str | None = None) -> Dist:
    """Join the ``torchrun`` process group (NCCL when training on GPUs, gloo on CPU)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Dist()
    backend = "nccl" if resolve_device(device).type == "cuda" else "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend)
    return Dist(dist.get_rank(), dist.get_world_size())


def device_for(dist_info: Dist, device: str | None = None) -> torch.device:
    """This rank's device: ``cuda:LOCAL_RANK`` for ``--device cuda`` (or none given and a GPU
    present), else the CPU."""
    dev = resolve_device(device)
    if dev.type == "cuda":
        dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(dev)
    return dev


def wrap(module: nn.Module, dist_info: Dist) -> nn.Module:
    """``module`` in DistributedDataParallel when the group has more than one rank."""
    if dist_info.world <= 1:
        return module
    return DistributedDataParallel(module, find_unused_parameters=True)
