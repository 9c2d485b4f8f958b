"""The compute device every command takes (``--device cpu|cuda``), checked once, in one place.

torch is imported inside the functions that use it: :func:`add_device_argument` serves the
CLI's parser (through :mod:`memorytalker.model.decode_options`), which must not load torch.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from typing import TYPE_CHECKING

from memorytalker.errors import MemoryTalkerError

if TYPE_CHECKING:
    import torch

DEVICES = ("cpu", "cuda")


def resolve_device(name: str | None = None) -> torch.device:
    """``"cpu"`` | ``"cuda"`` | None (a CUDA GPU when there is one, else the CPU) -> torch.device.

    Raises MemoryTalkerError for an unknown name or ``cuda`` without a usable GPU.
    """
    import torch  # lazy: see the module docstring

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


#: Intra-op threads of torch in the studio's worker threads and GUI thread. The studio runs
#: jobs side by side (decode, prefetch, encode) next to the GUI's rendering; torch's own
#: OpenMP threads on top of that oversubscribe a small machine, and on cores shared with other
#: work their spin-waits make each op wait for a descheduled thread (measured on 2 shared
#: cores: a 10-minute clip's decode at the playhead 0.92 s with 2 threads, 0.08 s with 1; a
#: 70 s encode 14.8 s vs 3.5 s).
STUDIO_TORCH_THREADS = 1


#: Intra-op threads of the engine's small-op stages (style encoder, decoder, vertex head): their
#: ops take 0.1-10 ms, where OpenMP's fork/join costs more than a second thread gives, and on
#: shared cores each op waits for a descheduled thread (measured on 2 cores at load 7, the
#: release model's style encoder of a 10 s clip: 2.2 s wall with 2 threads, 0.07 s with 1).
SMALL_OP_THREADS = 1


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with at most ``n`` intra-op torch threads (the calling thread's setting),
    restoring the previous count after it."""
    import torch  # lazy: see the module docstring

    before = torch.get_num_threads()
    if before <= n:
        yield
        return
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(before)


def limit_torch_threads(n: int = STUDIO_TORCH_THREADS) -> None:
    """Run torch ops issued from the calling thread with ``n`` intra-op threads (an OpenMP
    setting of that thread only; other threads keep theirs)."""
    import torch  # lazy: see the module docstring

    if torch.get_num_threads() != int(n):
        torch.set_num_threads(int(n))
