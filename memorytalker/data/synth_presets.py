"""The size of the synthetic corpus (:mod:`memorytalker.data.synth`): how many speakers, how many
sentences each training speaker says, and the ``data synth --preset`` table.

Plain constants (no numpy), so that ``memorytalker data synth --help`` shows them without
loading the generator.
"""

from __future__ import annotations

from typing import Any

__all__ = ["DEFAULT_SPEAKERS", "SENTENCES_PER_TRAIN_SPEAKER", "PRESETS"]

DEFAULT_SPEAKERS = 105
SENTENCES_PER_TRAIN_SPEAKER = 9

PRESETS: dict[str, dict[str, Any]] = {
    "default": {"speakers": DEFAULT_SPEAKERS, "sentences": None},
    "smoke": {"speakers": 4, "sentences": "1-3,61-62"},
}
"""``data synth --preset``: ``smoke`` is the smallest corpus both training stages run on
(2 train speakers x 3 sentences, 1 val and 1 test speaker x 2 sentences; see
``scripts/smoke_train.sh``); ``sentences`` is a ``--sentences`` range text (None: all)."""
