"""Choosing files in the studio: file-dialog filters built from the core's suffix lists (one
place each), and the path field with its "..." browse button."""

from __future__ import annotations

from PySide6.QtWidgets import QHBoxLayout, QPushButton

from memorytalker.data.alignment import SIDECAR_SUFFIXES
from memorytalker.media.audio import AUDIO_SUFFIXES
from memorytalker.media.face import TEMPLATE_SUFFIXES
from memorytalker.media.video import VIDEO_SUFFIXES
from memorytalker.model.checkpoint import CHECKPOINT_SUFFIX
from memorytalker.model.release_import import RELEASE_SUFFIX

__all__ = ["AUDIO_FILTER", "CHECKPOINT_FILTER", "TEMPLATE_FILTER", "VIDEO_FILTER", "ALIGNMENT_FILTER",
           "path_row"]


def _filter(title: str, suffixes: tuple[str, ...], *, any_file: bool = True) -> str:
    pattern = " ".join(f"*{s}" for s in suffixes)
    return f"{title} ({pattern})" + (";;All files (*)" if any_file else "")


AUDIO_FILTER = _filter("Audio", AUDIO_SUFFIXES)
CHECKPOINT_FILTER = _filter("Checkpoints (project, or the release code's .pth)", (CHECKPOINT_SUFFIX, RELEASE_SUFFIX))
TEMPLATE_FILTER = _filter("Templates", TEMPLATE_SUFFIXES)
VIDEO_FILTER = _filter("Video", VIDEO_SUFFIXES, any_file=False)
ALIGNMENT_FILTER = _filter("Phone alignments (phones.json, TextGrid, label files)",
                           SIDECAR_SUFFIXES + (".json", ".txt"))


def path_row(edit, on_browse, *extra):
    """A row (``QHBoxLayout``) of the path field ``edit`` (stretching), a "..." button that
    calls ``on_browse`` and the widgets ``extra`` after them."""
    row = QHBoxLayout()
    browse = QPushButton("...", edit.parentWidget())
    browse.clicked.connect(on_browse)
    row.addWidget(edit, 1)
    row.addWidget(browse)
    for w in extra:
        row.addWidget(w)
    return row
