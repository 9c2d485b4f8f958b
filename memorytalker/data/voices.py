"""The voice pool of the synthetic corpus and how speakers are drawn from it.

Voices (:data:`VOICES`, 105 in all):

- **espeak-ng**: every variant of ``espeak-ng-data/voices/!v`` that speaks English with
  voicing (:data:`ESPEAK_VARIANTS`, 97 of the 101 shipped with espeak-ng 1.51; the unvoiced
  ``croak``, ``grandpa``, ``whisper`` and ``whisperf`` have no f0, so the pitch part of the
  hidden style would be undefined: :data:`ESPEAK_EXCLUDED_VARIANTS`), each on one of eight
  English accents (:data:`ESPEAK_ACCENTS`, the non-mbrola ones; mbrola voices are non-free).
  ``scripts/check_voices.py`` re-runs the check that chose them.
- **flite**: ``kal``, ``kal16``, ``awb``, ``rms``, ``slt``.
- **Festival** (Debian ``festvox-kallpc16k``, ``festvox-kdlpc16k``, ``festvox-us-slt-hts``):
  the diphone voices ``kal_diphone`` and ``ked_diphone`` and the statistical (HTS)
  ``cmu_us_slt_arctic_hts``, closer to human speech than formant synthesis.

Each voice belongs to a **family**: the recorded person behind it (``kal`` for flite kal,
kal16 and Festival kal_diphone; ``slt`` for flite slt and Festival slt-hts) or, for espeak,
the variant with its numbered siblings (``klatt`` .. ``klatt6``, ``robosoft`` ..
``robosoft8``). Whole families are held out: :data:`TEST_VOICES` and :data:`VAL_VOICES`
belong to families that no training speaker uses (test: Festival ked, flite awb and four
espeak variants; val: flite rms and five espeak variants).

:func:`speaker_voices` gives every speaker of a corpus its voice and knobs: training speakers
take the training pool in a fixed order (one voice each while it lasts: the default 105
speakers use all 93 training voices once), val/test speakers the held-out lists. Knobs
(pitch, speed, loudness, vocal-tract factor) are quasi-random (a scrambled Halton sequence,
seeded) for training speakers and stratified for val/test (each quantile of every knob's
range taken once, in seeded orders) so a handful of evaluation speakers still spans the
ranges.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
from scipy.stats import qmc

from memorytalker.errors import MemoryTalkerError

from .speech import VoiceSpec

ESPEAK_ACCENTS: tuple[str, ...] = (
    "en-us", "en", "en-gb-scotland", "en-gb-x-rp", "en-gb-x-gbclan", "en-gb-x-gbcwmd",
    "en-029", "en-us-nyc")
"""espeak-ng English accents (no mbrola voices)."""

ESPEAK_EXCLUDED_VARIANTS: tuple[str, ...] = ("croak", "grandpa", "whisper", "whisperf")
"""Variants without voicing (no f0): left out of the pool."""

ESPEAK_VARIANTS: tuple[str, ...] = (
    "m1", "m2", "m3", "m4", "m5", "m6", "m7", "m8", "f1", "f2", "f3", "f4", "f5",
    "Alex", "Alicia", "Andrea", "Andy", "Annie", "AnxiousAndy", "Demonic", "Denis", "Diogo",
    "Gene", "Gene2", "Henrique", "Hugo", "Jacky", "Lee", "Marco", "Mario", "Michael", "Mike",
    "Mr serious", "Nguyen", "RicishayMax", "RicishayMax2", "RicishayMax3", "Storm", "Tweaky",
    "UniRobot", "adam", "anika", "anikaRobot", "announcer", "antonio", "aunty", "belinda",
    "benjamin", "boris", "caleb", "david", "ed", "edward", "edward2", "fast", "grandma", "gustave",
    "iven", "iven2", "iven3", "iven4", "john", "kaukovalta", "klatt", "klatt2", "klatt3",
    "klatt4", "klatt5", "klatt6", "linda", "marcelo", "max", "michel", "miguel", "norbert",
    "pablo", "paul", "pedro", "quincy", "rob", "robert", "robosoft", "robosoft2", "robosoft3",
    "robosoft4", "robosoft5", "robosoft6", "robosoft7", "robosoft8", "sandro", "shelby",
    "steph", "steph2", "steph3", "travis", "victor", "zac",
)
"""espeak-ng 1.51 variant file names (``voices/!v``) that speak English with voicing."""

FLITE_POOL: tuple[str, ...] = ("kal", "kal16", "awb", "rms", "slt")
FESTIVAL_POOL: tuple[str, ...] = ("kal_diphone", "ked_diphone", "cmu_us_slt_arctic_hts")

_PERSON = {"kal": "kal", "kal16": "kal", "kal_diphone": "kal", "ked_diphone": "ked",
           "awb": "awb", "rms": "rms", "slt": "slt", "cmu_us_slt_arctic_hts": "slt"}
_SIBLINGS = {"AnxiousAndy": "Andy", "anikaRobot": "anika"}


@dataclass(frozen=True)
class Voice:
    """A voice of the pool: ``engine`` and ``name`` as in :class:`VoiceSpec`."""

    engine: str
    name: str

    @property
    def variant(self) -> str | None:
        return self.name.split("+", 1)[1] if self.engine == "espeak" and "+" in self.name else None

    @property
    def family(self) -> str:
        """The person or variant family behind the voice (held out as a whole)."""
        if self.engine != "espeak":
            return _PERSON[self.name]
        v = self.variant or "default"
        if re.fullmatch(r"[mf]\d", v):
            return v
        v = _SIBLINGS.get(v, v)
        return "espeak:" + re.sub(r"\d+$", "", v)

    @property
    def label(self) -> str:
        return f"{self.engine} {self.name}"


def _espeak(accent: str, variant: str) -> Voice:
    return Voice("espeak", f"{accent}+{variant}")


TEST_VOICES: tuple[Voice, ...] = (
    Voice("festival", "ked_diphone"), Voice("flite", "awb"), _espeak("en-us", "f5"),
    _espeak("en-gb-x-rp", "m6"), _espeak("en-029", "Annie"), _espeak("en", "david"))
"""Test speakers' voices, in order (whole families unseen in training)."""

VAL_VOICES: tuple[Voice, ...] = (
    Voice("flite", "rms"), _espeak("en-gb-scotland", "m7"), _espeak("en-us-nyc", "f3"),
    _espeak("en", "Andrea"), _espeak("en-gb-x-gbcwmd", "belinda"), _espeak("en-us", "Storm"))
"""Validation speakers' voices, in order (whole families unseen in training)."""


def _train_pool() -> tuple[Voice, ...]:
    held = {v.family for v in TEST_VOICES + VAL_VOICES}
    natural = [Voice("festival", "kal_diphone"), Voice("flite", "slt"),
               Voice("festival", "cmu_us_slt_arctic_hts"), Voice("flite", "kal16"),
               Voice("flite", "kal")]
    espeak = [_espeak(ESPEAK_ACCENTS[i % len(ESPEAK_ACCENTS)], v)
              for i, v in enumerate(ESPEAK_VARIANTS)]
    espeak = [v for v in espeak if v.family not in held]
    # natural voices early, so that small corpora mix engines
    out = espeak[:]
    for k, v in enumerate(natural):
        out.insert(min(len(out), 1 + 4 * k), v)
    return tuple(v for v in out if v.family not in held)


TRAIN_VOICES: tuple[Voice, ...] = _train_pool()
"""Training voices in the order speakers take them."""

VOICES: tuple[Voice, ...] = TRAIN_VOICES + VAL_VOICES + TEST_VOICES

# knob ranges: pitch 0..100 scale, speed wpm, loudness knob, vocal-tract factor
PITCH_RANGE = (30.0, 70.0)
SPEED_RANGE = (135.0, 225.0)
AMPLITUDE_RANGE = (55.0, 175.0)
FORMANT_KNOB_RANGE = (0.9, 1.12)


def split_counts(n_speakers: int) -> tuple[int, int, int]:
    """(train, val, test) speaker counts: val = test = min(6, (n + 4) // 8), the rest train.

    4 speakers give 2/1/1 (the smallest corpus both training stages run on), 12 give 8/2/2,
    48 give 36/6/6 and the default 105 give 93/6/6. Fewer than 4 leave a split empty.
    """
    n = int(n_speakers)
    if n < 1:
        raise MemoryTalkerError(f"--speakers must be at least 1, not {n}")
    if n >= 4:
        k = min(6, (n + 4) // 8)
        return n - 2 * k, k, k
    return {1: (1, 0, 0), 2: (1, 0, 1), 3: (1, 1, 1)}[n]


def _scale(u: np.ndarray, lo: float, hi: float, log: bool = False) -> np.ndarray:
    if log:
        return np.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
    return lo + u * (hi - lo)


def _knobs(u: np.ndarray) -> list[tuple[float, float, float, float]]:
    """(pitch, speed, amplitude, formant) for unit-cube points (k, 4); loudness log-uniform."""
    pitch = _scale(u[:, 0], *PITCH_RANGE)
    speed = _scale(u[:, 1], *SPEED_RANGE)
    amp = _scale(u[:, 2], *AMPLITUDE_RANGE, log=True)
    formant = _scale(u[:, 3], *FORMANT_KNOB_RANGE)
    return [(round(float(p), 2), round(float(s), 1), round(float(a), 2), round(float(f), 4))
            for p, s, a, f in zip(pitch, speed, amp, formant, strict=True)]


def _stratified(k: int, rng: np.random.Generator) -> np.ndarray:
    """(k, 4) points: each knob takes the k quantile cells once (jittered), in random order."""
    cells = (np.arange(k)[:, None] + rng.uniform(0.25, 0.75, (k, 4))) / k
    for j in range(4):
        cells[:, j] = cells[rng.permutation(k), j]
    return cells


def speaker_voices(n_speakers: int, seed: int = 0) -> list[tuple[str, VoiceSpec]]:
    """``[(split, VoiceSpec)]`` for speakers ``S001``.. in the order train, val, test."""
    n_tr, n_va, n_te = split_counts(n_speakers)
    train = [TRAIN_VOICES[i % len(TRAIN_VOICES)] for i in range(n_tr)]
    if n_va > len(VAL_VOICES) or n_te > len(TEST_VOICES):
        raise MemoryTalkerError("at most 6 validation and 6 test voices exist")
    halton = qmc.Halton(d=4, scramble=True, seed=np.random.default_rng([int(seed), 11]))
    u_train = halton.random(max(n_tr, 1))[:n_tr]
    rng = np.random.default_rng([int(seed), 12])
    out: list[tuple[str, VoiceSpec]] = []
    for split, voices, u in (("train", train, u_train),
                             ("val", VAL_VOICES[:n_va], _stratified(n_va, rng)),
                             ("test", TEST_VOICES[:n_te], _stratified(n_te, rng))):
        for voice, (p, s, a, f) in zip(voices, _knobs(u), strict=False):
            out.append((split, VoiceSpec(voice.engine, voice.name, pitch=p, speed=s, amplitude=a,
                                         formant=f)))
    return out
