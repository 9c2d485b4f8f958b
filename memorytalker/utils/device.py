"""The compute device every command takes (``--device cpu|cuda``), checked once, in one place."""

from __future__ import annotations

import argparse

from memorytalker.errors import MemoryTalkerError

DEVICES = ("cpu", "cuda")


def resolve_device(name: str | None = None):
    """``"cpu"`` | ``"cuda"`` | None (a CUDA GPU when there is one, else the CPU) -> torch.device.

    Raises MemoryTalkerError for an unknown name or ``cuda`` without a usable GPU.
    """
    import torch

    if name is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name not in DEVICES:
        raise MemoryTalkerError(f"--device {name!r}: choose one of {', '.join(DEVICES)}")
    if name == "cuda" and not torch.cuda.is_available():
        build = f"CUDA {torch.version.cuda}" if torch.version.cuda else "a CPU-only build"
        raise MemoryTalkerError(f"--device cuda: no CUDA GPU is available (torch {torch.__version__}, {build})")
    return torch.device(name)


def add_device_argument(p: argparse.ArgumentParser, default_help: str = "a GPU when there is one") -> None:
    p.add_argument("--device", choices=DEVICES, help=f"compute device (default: {default_help})")
