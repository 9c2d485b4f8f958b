"""The lip-sync check of one clip: the bilabials that did not close and the open vowels that
did not open, with time, word and phone, and the clip's lip figures.

A result's lip gap (:func:`lip_gap_mm`: :meth:`memorytalker.media.face.FaceAsset.lip_gap`
of every frame, mm, at the result's fps) is judged against the clip's phones by
:func:`check_lipsync`, on :mod:`memorytalker.evaluation.speech_proxies` (one place for the
figures and for each phone's tightest / widest frame): a bilabial (/m b p/) fails when its
tightest frame stays above :data:`~memorytalker.evaluation.speech_proxies.BILABIAL_CLOSED_MM`
(2.5 mm), an open vowel (/aa ae ao aw ay/) when its widest frame stays under
:data:`~memorytalker.evaluation.speech_proxies.OPEN_VOWEL_OPEN_MM` (4 mm). The report gives the
four figures of ``../shared/real-speech/README.md``: bilabials closed (%), the median and worst
tightest gap, the open vowels' mean widest gap, the leading silence's widest gap (and the
envelope correlation).

Where the phones come from (:func:`clip_phones`), in this order:

1. an **alignment** file: the one given, else one beside the audio
   (:func:`memorytalker.data.alignment.alignment_beside`: ``CLIP.phones.json``,
   ``CLIP.TextGrid``, ``CLIP.lab``), read with its words where it has them;
2. a **transcript**, force-aligned to the audio by pocketsphinx (:func:`align_transcript`;
   a word missing from its dictionary is pronounced by flite's letter-to-sound rules, and the
   source says which words were);
3. the **content head**: the model's own phone per frame (arg-max of the content logits of a
   checkpoint whose slots are phones, else of the bundled phone recogniser); no words.

:class:`ClipPhones` says which source was used. ``memorytalker lipsync AUDIO`` is
:func:`run_lipsync`; the studio's phone strip, lip-gap curve and lip-sync check panel show the
same report.
"""

from __future__ import annotations

import argparse
import bisect
import json
import logging
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from memorytalker.data.alignment import (
    AlignmentError,
    alignment_beside,
    normalise_phone,
    read_alignment_words,
    spoken_word,
)
from memorytalker.data.speech import VoiceSpec, synthesize
from memorytalker.errors import MemoryTalkerError
from memorytalker.evaluation.speech_proxies import (
    BILABIAL_CLOSED_MM,
    OPEN_VOWEL_OPEN_MM,
    TARGETS,
    lip_figures,
    phone_extremes,
)
from memorytalker.media.audio import SAMPLE_RATE, load_audio
from memorytalker.media.face import FaceAsset, bundled_face_for
from memorytalker.model.clip import MotionClip
from memorytalker.model.decode_options import decode_options
from memorytalker.model.inference import Engine, InferenceResult
from memorytalker.model.recogniser import recognised_phones
from memorytalker.model.vertex_track import VertexTrack, iter_vertex_chunks, vertex_frames
from memorytalker.phonetics.phones import PHONES
from memorytalker.utils.files import atomic_output, check_not_an_input, check_output_path

# pocketsphinx (an optional dependency, for --transcript) is imported in align_transcript only.

log = logging.getLogger(__name__)

__all__ = ["Phone", "ClipPhones", "LipEvent", "LipSyncReport", "lip_gap_mm", "check_lipsync",
           "read_phones", "align_transcript", "content_head_phones", "clip_phones",
           "transcript_words", "run_lipsync", "ALIGNMENT_SLACK_S"]

ALIGNMENT_SLACK_S = 0.5
"""An alignment whose phones run this much (seconds) past the end of the clip belongs to
another clip (forced aligners stay within the audio)."""

@dataclass(frozen=True)
class Phone:
    """One phone of a clip: an inventory phone (:data:`memorytalker.phonetics.phones.PHONES`), its
    interval in seconds and the word it belongs to (None: unknown or silence)."""

    phone: str
    start_s: float
    end_s: float
    word: str | None = None


@dataclass(frozen=True)
class ClipPhones:
    """The phones of a clip and where they came from.

    ``source``: "alignment", "transcript" or "content head"; ``detail``: the file, the
    aligner, the recogniser (one phrase); ``path``: the alignment file (source "alignment")."""

    phones: tuple[Phone, ...]
    source: str
    detail: str
    path: Path | None = None
    _starts: tuple[float, ...] = field(default=(), repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_starts", tuple(p.start_s for p in self.phones))

    def triples(self) -> list[tuple[str, float, float]]:
        """``[(phone, start_s, end_s)]`` (what :mod:`~memorytalker.evaluation.speech_proxies` reads)."""
        return [(p.phone, p.start_s, p.end_s) for p in self.phones]

    def describe(self) -> str:
        """"alignment LJ001-0013.phones.json", "transcript, aligned by pocketsphinx",
        "content head (arg-max per frame ...)"."""
        if self.source == "content head":
            return f"{self.source} ({self.detail})"
        return f"{self.source}, {self.detail}" if self.source == "transcript" else f"{self.source} {self.detail}"

    def at(self, t: float) -> Phone | None:
        """The phone whose interval holds time ``t`` (seconds), or None."""
        k = bisect.bisect_right(self._starts, float(t)) - 1
        if 0 <= k < len(self.phones) and self.phones[k].start_s <= t < self.phones[k].end_s:
            return self.phones[k]
        return None

    @property
    def n_words(self) -> int:
        """Words named (runs of phones of one word); 0 when the source names none."""
        words, prev = 0, None
        for p in self.phones:
            if p.word is not None and p.word != prev:
                words += 1
            prev = p.word
        return words


@dataclass(frozen=True)
class LipEvent:
    """One bilabial or open vowel of the clip and its extreme frame.

    ``kind``: "bilabial" (``frame`` is the tightest) or "open vowel" (the widest);
    ``gap_mm``: the lip gap there; ``time_s``: that frame's start (frame / fps)."""

    kind: str
    phone: Phone
    frame: int
    time_s: float
    gap_mm: float

    @property
    def limit_mm(self) -> float:
        return BILABIAL_CLOSED_MM if self.kind == "bilabial" else OPEN_VOWEL_OPEN_MM

    @property
    def ok(self) -> bool:
        """Closed (<= 2.5 mm) for a bilabial, opened (>= 4 mm) for an open vowel."""
        return self.gap_mm <= self.limit_mm if self.kind == "bilabial" else self.gap_mm >= self.limit_mm

    @property
    def result(self) -> str:
        """"closed", "not closed" (bilabials), "opened", "not opened" (open vowels)."""
        if self.kind == "bilabial":
            return "closed" if self.ok else "not closed"
        return "opened" if self.ok else "not opened"

    def verdict(self) -> str:
        """"tightest 13.52 mm at frame 25 (0.833 s), not closed (<= 2.5 mm)"."""
        what = "tightest" if self.kind == "bilabial" else "widest"
        sign = "<=" if self.kind == "bilabial" else ">="
        return (f"{what} {self.gap_mm:.2f} mm at frame {self.frame} ({self.time_s:.3f} s), "
                f"{self.result} ({sign} {self.limit_mm:g} mm)")

    def describe(self) -> str:
        """"'p' of "operations": tightest 13.52 mm at frame 25 (0.833 s), not closed (<= 2.5 mm)"."""
        word = f' of "{self.phone.word}"' if self.phone.word else ""
        return f"'{self.phone.phone}'{word}: {self.verdict()}"


@dataclass(frozen=True)
class LipSyncReport:
    """The lip-sync check of one clip (:func:`check_lipsync`).

    ``gap_mm``: (T,) float64 lip gap in mm at ``fps``; ``events``: every bilabial and open
    vowel in time order; ``figures``: :func:`~memorytalker.evaluation.speech_proxies.lip_figures`."""

    gap_mm: np.ndarray
    fps: float
    phones: ClipPhones
    events: tuple[LipEvent, ...]
    figures: Mapping[str, Any]

    @property
    def n_frames(self) -> int:
        return int(self.gap_mm.size)

    @property
    def failures(self) -> tuple[LipEvent, ...]:
        """The bilabials that did not close and the open vowels that did not open, in time order."""
        return tuple(e for e in self.events if not e.ok)

    def event_of(self, phone: Phone | None) -> LipEvent | None:
        """The event of ``phone`` (one of ``phones.phones``), None for another phone."""
        return next((e for e in self.events if e.phone is phone), None) if phone is not None else None

    def summary_lines(self) -> list[str]:
        """The four figures (and the envelope correlation), one line each."""
        f = self.figures
        bil = [e for e in self.events if e.kind == "bilabial"]
        opn = [e for e in self.events if e.kind == "open vowel"]
        lines = []
        if bil:
            closed = sum(e.ok for e in bil)
            worst = max(bil, key=lambda e: e.gap_mm)
            lines.append(f"bilabials closed (<= {BILABIAL_CLOSED_MM:g} mm): {closed} of {len(bil)} "
                         f"({100.0 * closed / len(bil):.0f}%)")
            lines.append(f"tightest gap at the bilabials: median {np.median([e.gap_mm for e in bil]):.2f} mm, "
                         f"worst {worst.gap_mm:.2f} mm ({_where(worst)})")
        else:
            lines += ["bilabials closed: none in this clip", "tightest gap at the bilabials: -"]
        if opn:
            low = sum(not e.ok for e in opn)
            lines.append(f"open vowels, widest gap: mean {np.mean([e.gap_mm for e in opn]):.2f} mm over "
                         f"{len(opn)} (target >= {TARGETS['open_vowel_mean_mm'][1]:g} mm); {low} under "
                         f"{OPEN_VOWEL_OPEN_MM:g} mm")
        else:
            lines.append("open vowels: none in this clip")
        lead = f["leading_silence_max_mm"]
        lines.append("leading silence: none (speech starts within 100 ms)" if lead is None else
                     f"leading silence, widest gap: {lead:.2f} mm (target <= "
                     f"{TARGETS['leading_silence_max_mm'][1]:g} mm)")
        r = f["envelope_r"]
        lines.append(f"lip gap vs speech envelope: Pearson r = {r:.2f}" if math.isfinite(r)
                     else "lip gap vs speech envelope: - (constant)")
        return lines

    def failure_lines(self) -> list[str]:
        """A table of the failures (time, frame, word, phone, gap, target); [] when none."""
        bad = self.failures
        if not bad:
            return []
        rows = [("time", "frame", "word", "phone", "kind", "gap", "target")]
        for e in bad:
            rows.append((f"{e.time_s:.3f} s", str(e.frame), e.phone.word or "-", e.phone.phone,
                         e.result, f"{e.gap_mm:.2f} mm",
                         f"{'<=' if e.kind == 'bilabial' else '>='} {e.limit_mm:g} mm"))
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        return ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]

    def to_json(self) -> dict[str, Any]:
        """Everything as JSON-ready values: the figures, the phone source, every event."""
        return {
            "phones": {"source": self.phones.source, "detail": self.phones.detail,
                       "path": None if self.phones.path is None else str(self.phones.path),
                       "n_phones": len(self.phones.phones)},
            "fps": self.fps, "n_frames": self.n_frames,
            "figures": {k: v for k, v in self.figures.items()},
            "events": [{"kind": e.kind, "phone": e.phone.phone, "word": e.phone.word,
                        "start_s": e.phone.start_s, "end_s": e.phone.end_s, "frame": e.frame,
                        "time_s": e.time_s, "gap_mm": round(e.gap_mm, 4), "ok": e.ok,
                        "limit_mm": e.limit_mm} for e in self.events],
            "failures": sum(not e.ok for e in self.events),
        }


def _where(e: LipEvent) -> str:
    return f"'{e.phone.phone}'" + (f' of "{e.phone.word}"' if e.phone.word else "") + f" at {e.time_s:.2f} s"


# --------------------------------------------------------------------------------------------
# the check
# --------------------------------------------------------------------------------------------
def lip_gap_mm(result: MotionClip | np.ndarray | VertexTrack, face: FaceAsset | None = None,
               cancelled: Callable[[], bool] | None = None) -> np.ndarray | None:
    """(T,) float64 lip gap in mm of every frame of ``result`` (an InferenceResult, or
    vertices (T, V, 3) metres), chunk by chunk (a long clip is never whole in memory).

    ``face``: the :class:`~memorytalker.media.face.FaceAsset` whose ``lip_gap_pairs`` apply
    (default: the bundled face when it has the mesh's vertex count); ``cancelled``: asked
    before each chunk, None is returned once it says True (a newer result came). Chunks of a
    lazy vertex track that are not cached are computed without entering the cache (the
    frames near the playhead stay there). Raises MemoryTalkerError for a mesh the bundled
    face's lip pairs do not fit."""
    verts = vertex_frames(result)
    n_vertices = int(verts.shape[1])
    face = face if face is not None else bundled_face_for(n_vertices)
    if face is None or face.n_vertices != n_vertices or not len(face.lip_gap_pairs):
        raise MemoryTalkerError(f"the lip gap needs the bundled face's lip vertex pairs; this mesh has "
                                f"{n_vertices} vertices, the bundled face another count")
    parts = []
    for block in iter_vertex_chunks(result, keep=False):
        if cancelled is not None and cancelled():
            return None
        parts.append(1e3 * face.lip_gap(block))
    gap = np.concatenate(parts) if parts else np.zeros(0)
    if not np.all(np.isfinite(gap)):
        raise MemoryTalkerError("the lip gap is not finite: the model produced NaN or infinite vertices")
    return gap


def check_lipsync(gap_mm: np.ndarray, phones: ClipPhones, wav: np.ndarray, fps: float = 30.0,
                  sr: int = 16000) -> LipSyncReport:
    """The lip-sync check of a clip (see the module docstring).

    Args:
        gap_mm: (T,) lip gap in mm at ``fps`` (:func:`lip_gap_mm`).
        phones: the clip's phones (:func:`clip_phones`; in time order, not overlapping, as
            aligners and the content head give them).
        wav: (N,) the clip's audio at ``sr`` (for the envelope correlation).
    """
    gap = np.asarray(gap_mm, np.float64).reshape(-1)
    figures = lip_figures(gap, phones.triples(), wav, fps, sr)
    events = tuple(LipEvent(kind, phones.phones[i], frame, frame / float(fps), g)
                   for i, kind, frame, g in phone_extremes(gap, phones.triples(), fps))
    return LipSyncReport(gap, float(fps), phones, events, figures)


# --------------------------------------------------------------------------------------------
# where the phones come from
# --------------------------------------------------------------------------------------------
def _check_span(phones: Sequence[Phone], duration_s: float | None, what: str) -> None:
    if duration_s is None:
        return
    end = max((p.end_s for p in phones if p.phone != "sil"), default=0.0)
    if end > duration_s + ALIGNMENT_SLACK_S:
        raise MemoryTalkerError(f"{what}: its phones run to {end:.2f} s but the clip is "
                                f"{duration_s:.2f} s long: is it this clip's alignment?")


def read_phones(path: str | Path, duration_s: float | None = None) -> ClipPhones:
    """The phones of an alignment file, with their words where it has them (source
    "alignment"). ``duration_s``: the clip's length; an alignment that runs more than
    :data:`ALIGNMENT_SLACK_S` past it is refused (another clip's). Raises AlignmentError."""
    p = Path(path)
    phones = tuple(Phone(ph, s, e, w) for ph, s, e, w in read_alignment_words(p))
    try:
        _check_span(phones, duration_s, str(p))
    except MemoryTalkerError as err:
        raise AlignmentError(str(err)) from None
    return ClipPhones(phones, "alignment", p.name, p)


def transcript_words(text: str) -> list[str]:
    """The words of a transcript as pocketsphinx's dictionary spells them (lower case, letters
    and inner apostrophes; hyphens split words). Raises MemoryTalkerError for a transcript
    with no word, or with digits (write numbers as words: "fourteen fifty-five")."""
    low = str(text).lower().replace("-", " ")
    digits = re.findall(r"\d+", low)
    if digits:
        raise MemoryTalkerError(f"the transcript has digits ({', '.join(digits[:3])}): write numbers as "
                                "words as they are spoken (e.g. 'fourteen fifty-five')")
    words = [w.strip("'") for w in re.findall(r"[a-z']+", low)]
    words = [w for w in words if w]
    if not words:
        raise MemoryTalkerError("the transcript has no words")
    return words


def _flite_pronunciation(word: str) -> str:
    """ARPAbet phones (pocketsphinx's phone set) of ``word`` by flite's letter-to-sound rules."""
    utt = synthesize(word, VoiceSpec("flite", "slt"))
    phones = [p.upper() for p, _, _ in utt.phones if p != "sil"]
    if not phones:
        raise MemoryTalkerError(f"flite gives no pronunciation of {word!r}")
    return " ".join(phones)


def align_transcript(wav: np.ndarray, text: str, sr: int = 16000) -> ClipPhones:
    """Phones of ``text`` force-aligned to ``wav`` ((N,) float at ``sr`` = 16 kHz) by
    pocketsphinx (its US English model; words, then phones, 10 ms frames), with their words
    (source "transcript").

    Words missing from pocketsphinx's dictionary get flite's letter-to-sound pronunciation
    (the detail names them); without flite that is a MemoryTalkerError naming the words.
    Raises MemoryTalkerError without pocketsphinx, for an empty transcript or one with digits,
    or when the transcript cannot be aligned to the audio."""
    try:
        import pocketsphinx
    except ImportError:
        raise MemoryTalkerError("aligning a transcript needs pocketsphinx: pip install "
                                "pocketsphinx==5.1.1 (or give an alignment file)") from None

    if int(sr) != 16000:
        raise MemoryTalkerError(f"align_transcript: audio must be 16 kHz, got {sr} Hz")
    words = transcript_words(text)
    dec = pocketsphinx.Decoder(samprate=16000, loglevel="FATAL", bestpath=False)
    unknown = sorted({w for w in words if dec.lookup_word(w) is None})
    for w in unknown:
        try:
            pron = _flite_pronunciation(w)
        except MemoryTalkerError as err:
            raise MemoryTalkerError(f"words not in pocketsphinx's dictionary: {', '.join(unknown)}; "
                                    f"flite could not pronounce {w!r} either ({err}): give an "
                                    "alignment file instead") from None
        dec.add_word(w, pron, w == unknown[-1])
        log.info("pocketsphinx: %r pronounced by flite as %s", w, pron)
    pcm = (np.clip(np.asarray(wav, np.float64), -1.0, 1.0) * 32767).astype("<i2").tobytes()
    try:
        dec.set_align_text(" ".join(words))
        for second_pass in (False, True):      # words, then their phones
            if second_pass:
                dec.set_alignment()
            dec.start_utt()
            dec.process_raw(pcm, full_utt=True)
            dec.end_utt()
        al = dec.get_alignment()
    except RuntimeError as err:
        raise MemoryTalkerError(f"pocketsphinx could not align the transcript: {err}") from None
    if al is None:
        raise MemoryTalkerError("pocketsphinx found no alignment of the transcript to the audio")
    phones = []
    for w in al:
        word = spoken_word(w.name)
        for p in w:
            ph = normalise_phone(p.name)
            phones.append(Phone(ph, p.start / 100.0, (p.start + p.duration) / 100.0,
                                word if ph != "sil" else None))
    if not any(p.phone != "sil" for p in phones):
        raise MemoryTalkerError("pocketsphinx aligned no phone of the transcript")
    detail = "aligned by pocketsphinx"
    if unknown:
        detail += f" (flite pronounced {', '.join(unknown)})"
    return ClipPhones(tuple(phones), "transcript", detail)


def content_head_phones(result: InferenceResult, engine: Engine | None = None,
                        wav: np.ndarray | None = None) -> ClipPhones:
    """The model's own phones of ``result`` (source "content head"): the arg-max of its
    content logits per frame when ``engine``'s slots are the phones
    (:data:`memorytalker.phonetics.phones.PHONES`), else of the bundled phone recogniser on
    ``wav`` (:func:`memorytalker.model.recogniser.recognised_phones`). Runs of one phone
    become one phone, frame ``k`` covering ``[k, k + 1) / fps``."""
    n, fps = int(result.n_frames), float(result.fps)
    labels_ok = engine is not None and list(getattr(engine, "slot_labels", []) or []) == list(PHONES)
    if labels_ok and np.asarray(result.content_logits).shape[-1] == len(PHONES):
        labels = np.asarray(result.content_logits).argmax(-1)[:n]
        detail = "arg-max per frame of this model's content logits"
    else:
        if wav is None:
            raise MemoryTalkerError("this checkpoint's slots are not phones: the phone recogniser "
                                    "needs the clip's audio")
        labels = recognised_phones(wav, n, fps)
        detail = "arg-max per frame of the bundled phone recogniser (this checkpoint's slots are not phones)"
    labels = np.asarray(labels, np.int64)
    edges = np.flatnonzero(np.diff(labels)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [labels.size]])
    phones = tuple(Phone(PHONES[int(labels[a])], a / fps, b / fps) for a, b in zip(starts, ends, strict=True))
    return ClipPhones(phones, "content head", detail)


def clip_phones(audio_path: str | Path | None, wav: np.ndarray, *, alignment: str | Path | None = None,
                transcript: str | None = None, result: InferenceResult | None = None,
                engine: Engine | None = None,
                sr: int = 16000) -> ClipPhones:
    """The phones of a clip from the first source that has them (see the module docstring):
    ``alignment`` (a file) or ``transcript`` (text; not both), an alignment beside
    ``audio_path``, else the content head of ``result`` (which must then be given)."""
    if alignment is not None and transcript is not None:
        raise MemoryTalkerError("give an alignment file or a transcript, not both")
    duration = len(wav) / float(sr)
    if alignment is not None:
        return read_phones(alignment, duration)
    if transcript is not None:
        return align_transcript(wav, transcript, sr)
    beside = alignment_beside(audio_path) if audio_path is not None else None
    if beside is not None:
        return read_phones(beside, duration)
    if result is None:
        raise MemoryTalkerError("no alignment or transcript: the content head's phones need the result")
    return content_head_phones(result, engine, wav)


# --------------------------------------------------------------------------------------------
# memorytalker lipsync
# --------------------------------------------------------------------------------------------
def run_lipsync(args: argparse.Namespace) -> int:
    """``memorytalker lipsync AUDIO``: print the four figures and the failing phones."""
    if args.json is not None:                 # before any work: a bad path fails at once
        check_output_path(args.json)
    options = decode_options(args)
    check_not_an_input([args.json], {"the audio": [args.audio], "the alignment": [args.alignment],
                                     "the checkpoint": [options.checkpoint],
                                     "the template": [options.template]})
    wav = load_audio(args.audio)
    phones = None
    if args.alignment is not None or args.transcript is not None:
        phones = clip_phones(args.audio, wav, alignment=args.alignment, transcript=args.transcript)
    engine = options.load_engine()
    if bundled_face_for(engine.config.n_vertices) is None:
        raise MemoryTalkerError(f"the lip gap needs the bundled face's lip pairs: this checkpoint's "
                                f"mesh has {engine.config.n_vertices} vertices")
    result = engine.infer(wav, options.overrides, template=options.load_template(engine))
    if phones is None:
        phones = clip_phones(args.audio, wav, result=result, engine=engine)
    gap = lip_gap_mm(result)
    assert gap is not None   # None only when a ``cancelled`` says so
    report = check_lipsync(gap, phones, wav, result.fps, SAMPLE_RATE)
    n_words = phones.n_words
    print(f"{args.audio.name}: {result.duration_s:.2f} s, {result.n_frames} frames at {result.fps:g} fps; "
          f"phones from the {phones.describe()}: {len(phones.phones)} phones"
          + (f", {n_words} words" if n_words else ""))
    for line in report.summary_lines():
        print("  " + line)
    print(f"failures: {len(report.failures)}" if report.failures else
          "failures: none (every bilabial closed, every open vowel opened)")
    for line in report.failure_lines():
        print("  " + line)
    if args.json is not None:
        with atomic_output(args.json) as tmp:
            tmp.write_text(json.dumps({"audio": str(args.audio), **report.to_json()}, indent=1,
                                      default=float))
    return 0
