"""Where the bundled assets live (``assets/`` beside the package, or ``$MEMORYTALKER_ASSETS``),
the user cache (``$MEMORYTALKER_CACHE``, else ``$XDG_CACHE_HOME/memorytalker``, else
``~/.cache/memorytalker``) and the user data (recorded takes: ``$MEMORYTALKER_DATA``, else
``$XDG_DATA_HOME/memorytalker``, else ``~/.local/share/memorytalker``)."""

from __future__ import annotations

import os
from pathlib import Path


def assets_dir() -> Path:
    """The folder with ``face/``, ``checkpoints/`` and ``audio/``."""
    env = os.environ.get("MEMORYTALKER_ASSETS")
    if env:
        return Path(env)
    return Path(__file__).resolve().parent.parent / "assets"


def default_face_asset() -> Path:
    return assets_dir() / "face" / "head.npz"


def default_checkpoint() -> Path:
    return assets_dir() / "checkpoints" / "default.safetensors"


def sample_audio() -> Path:
    return assets_dir() / "audio" / "sample.wav"


def cache_dir() -> Path:
    """The user cache folder (not created here)."""
    env = os.environ.get("MEMORYTALKER_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "memorytalker"


def data_dir() -> Path:
    """The user data folder (``$MEMORYTALKER_DATA``, else ``$XDG_DATA_HOME/memorytalker``,
    else ``~/.local/share/memorytalker``; not created here): what the studio makes and the
    user keeps, such as recorded takes."""
    env = os.environ.get("MEMORYTALKER_DATA")
    if env:
        return Path(env)
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "memorytalker"


def takes_dir() -> Path:
    """Where *Record Take* saves its takes (WAV)."""
    return data_dir() / "takes"


def imported_checkpoint(stem: str, key: str) -> Path:
    """Where a converted release checkpoint (``import_release_cached``) is kept."""
    return cache_dir() / "imported" / f"{stem}-{key[:16]}.safetensors"
