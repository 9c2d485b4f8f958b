"""Fixtures and settings shared by the whole suite.

numba's on-disk cache: librosa (a test-only reference here: mel filters, YIN) compiles numba
kernels into ``site-packages/librosa/**/__pycache__`` by default, a cache that processes
compiling at the same time can corrupt so that every later call segfaults. The suite points
numba at a folder of its own, made fresh for each run, before anything imports numba; the
project itself never uses numba. The user cache (``MEMORYTALKER_CACHE``: feature caches,
imported checkpoints) and data (``MEMORYTALKER_DATA``: recorded takes) are a fresh folder too.

The fixtures every module may ask for: ``face`` (the bundled head asset), ``tiny_ckpt`` (a tiny
real checkpoint on the bundled head), ``gl`` (offscreen rendering, else the test is skipped);
each module gets its own (module scope). Plain helpers (test audio, paths, ...) are in
``tests/helpers.py``; the studio's fixtures in ``tests/gui/conftest.py``.
"""

from __future__ import annotations

import os
import shutil
import tempfile

import pytest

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


@pytest.fixture(scope="module")
def face():
    """The bundled head asset (``memorytalker.media.face.FaceAsset``; its arrays are read-only)."""
    from memorytalker.media.face import load_face_asset

    return load_face_asset()


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    """The path of a tiny real checkpoint on the bundled head (``memorytalker.testing.tiny_checkpoint``)."""
    from memorytalker.testing import tiny_checkpoint

    return tiny_checkpoint(tmp_path_factory.mktemp("tiny"))


@pytest.fixture(scope="module")
def gl():
    """Offscreen rendering (VTK): made available if it can be, else the test is skipped."""
    from memorytalker.errors import ExportError
    from memorytalker.media import render

    try:
        render.ensure_offscreen_rendering()
    except ExportError as err:
        pytest.skip(f"offscreen rendering unavailable here: {err}")
    return True
