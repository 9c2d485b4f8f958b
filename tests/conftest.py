"""Fixtures and settings shared by the whole suite.

numba's on-disk cache: librosa (a test-only reference here: mel filters, YIN) compiles numba
kernels into ``site-packages/librosa/**/__pycache__`` by default, a cache that processes
compiling at the same time can corrupt so that every later call segfaults. The suite points
numba at a folder of its own, made fresh for each run, before anything imports numba; the
project itself never uses numba. The user cache (``MEMORYTALKER_CACHE``: feature caches,
imported checkpoints) and data (``MEMORYTALKER_DATA``: recorded takes) are a fresh folder too.
"""

from __future__ import annotations

import os
import shutil
import tempfile

_NUMBA_DIR = None
if "NUMBA_CACHE_DIR" not in os.environ:
    _NUMBA_DIR = tempfile.mkdtemp(prefix="memorytalker-tests-numba-")
    os.environ["NUMBA_CACHE_DIR"] = _NUMBA_DIR
# the user cache (feature caches, imported checkpoints): a fresh folder, never the user's own
_CACHE_DIR = tempfile.mkdtemp(prefix="memorytalker-tests-cache-")
os.environ["MEMORYTALKER_CACHE"] = _CACHE_DIR
os.environ["MEMORYTALKER_DATA"] = os.path.join(_CACHE_DIR, "data")   # recorded takes

def pytest_unconfigure(config):
    if _NUMBA_DIR is not None:
        shutil.rmtree(_NUMBA_DIR, ignore_errors=True)
    shutil.rmtree(_CACHE_DIR, ignore_errors=True)
