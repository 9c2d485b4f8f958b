"""The bundled phone recogniser: the default checkpoint's content head, a frame-level phone
classifier (slot k = phone k of :data:`memorytalker.phonetics.phones.PHONES`).

It gives any clip phones to read when its model's slots have no phone meaning (a
motion-trained head, a release model): the slot inspector's phones of a slot
(:mod:`memorytalker.studio.inspection`) and the lip-sync check's phones when there is no
alignment (:mod:`memorytalker.evaluation.lipsync`). Recognised phones, not ground truth.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from memorytalker.errors import CheckpointError
from memorytalker.model.inference import Engine
from memorytalker.phonetics.phones import PHONES

__all__ = ["phone_recogniser", "recognised_phones"]


@lru_cache(maxsize=1)
def phone_recogniser() -> Engine:
    """The bundled default checkpoint's Engine, whose content head is a frame-level phone
    recogniser (slot k = phone k of :data:`memorytalker.phonetics.phones.PHONES`). CheckpointError
    when the bundled checkpoint is missing or its head is not a phone head."""
    engine = Engine.from_checkpoint(None)
    if engine.config.head != "phone" or list(engine.config.slot_labels or []) != list(PHONES):
        raise CheckpointError("the bundled checkpoint's content head is not the phone recogniser")
    return engine


def recognised_phones(wav: np.ndarray, n_frames: int, fps: float, recogniser: Any = None) -> np.ndarray:
    """(T,) int64 phone index per mesh frame of a clip, recognised by the bundled phone
    recogniser (:func:`phone_recogniser`: the default checkpoint's content head, arg-max per
    frame) on the same audio. Frame ``t`` takes the recogniser's frame under its centre
    ``(t + 0.5) / fps``, so models at another frame rate (BIWI's 25 fps) line up in time.

    These are recognised phones, not ground truth; they let
    :func:`memorytalker.studio.inspection.phones_for_slot` say which phones a slot fires on for
    models whose slots have no phone meaning (the release's).
    """
    engine = recogniser if recogniser is not None else phone_recogniser()
    clip = engine.encode(np.asarray(wav, dtype=np.float32))
    labels = clip.content.logits[0].argmax(-1).cpu().numpy().astype(np.int64)
    idx = np.floor((np.arange(int(n_frames)) + 0.5) / float(fps) * float(engine.config.fps)).astype(np.int64)
    return labels[np.clip(idx, 0, labels.size - 1)]
