"""Where the bundled assets live (``assets/`` beside the package, or ``$MEMORYTALKER_ASSETS``)."""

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
