"""The studio's persisted settings: every key, its default and its check, in one table.

The settings file is an INI file anyone can edit (or a crash can truncate). Nothing read from
it reaches Qt or the session unchecked: :func:`read_setting` returns the stored value only when
it passes its key's check (the right type, a finite number in range, a known camera preset, an
existing folder), else the default, with one log line naming the key, the bad value and the
fallback. ``[window] state=garbage`` used to crash the studio on every launch
(``restoreState`` got a str); ``transport/av_offset_ms=nan`` froze playback.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from PySide6.QtCore import QByteArray, QSettings

from memorytalker.media.render import CAMERA_PRESETS
from memorytalker.studio.transport import AV_OFFSET_LIMIT_MS

log = logging.getLogger(__name__)

__all__ = ["SETTINGS", "read_setting", "folder_setting"]


class _Invalid(ValueError):
    """A stored value that fails its key's check (the message says why)."""


def _bytes(v: Any) -> QByteArray:
    if isinstance(v, QByteArray) and not v.isEmpty():
        return v
    raise _Invalid("not a saved Qt window layout")


def _bool(v: Any) -> bool:
    if isinstance(v, bool):
        return v
    text = str(v).strip().lower()
    if text in ("true", "1", "yes", "on"):
        return True
    if text in ("false", "0", "no", "off"):
        return False
    raise _Invalid("not true/false")


def _offset(v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise _Invalid("not a number") from None
    if not math.isfinite(x) or abs(x) > AV_OFFSET_LIMIT_MS:
        raise _Invalid(f"not a finite number of ms within +-{AV_OFFSET_LIMIT_MS:g}")
    return x


def _camera(v: Any) -> str:
    if isinstance(v, str) and v in CAMERA_PRESETS:
        return v
    raise _Invalid(f"not a camera preset ({', '.join(CAMERA_PRESETS)})")


def _folder(v: Any) -> str:
    if isinstance(v, str) and v and Path(v).is_dir():
        return v
    raise _Invalid("not an existing folder")


def _paths(v: Any) -> list[str]:
    items = [v] if isinstance(v, str) else v
    if not isinstance(items, (list, tuple)) or not all(isinstance(x, str) and Path(x).is_absolute()
                                                        for x in items if x):
        raise _Invalid("not a list of absolute file paths")
    return [x for x in items if x][:32]


#: key -> (default, check). ``folders/<kind>`` keys all use the folder check.
SETTINGS: dict[str, tuple[Any, Callable[[Any], Any]]] = {
    "window/geometry": (None, _bytes),
    "window/state": (None, _bytes),
    "transport/loop": (False, _bool),
    "transport/every_frame": (False, _bool),
    "transport/av_offset_ms": (0.0, _offset),
    "view/camera": ("front", _camera),
    "view/mel": (False, _bool),
    "view/displacement": (False, _bool),
    "view/lightkit": (False, _bool),
    "recent": ([], _paths),
}


def read_setting(settings: QSettings, key: str, default: Any = None) -> Any:
    """The stored value of ``key`` if it passes its check, else the default (``default`` or
    the table's), with a warning naming the key, the bad value and what is used instead."""
    table_default, check = SETTINGS.get(key, (None, _folder if key.startswith("folders/") else None))
    fallback = table_default if default is None else default
    if check is None:
        raise KeyError(f"{key!r} is not a studio setting (add it to memorytalker_studio.settings.SETTINGS)")
    if not settings.contains(key):
        return fallback
    try:
        raw = settings.value(key)
    except Exception as err:  # noqa: BLE001 - an unreadable INI entry
        log.warning("settings: %s cannot be read (%s); using %r", key, err, fallback)
        return fallback
    try:
        return check(raw)
    except _Invalid as why:
        shown = raw if not isinstance(raw, QByteArray) else f"<{raw.size()} bytes>"
        log.warning("settings file %s: %s = %r is %s; using %r", settings.fileName(), key,
                    shown, why, fallback)
        return fallback


def folder_setting(settings: QSettings, kind: str) -> str:
    """The last folder used for ``kind`` files (audio, checkpoint, export...), or home."""
    return read_setting(settings, f"folders/{kind}", str(Path.home()))
