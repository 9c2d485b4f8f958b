"""Phones -> 18 viseme classes -> 52 ARKit weights at 30 fps, with coarticulation and style.

Pipeline of :func:`arkit_weights` (times in seconds, frame ``k`` sampled at its centre
``(k + 0.5) / fps`` plus the speaker's ``lead_s``):

1. Every inventory phone becomes one viseme segment; diphthongs (ay aw ey ow oy) become two
   (the first 55 % and the rest of the phone). Each segment has an ARKit target vector
   (:data:`VISEME_TARGETS`, with the per-phone tweaks of :data:`PHONE_TWEAKS`), styled by
   the speaker (:class:`SpeakingStyle`) and jittered a little per segment by an optional RNG.
2. Cohen-Massaro coarticulation: each segment has a dominance function
   ``D_i(t) = alpha_i * exp(-theta_i / smoothness * d_i(t))`` where ``d_i`` is the distance
   from ``t`` to the segment's plateau: its central 40 % for a phone; for silence all of it
   but the ``SIL_MARGIN_S`` (60 ms) next to speech (a silence at the start or end of the clip
   reaches the clip's edge: nothing to coarticulate with there). The weights are
   ``sum_i D_i T_i / sum_i D_i``. A pause dominates strongly and decays fast (``alpha = 8``
   scaled down for gaps shorter than 200 ms, ``theta = 40``), so the mouth is closed in every
   pause longer than about 150 ms and opens only in the last ~60 ms before speech.
3. Bilabial seal: a separate closure channel ``c(t)`` in [0, 1] is 1 over the core of every
   /p b m/ (its central 70 %, at least one frame wide, reaching into an adjacent pause:
   :func:`seal_cores`) with raised-cosine ramps of
   ``40 ms * smoothness``. Then ``mouthClose = c * jawOpen`` (equal weights seal the lips on
   the face asset), the lip-parting shapes (funnel, lower-down, upper-up, shrug-upper) are
   scaled by ``1 - c`` and ``mouthPress`` rises by ``0.3 c``: the lip gap is ~0 at the
   closure whatever the jaw does.
4. ``rest_jaw`` adds to jawOpen and mouthClose together (teeth apart, lips together),
   ``asymmetry`` tilts every Left/Right pair, and weights are clipped to [0, 1].

Silence targets the rest pose, so the mouth closes smoothly into pauses.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields

import numpy as np

from memorytalker.errors import MemoryTalkerError

from .phones import BILABIALS, PHONES, frame_times

ARKIT_NAMES: tuple[str, ...] = (
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight", "eyeBlinkLeft", "eyeBlinkRight",
    "eyeLookDownLeft", "eyeLookDownRight", "eyeLookInLeft", "eyeLookInRight",
    "eyeLookOutLeft", "eyeLookOutRight", "eyeLookUpLeft", "eyeLookUpRight", "eyeSquintLeft",
    "eyeSquintRight", "eyeWideLeft", "eyeWideRight", "jawForward", "jawLeft", "jawOpen",
    "jawRight", "mouthClose", "mouthDimpleLeft", "mouthDimpleRight", "mouthFrownLeft",
    "mouthFrownRight", "mouthFunnel", "mouthLeft", "mouthLowerDownLeft", "mouthLowerDownRight",
    "mouthPressLeft", "mouthPressRight", "mouthPucker", "mouthRight", "mouthRollLower",
    "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthSmileLeft", "mouthSmileRight",
    "mouthStretchLeft", "mouthStretchRight", "mouthUpperUpLeft", "mouthUpperUpRight",
    "noseSneerLeft", "noseSneerRight", "tongueOut",
)
"""The 52 ARKit names in the order of the face asset (``FaceAsset.blendshape_names``)."""

VISEMES: tuple[str, ...] = (
    "sil", "PP", "FF", "TH", "DD", "KK", "CH", "SS", "RR", "WW", "YY", "HH",
    "AA", "EH", "IY", "OH", "UW", "ER",
)
"""Viseme classes: silence, 11 consonant and 6 vowel classes."""

PHONE_VISEMES: dict[str, tuple[str, ...]] = {
    "sil": ("sil",),
    "p": ("PP",), "b": ("PP",), "m": ("PP",),
    "f": ("FF",), "v": ("FF",), "th": ("TH",), "dh": ("TH",),
    "t": ("DD",), "d": ("DD",), "n": ("DD",), "l": ("DD",),
    "k": ("KK",), "g": ("KK",), "ng": ("KK",),
    "ch": ("CH",), "jh": ("CH",), "sh": ("CH",), "zh": ("CH",),
    "s": ("SS",), "z": ("SS",), "r": ("RR",), "w": ("WW",), "y": ("YY",), "hh": ("HH",),
    "aa": ("AA",), "ah": ("AA",), "ae": ("EH",), "eh": ("EH",), "iy": ("IY",), "ih": ("IY",),
    "ao": ("OH",), "uw": ("UW",), "uh": ("UW",), "er": ("ER",),
    "ay": ("AA", "IY"), "aw": ("AA", "UW"), "ey": ("EH", "IY"), "ow": ("OH", "UW"),
    "oy": ("OH", "IY"),
}
"""Inventory phone -> viseme(s); two visemes for a diphthong."""

# Targets use "mouthSmile" etc. for a symmetric Left/Right pair.
VISEME_TARGETS: dict[str, dict[str, float]] = {
    "sil": {"mouthPress": 0.1},
    "PP": {"jawOpen": 0.10, "mouthPress": 0.1},
    "FF": {"jawOpen": 0.07, "mouthRollLower": 0.55, "mouthUpperUp": 0.3, "mouthShrugUpper": 0.15},
    "TH": {"jawOpen": 0.14, "tongueOut": 0.35, "mouthUpperUp": 0.1},
    "DD": {"jawOpen": 0.16, "mouthStretch": 0.1},
    "KK": {"jawOpen": 0.20, "mouthStretch": 0.05},
    "CH": {"jawOpen": 0.10, "mouthFunnel": 0.35, "mouthPucker": 0.2, "mouthUpperUp": 0.15,
           "mouthLowerDown": 0.15},
    "SS": {"jawOpen": 0.05, "mouthStretch": 0.3, "mouthSmile": 0.2, "mouthUpperUp": 0.1,
           "mouthLowerDown": 0.1},
    "RR": {"jawOpen": 0.12, "mouthPucker": 0.35, "mouthFunnel": 0.25},
    "WW": {"jawOpen": 0.08, "mouthPucker": 0.8, "mouthFunnel": 0.25},
    "YY": {"jawOpen": 0.10, "mouthSmile": 0.35, "mouthStretch": 0.15},
    "HH": {"jawOpen": 0.25},
    "AA": {"jawOpen": 0.60, "mouthLowerDown": 0.3, "mouthUpperUp": 0.1},
    "EH": {"jawOpen": 0.40, "mouthStretch": 0.3, "mouthLowerDown": 0.2, "mouthSmile": 0.1},
    "IY": {"jawOpen": 0.12, "mouthSmile": 0.5, "mouthStretch": 0.25},
    "OH": {"jawOpen": 0.38, "mouthFunnel": 0.55, "mouthPucker": 0.2},
    "UW": {"jawOpen": 0.10, "mouthPucker": 0.75, "mouthFunnel": 0.35},
    "ER": {"jawOpen": 0.20, "mouthFunnel": 0.35, "mouthPucker": 0.3},
}
"""ARKit targets per viseme (weights in [0, 1], before style)."""

PHONE_TWEAKS: dict[str, dict[str, float]] = {
    "ah": {"jawOpen": 0.45, "mouthLowerDown": 0.2},
    "ae": {"jawOpen": 0.50},
    "ih": {"jawOpen": 0.18, "mouthSmile": 0.35},
    "uh": {"jawOpen": 0.20, "mouthPucker": 0.4},
    "l": {"jawOpen": 0.22},
    "n": {"jawOpen": 0.13},
    "m": {"mouthPress": 0.05},
}
"""Per-phone replacements of viseme target entries (single-viseme phones only)."""

DOMINANCE: dict[str, tuple[float, float]] = {
    "sil": (8.0, 40.0), "PP": (3.0, 30.0), "FF": (2.5, 25.0), "TH": (1.2, 25.0),
    "DD": (0.6, 25.0), "KK": (0.5, 25.0), "CH": (1.5, 22.0), "SS": (1.0, 25.0),
    "RR": (1.0, 20.0), "WW": (2.0, 20.0), "YY": (0.8, 25.0), "HH": (0.2, 20.0),
    "AA": (1.0, 15.0), "EH": (1.0, 15.0), "IY": (1.0, 15.0), "OH": (1.2, 15.0),
    "UW": (1.5, 15.0), "ER": (1.0, 15.0),
}
"""(alpha magnitude, theta decay rate in 1/s) of each viseme's dominance function."""

OPEN_CHANNELS = ("jawOpen", "mouthLowerDownLeft", "mouthLowerDownRight",
                 "mouthUpperUpLeft", "mouthUpperUpRight")
ROUND_CHANNELS = ("mouthFunnel", "mouthPucker")
SPREAD_CHANNELS = ("mouthSmileLeft", "mouthSmileRight", "mouthStretchLeft", "mouthStretchRight")
PARTING_CHANNELS = ("mouthFunnel", "mouthLowerDownLeft", "mouthLowerDownRight",
                    "mouthUpperUpLeft", "mouthUpperUpRight", "mouthShrugUpper")
SIL_MARGIN_S = 0.06
SEAL_PRESS = 0.3
SEAL_RAMP_S = 0.04
DIPHTHONG_SPLIT = 0.55


@dataclass(frozen=True)
class SpeakingStyle:
    """A speaker's hidden speaking style (see :mod:`memorytalker.data.synth` for how the
    corpus derives it from the audible voice).

    amplitude: scale of the mouth-opening shapes (jawOpen, lower-down, upper-up); 1 = nominal.
    protrusion: -1 (spread: smile/stretch x1.5, funnel/pucker x0.5) .. +1 (protruded).
    smoothness: coarticulation width factor (dominance decay ``theta / smoothness``,
        closure ramps ``x smoothness``); 1 = nominal, larger = smoother.
    lead_s: seconds the face leads the audio (negative: lags).
    asymmetry: Left shapes x(1 + a), Right x(1 - a).
    rest_jaw: jawOpen (with equal mouthClose, lips together) added everywhere.
    """

    amplitude: float = 1.0
    protrusion: float = 0.0
    smoothness: float = 1.0
    lead_s: float = 0.0
    asymmetry: float = 0.0
    rest_jaw: float = 0.0

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: Mapping[str, float]) -> SpeakingStyle:
        return cls(**{f.name: float(d[f.name]) for f in fields(cls) if f.name in d})


STYLE_PARAMETERS: tuple[str, ...] = tuple(f.name for f in fields(SpeakingStyle))


def _expand(target: Mapping[str, float], names: Sequence[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for k, v in target.items():
        if k in names:
            out[k] = v
        elif f"{k}Left" in names:
            out[f"{k}Left"] = v
            out[f"{k}Right"] = v
        else:
            raise MemoryTalkerError(f"viseme target {k!r} is not an ARKit blendshape name")
    return out


def viseme_segments(phones: Sequence[tuple[str, float, float]]
                    ) -> list[tuple[str, str, float, float]]:
    """``[(viseme, phone, start_s, end_s)]`` for inventory phones (diphthongs split)."""
    out = []
    for phone, start, end in phones:
        start, end = float(start), float(end)
        if end <= start:
            continue
        try:
            vis = PHONE_VISEMES[phone]
        except KeyError:
            raise MemoryTalkerError(f"phone {phone!r} is not in the inventory {PHONES}") from None
        if len(vis) == 1:
            out.append((vis[0], phone, start, end))
        else:
            mid = start + DIPHTHONG_SPLIT * (end - start)
            out.append((vis[0], phone, start, mid))
            out.append((vis[1], phone, mid, end))
    return out


def arkit_weights(phones: Sequence[tuple[str, float, float]], n_frames: int, fps: float = 30.0,
                  style: SpeakingStyle = SpeakingStyle(),
                  blendshape_names: Sequence[str] = ARKIT_NAMES,
                  rng: np.random.Generator | None = None, jitter: float = 0.04) -> np.ndarray:
    """ARKit weights (T, 52) float32 in [0, 1] for inventory phones ``[(phone, start_s, end_s)]``.

    Args:
        phones: inventory phones with times in seconds (as ``Utterance.phones``).
        n_frames: T; frame ``k`` is sampled at ``(k + 0.5) / fps + style.lead_s``.
        style: the speaker's :class:`SpeakingStyle`.
        blendshape_names: the 52 names in the face asset's order.
        rng: optional generator for a per-segment target jitter (relative std ``jitter``).
    """
    names = tuple(blendshape_names)
    if set(names) != set(ARKIT_NAMES) or len(names) != len(ARKIT_NAMES):
        raise MemoryTalkerError("blendshape_names must be the 52 ARKit names")
    ix = {n: i for i, n in enumerate(names)}
    n_frames = int(n_frames)
    t = frame_times(n_frames, fps) + float(style.lead_s)
    segs = viseme_segments(phones)
    w = np.zeros((n_frames, len(names)), dtype=np.float64)
    if not segs or n_frames == 0:
        return w.astype(np.float32)

    def idx(channels: Sequence[str]) -> list[int]:
        return [ix[c] for c in channels]

    open_i, round_i, spread_i = idx(OPEN_CHANNELS), idx(ROUND_CHANNELS), idx(SPREAD_CHANNELS)
    smooth = max(float(style.smoothness), 1e-3)
    targets = np.zeros((len(segs), len(names)))
    alpha = np.zeros(len(segs))
    theta = np.zeros(len(segs))
    lo = np.zeros(len(segs))
    hi = np.zeros(len(segs))
    first, last = segs[0][2], segs[-1][3]
    for i, (vis, phone, s, e) in enumerate(segs):
        tgt = dict(VISEME_TARGETS[vis])
        if len(PHONE_VISEMES[phone]) == 1:
            tgt.update(PHONE_TWEAKS.get(phone, {}))
        for k, v in _expand(tgt, names).items():
            targets[i, ix[k]] = v
        gain = 1.0 if rng is None else float(np.clip(1.0 + jitter * rng.standard_normal(), 0.8, 1.2))
        targets[i, open_i] *= style.amplitude * gain
        targets[i, round_i] *= 1.0 + 0.5 * style.protrusion
        targets[i, spread_i] *= 1.0 - 0.5 * style.protrusion
        alpha[i], theta[i] = DOMINANCE[vis]
        if vis == "sil":  # a short gap between words barely counts, a pause fully
            alpha[i] *= float(np.clip((e - s - 0.04) / 0.16, 0.05, 1.0))
            a = s if s <= first else s + SIL_MARGIN_S
            b = e if e >= last else e - SIL_MARGIN_S
            lo[i], hi[i] = (a, b) if a <= b else (0.5 * (s + e),) * 2
        else:
            lo[i], hi[i] = s + 0.3 * (e - s), e - 0.3 * (e - s)
    dist = np.maximum(0.0, np.maximum(lo[None] - t[:, None], t[:, None] - hi[None]))  # (T, S)
    dom = alpha[None] * np.exp(-(theta[None] / smooth) * dist)
    eps = 1e-9
    w = (dom @ targets) / (dom.sum(axis=1, keepdims=True) + eps)

    # bilabial seal
    closure = np.zeros(n_frames)
    ramp = SEAL_RAMP_S * smooth
    for c0, c1 in seal_cores(phones, fps):
        d = np.maximum(c0 - t, t - c1)
        val = np.where(d <= 0, 1.0, np.where(d < ramp, 0.5 * (1 + np.cos(np.pi * d / ramp)), 0.0))
        closure = np.maximum(closure, val)
    jaw, close = ix["jawOpen"], ix["mouthClose"]
    for ch in PARTING_CHANNELS:
        w[:, ix[ch]] *= 1.0 - closure
    for ch in ("mouthPressLeft", "mouthPressRight"):
        w[:, ix[ch]] += SEAL_PRESS * closure
    w[:, jaw] += style.rest_jaw
    w[:, close] = closure * w[:, jaw] + (1.0 - closure) * style.rest_jaw
    if style.asymmetry:
        for n in names:
            if n.endswith("Left") and n[:-4] + "Right" in ix:
                w[:, ix[n]] *= 1.0 + style.asymmetry
                w[:, ix[n[:-4] + "Right"]] *= 1.0 - style.asymmetry
    return np.clip(w, 0.0, 1.0).astype(np.float32)


def seal_cores(phones: Sequence[tuple[str, float, float]], fps: float = 30.0
               ) -> list[tuple[float, float]]:
    """``[(start_s, end_s)]`` where the lips are fully sealed: the central 70 % of every
    /p b m/ (at least one frame wide), reaching ``SIL_MARGIN_S`` into a pause before or
    after it (lips closed at rest stay closed into an utterance-initial /b/ and after a
    final /m/)."""
    out = []
    min_half = 0.5 / fps + 0.002
    items = [(p, float(s), float(e)) for p, s, e in phones if float(e) > float(s)]
    for k, (phone, s, e) in enumerate(items):
        if phone not in BILABIALS:
            continue
        c, core = 0.5 * (s + e), max(0.35 * (e - s), min_half)
        c0, c1 = c - core, c + core
        if k > 0 and items[k - 1][0] == "sil":
            c0 = min(c0, max(items[k - 1][1], items[k - 1][2] - SIL_MARGIN_S))
        if k + 1 < len(items) and items[k + 1][0] == "sil":
            c1 = max(c1, min(items[k + 1][2], items[k + 1][1] + SIL_MARGIN_S))
        out.append((c0, c1))
    return out


def seal_mask(phones: Sequence[tuple[str, float, float]], n_frames: int, fps: float = 30.0,
              lead_s: float = 0.0) -> np.ndarray:
    """(T,) bool: frames whose sample time lies in a :func:`seal_cores` interval, i.e. where
    :func:`arkit_weights` fully seals the lips."""
    t = frame_times(int(n_frames), fps) + lead_s
    m = np.zeros(int(n_frames), dtype=bool)
    for c0, c1 in seal_cores(phones, fps):
        m |= (t >= c0) & (t <= c1)
    return m
