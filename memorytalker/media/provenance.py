"""Provenance: the ``run.json`` sidecar that lets a figure be re-made, and what goes in it.

:func:`run_record` (one run: checkpoint and audio SHA-256s, overrides, fps, command, outputs)
and :func:`pane_record` (one pane of a side-by-side export) are the one builder of the CLI
and the studio; :func:`write_run_json` writes the document (atomically,
:func:`~memorytalker.utils.files.atomic_output`); :func:`overrides_dict` is how run.json and
the internals ``.npz`` record the overrides. A SHA-256 of audio is of the file's bytes (what
``sha256sum`` prints), None for audio that has no file.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import os
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from memorytalker import __version__
from memorytalker.errors import ExportError
from memorytalker.utils.files import atomic_output, sha256_file

if TYPE_CHECKING:  # pragma: no cover
    from memorytalker.model.inference import Engine, Overrides

    #: What run.json records as the overrides: an Overrides (what its decode applied), a
    #: mapping of them, or None (none known: a ground truth).
    OverridesLike = Overrides | Mapping[str, Any] | None

__all__ = ["overrides_dict", "git_revision", "run_record", "pane_record", "write_run_json"]


def overrides_dict(overrides: object) -> dict[str, Any] | None:
    """``overrides`` (an Overrides, another dataclass, a mapping or None) as JSON-ready data."""
    if overrides is None:
        return None
    if hasattr(overrides, "applied"):      # recorded: what the decode applied
        overrides = overrides.applied()
    if hasattr(overrides, "to_dict"):
        return overrides.to_dict()
    if dataclasses.is_dataclass(overrides) and not isinstance(overrides, type):
        return dataclasses.asdict(overrides)
    if isinstance(overrides, Mapping):
        return dict(overrides)
    raise ExportError(f"overrides must be an Overrides or a mapping, got {type(overrides)}")




def git_revision(directory: str | os.PathLike | None = None) -> str | None:
    """``git rev-parse HEAD`` of the source tree (None when not a git checkout / no git)."""
    cwd = Path(directory) if directory else Path(__file__).resolve().parent
    try:
        proc = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True,
                              text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    rev = proc.stdout.strip()
    if proc.returncode != 0 or len(rev) < 7:
        return None
    return rev


def run_record(*, engine: Engine | None, audio_paths: Sequence[str | os.PathLike | None],
               overrides: OverridesLike, fps: float, command: str, outputs: Sequence[str | os.PathLike],
               template_path: str | os.PathLike | None = None, **extra: Any) -> dict[str, Any]:
    """The keyword arguments of :func:`write_run_json` for one run: the one provenance builder
    of the CLI and the studio.

    ``audio_sha256`` is the SHA-256 of each audio *file's bytes* (what ``sha256sum`` prints),
    None for audio that has no file (in-memory samples); one clip gives a string, several a
    list (as ``extra["audio"]``). ``extra`` also gets the command, the checkpoint and template
    paths, the outputs and every keyword of ``extra``.
    """
    hashes = [_audio_sha256(p) for p in audio_paths]
    names = [None if p is None else str(p) for p in audio_paths]
    ckpt = getattr(engine, "checkpoint_path", None)
    return {"checkpoint_sha256": getattr(engine, "checkpoint_sha256", None),
            "audio_sha256": hashes[0] if len(hashes) == 1 else hashes,
            "overrides": overrides, "fps": float(fps),
            "extra": {"command": command, "audio": names[0] if len(names) == 1 else names,
                      "checkpoint": None if ckpt is None else str(ckpt),
                      "template": None if template_path is None else str(template_path),
                      "outputs": [str(o) for o in outputs], **extra}}


def _audio_sha256(path: str | os.PathLike | None) -> str | None:
    """SHA-256 of an audio file's bytes; None for audio that has no file."""
    return sha256_file(path) if path is not None and Path(path).is_file() else None


def pane_record(*, name: str, kind: str, engine: Engine | None, audio_path: str | os.PathLike | None,
                overrides: OverridesLike, template_path: str | os.PathLike | None = None) -> dict[str, Any]:
    """What ``run.json`` says of one pane of a side-by-side export (``extra["panes"]``; the
    CLI and the studio's comparison export both build it here, beside :func:`run_record`):
    name, kind, audio path and ``audio_sha256`` (of the file's bytes, None without a file),
    the checkpoint path and ``checkpoint_sha256`` of the ``engine`` that made it (None for
    ground truth), the template path and the overrides."""
    ckpt = getattr(engine, "checkpoint_path", None)
    return {"name": str(name), "kind": str(kind),
            "audio": None if audio_path is None else str(audio_path),
            "audio_sha256": _audio_sha256(audio_path),
            "checkpoint": None if ckpt is None else str(ckpt),
            "checkpoint_sha256": getattr(engine, "checkpoint_sha256", None),
            "template": None if template_path is None else str(template_path),
            "overrides": overrides_dict(overrides)}


def write_run_json(path: str | os.PathLike, *, checkpoint_sha256: str | None,
                   audio_sha256: str | Sequence[str] | None, overrides: OverridesLike, fps: float,
                   extra: Mapping[str, Any] | None = None) -> Path:
    """Write the ``run.json`` sidecar that lets a figure be re-made.

    Fields: format, memorytalker_version, git_revision (or null), created (UTC ISO 8601),
    checkpoint_sha256, audio_sha256, overrides, fps, extra (free-form mapping).
    """
    doc = {
        "format": "memorytalker-run",
        "format_version": 1,
        "memorytalker_version": __version__,
        "git_revision": git_revision(),
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "checkpoint_sha256": checkpoint_sha256,
        "audio_sha256": (list(audio_sha256) if isinstance(audio_sha256, (list, tuple))
                         else audio_sha256),
        "overrides": overrides_dict(overrides),
        "fps": float(fps),
        "extra": dict(extra or {}),
    }
    try:
        text = json.dumps(doc, indent=2, sort_keys=False, default=_json_default)
    except TypeError as err:
        raise ExportError(f"run.json: a value cannot be written as JSON ({err})") from err
    dest = Path(path)
    with atomic_output(dest) as tmp:
        tmp.write_text(text + "\n", encoding="utf-8")
    return dest


def _json_default(obj: Any) -> Any:
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if dataclasses.is_dataclass(obj):
        return overrides_dict(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")
