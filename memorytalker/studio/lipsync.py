"""The studio's lip-sync check of the session's clip (Qt-free): its phones, its lip gap, and
the bilabials that did not close and open vowels that did not open.

:class:`LipSync` observes a :class:`~memorytalker.studio.session.Session`. The phones come
from an alignment found beside the opened clip
(:func:`memorytalker.data.alignment.alignment_beside`) or opened with
:meth:`LipSync.open_alignment`, from a transcript aligned by pocketsphinx
(:meth:`LipSync.align_transcript`, in a worker), else from the content head of the result
(:func:`memorytalker.evaluation.lipsync.content_head_phones`; computed once per clip and
model, as the content logits do not change with style overrides). Every new result (a clip,
a model, an override decode) is checked again in a worker
(:func:`memorytalker.evaluation.lipsync.check_lipsync`; coalesced: a slider drag checks the
latest decode when the previous check is done; a check stops as soon as a newer result
comes, a long clip's first frames shown while it still encodes are not checked, and a clip
longer than :data:`LONG_CLIP_S` waits :data:`SETTLE_S` for its decodes to settle). Live mode
pauses it (:meth:`set_live`).

Events (``subscribe(name, callback)``):

==========  ===============================================================================
``phones``  the :class:`~memorytalker.evaluation.lipsync.ClipPhones` now used (or None)
``report``  the new :class:`~memorytalker.evaluation.lipsync.LipSyncReport` (or None: no
            clip, live mode, or a mesh without the bundled face's lip pairs: ``problem``)
==========  ===============================================================================
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import TYPE_CHECKING

from memorytalker.data.alignment import alignment_beside
from memorytalker.errors import MemoryTalkerError
from memorytalker.evaluation.lipsync import (
    align_transcript,
    check_lipsync,
    content_head_phones,
    lip_gap_mm,
    read_phones,
)
from memorytalker.media.audio import SAMPLE_RATE
from memorytalker.studio.jobs import LatestJob
from memorytalker.utils.events import Observable

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt

    from memorytalker.evaluation.lipsync import ClipPhones, LipSyncReport
    from memorytalker.model.inference import Engine, InferenceResult
    from memorytalker.studio.session import Session

log = logging.getLogger(__name__)

#: What a clip's content-head phones depend on: (engine, audio (N,) float32, frames).
_HeadKey = tuple["Engine | None", "npt.NDArray[np.float32]", int]
#: A check's outcome: (phones, report or None, the problem in words or "").
_Checked = tuple["ClipPhones", "LipSyncReport | None", str]

__all__ = ["LipSync", "SETTLE_S", "LONG_CLIP_S"]

LONG_CLIP_S = 60.0
"""Clips longer than this (seconds) are checked only once their decodes settle."""
SETTLE_S = 1.5
"""How long (seconds) a long clip's result must stay the current one before its check starts
(a style-slider drag decodes many; checking a 10-minute clip costs seconds of CPU)."""


class LipSync(Observable):
    """The lip-sync check of ``session``'s clip (see the module docstring).

    Attributes:
        phones: the ClipPhones the check uses (None before a clip).
        given: phones from an alignment or a transcript (None: the content head's are used).
        report: the latest LipSyncReport (None: see ``problem``).
        problem: why there is no report, in words ("" when there is one or no clip).
    """

    EVENT_NAMES = ("phones", "report")

    def __init__(self, session: Session) -> None:
        super().__init__()
        self.session = session
        self.phones: ClipPhones | None = None
        self.given: ClipPhones | None = None
        self.report: LipSyncReport | None = None
        self.problem = ""
        self.live = False
        # ((engine, audio, frames), its content-head phones)
        self._head: tuple[_HeadKey, ClipPhones] | None = None
        self._settle_token: object | None = None         # the long clip's check that waits
        self._job = LatestJob(session.runner, coalesce=True)
        self._align_job = LatestJob(session.runner)
        self._unsub = [session.subscribe("audio", self._on_audio),
                       session.subscribe("result", lambda r: self.recheck())]
        if session.audio is not None:
            self._on_audio(session.audio_path)
            self.recheck()

    def detach(self) -> None:
        for u in self._unsub:
            u()
        self._unsub = []
        self._settle_token = None
        self._job.drop()
        self._align_job.drop()

    # -- commands ----------------------------------------------------------------------------
    def open_alignment(self, path: str | Path) -> bool:
        """Use the phones of an alignment file (phones.json, TextGrid, .lab) for this clip.
        A file that cannot be read, or that runs past the clip (another clip's), emits the
        session's ``error`` and changes nothing; returns whether it was taken."""
        wav = self.session.audio
        if wav is None:
            self.session.report(MemoryTalkerError("open an audio clip before its alignment"),
                                "opening the alignment")
            return False
        try:
            phones = read_phones(path, wav.size / SAMPLE_RATE)
        except MemoryTalkerError as err:
            self.session.report(err, f"opening the alignment {Path(path).name}")
            return False
        self._use(phones)
        return True

    def align_transcript(self, text: str) -> None:
        """Align ``text`` (what the clip says) to the clip with pocketsphinx, in a worker, and
        use its phones; a transcript that cannot be aligned emits ``error``."""
        wav = self.session.audio
        if wav is None:
            self.session.report(MemoryTalkerError("open an audio clip before aligning a transcript"),
                                "aligning the transcript")
            return

        def done(phones: ClipPhones) -> None:
            if self.session.audio is wav:
                self._use(phones)

        self._align_job.submit(lambda: align_transcript(wav, text, SAMPLE_RATE), done,
                               lambda err: self.session.report(err, "aligning the transcript"),
                               label="aligning the transcript")

    def use_content_head(self) -> None:
        """Forget the alignment or transcript: use the content head's phones."""
        self._use(None)

    def set_live(self, live: bool) -> None:
        """Live mode on (no checks: the stream's windows change many times a second) or off."""
        self.live = bool(live)
        if self.live:
            self._job.drop()
            self._set_report(None, "")
        else:
            self.recheck()

    # -- internals ---------------------------------------------------------------------------
    def _use(self, phones: ClipPhones | None) -> None:
        self.given = phones
        if phones is not None:
            self._set_phones(phones)
        self.recheck()

    def _set_phones(self, phones: ClipPhones | None) -> None:
        if phones is not self.phones:
            self.phones = phones
            self.emit("phones", phones)

    def _set_report(self, report: LipSyncReport | None, problem: str) -> None:
        self.report, self.problem = report, problem
        self.emit("report", report)

    def _on_audio(self, path: Path | None) -> None:
        """A new clip: its alignment when one lies beside it, else (with the result) the
        content head's phones. A sidecar that cannot be read is a warning, not an error."""
        self._job.drop()
        self._align_job.drop()
        self._settle_token = None
        self.given, self._head = None, None
        self._set_report(None, "")
        beside = alignment_beside(path) if path is not None else None
        wav = self.session.audio
        if beside is not None and wav is not None:
            try:
                self.given = read_phones(beside, wav.size / SAMPLE_RATE)
            except MemoryTalkerError as err:
                log.warning("%s; using the content head's phones", err)
        self._set_phones(self.given)

    def recheck(self) -> None:
        """Check the session's current result again (in a worker, coalesced; a long clip's
        once it has stayed the current result for :data:`SETTLE_S`)."""
        s = self.session
        result, wav = s.result, s.audio
        if result is None or wav is None or self.live:
            return
        if s.features is not None and not getattr(s.features, "complete", True):
            wait = "the lip sync is checked once the whole clip is encoded"
            if self.report is not None or self.problem != wait:     # its first frames
                self._set_report(None, wait)
            return
        if result.n_frames / result.fps <= LONG_CLIP_S:
            self._check(result)
            return
        # a long clip: wait off the worker pool (a drag decodes many results), then check
        # the result if it is still the current one
        self._settle_token = token = object()

        def settled() -> None:
            if self._settle_token is token and s.result is result and not self.live:
                self._check(result)

        def fire() -> None:                  # the timer's thread: hand over to the session's
            try:
                s.runner.post(settled)
            except RuntimeError:             # the window (and its runner) went meanwhile
                pass

        timer = threading.Timer(SETTLE_S, fire)
        timer.daemon = True
        timer.start()

    def _check(self, result: InferenceResult) -> None:
        s = self.session
        wav, engine = s.audio, s.engine
        if wav is None:                      # the clip was closed meanwhile (a long clip's check waits)
            return
        given = self.given
        key = (engine, wav, result.n_frames)     # content logits do not change with overrides
        cached = self._head
        head = cached[1] if cached is not None and all(a is b for a, b in zip(cached[0][:2], key, strict=False)) \
            and cached[0][2] == key[2] else None

        def stale() -> bool:
            return s.result is not result or s.audio is not wav

        def job() -> _Checked | None:
            if stale():
                return None
            phones = given if given is not None else (
                head if head is not None else content_head_phones(result, engine, wav))
            try:
                gap = lip_gap_mm(result, cancelled=stale)
            except MemoryTalkerError as err:
                return phones, None, str(err)
            if gap is None:
                return None
            return phones, check_lipsync(gap, phones, wav, result.fps, SAMPLE_RATE), ""

        def done(value: _Checked | None) -> None:
            if value is None:
                return                       # a newer result came: its own check follows
            phones, report, problem = value
            if s.audio is not wav or self.live:
                return                       # another clip meanwhile: its own check follows
            if given is None:
                self._head = (key, phones)
            if given is self.given:
                self._set_phones(phones)
                self._set_report(report, problem)

        self._job.submit(job, done, lambda err: s.report(err, "checking the lip sync"),
                         label="lip-sync check")
