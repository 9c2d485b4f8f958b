"""memorytalker.utils.heap: freed large buffers leave the process (glibc)."""

from __future__ import annotations

import subprocess
import sys

import pytest

SCRIPT = r"""
import sys
import numpy as np
from memorytalker.utils.heap import return_large_frees_to_os

def rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024

if sys.argv[1] == "on":
    assert return_large_frees_to_os()
big = np.ones(24 << 20, np.uint8); del big          # a large free: glibc raises its threshold
base = rss_mb()
blocks, pins = [], []
for _ in range(24):                                  # 24 x 4 MiB, each pinned by a small block
    blocks.append(np.ones(4 << 20, np.uint8))
    pins.append(np.ones(64 << 10, np.uint8))
del blocks
print(rss_mb() - base)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_freed_blocks_are_returned_to_the_os():
    def kept(mode: str) -> float:
        out = subprocess.run([sys.executable, "-c", SCRIPT, mode], capture_output=True,
                             text=True, check=True)
        return float(out.stdout.strip().splitlines()[-1])

    off, on = kept("off"), kept("on")
    assert off > 60, f"control: without the policy glibc keeps the freed 96 MiB ({off:.0f} MB)"
    assert on < 15, f"with the policy the freed blocks leave the process ({on:.0f} MB kept)"
