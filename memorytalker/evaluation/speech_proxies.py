"""Lip figures that judge a prediction on phone-aligned speech without ground-truth motion.

For real recordings there is no ground-truth mesh, only the audio and a phone alignment, so
the default model is judged by four figures of its lip gap (:meth:`FaceAsset.lip_gap`, mm,
30 fps) against the phones (:func:`lip_figures`, targets in :data:`TARGETS`):

1. **bilabial closure**: for every /m b p/, the tightest frame (the smallest gap over the
   frames whose centre lies in the phone, or the frame nearest its centre): each should be
   <= 2.5 mm (:data:`BILABIAL_CLOSED_MM`; a seal is ~1 mm on the bundled face); the share
   that is, and the median and worst tightest gap;
2. **open vowels**: for every open vowel (/aa ae ao aw ay/; /ah/ is left out because
   aligners give schwa the same label), the widest frame; their mean should be >= 8 mm, and
   hardly any should peak under 4 mm (:data:`OPEN_VOWEL_OPEN_MM`);
3. **leading silence**: the widest frame of the silence before the first phone, up to
   ``LEAD_GUARD_S`` (100 ms) before it (natural anticipation): <= 2.5 mm;
4. **envelope following**: Pearson r between the lip gap and the speech envelope (RMS in
   dB over 50 ms windows centred on the frames, floored 50 dB below the loudest), over all
   frames: the mouth should open when the speech is loud.

:func:`phone_extremes` finds each bilabial's tightest and each open vowel's widest frame:
the one place both the figures and the per-phone lip-sync check
(:mod:`memorytalker.evaluation.lipsync`, ``memorytalker lipsync``, the studio) take them from.
Alignment files are read by :func:`memorytalker.data.alignment.read_alignment` (TextGrid,
label, JSON). ``scripts/real_speech_proxies.py`` runs a checkpoint on a wav, aligns a
transcript with pocketsphinx when no alignment file is given, and prints the figures.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from memorytalker.errors import MemoryTalkerError
from memorytalker.phonetics.phones import BILABIALS, fill_silence, frame_times

OPEN_VOWELS = frozenset({"aa", "ae", "ao", "aw", "ay"})
LEAD_GUARD_S = 0.1
BILABIAL_CLOSED_MM = 2.5
"""A bilabial is closed when its tightest frame's lip gap is at most this (mm)."""
OPEN_VOWEL_OPEN_MM = 4.0
"""An open vowel has opened when its widest frame's lip gap is at least this (mm; issue 25:
no more than 5% of them may peak under it)."""
TARGETS: dict[str, tuple[str, float]] = {
    "bilabial_worst_mm": ("<=", BILABIAL_CLOSED_MM),
    "open_vowel_mean_mm": (">=", 8.0),
    "leading_silence_max_mm": ("<=", 2.5),
}
"""Targets (issue 10, "real human speech"): every bilabial's tightest frame, the mean of the
open vowels' widest frames, the leading silence. The envelope correlation has no threshold."""

def envelope_db(wav: np.ndarray, n_frames: int, fps: float = 30.0, sr: int = 16000,
                window_s: float = 0.05, floor_db: float = 50.0) -> np.ndarray:
    """(T,) speech envelope: RMS in dB of ``window_s`` windows centred on the frame centres,
    floored ``floor_db`` below the loudest frame."""
    x = np.asarray(wav, np.float64)
    half = int(round(window_s * sr / 2))
    centres = np.round(frame_times(n_frames, fps) * sr).astype(np.int64)
    energy = np.concatenate([[0.0], np.cumsum(x * x)])        # window sums by differences
    lo = np.clip(centres - half, 0, x.size)
    hi = np.clip(centres + half, 0, x.size)
    n = hi - lo
    mean = (energy[hi] - energy[lo]) / np.maximum(n, 1)
    out = np.where(n > 0, 10 * np.log10(np.maximum(mean, 0.0) + 1e-12), -120.0)
    return np.maximum(out, out.max() - floor_db)


def _frames_in(t: np.ndarray, s: float, e: float) -> np.ndarray:
    idx = np.flatnonzero((t >= s) & (t < e))
    if idx.size == 0:
        idx = np.array([int(np.clip(np.argmin(np.abs(t - 0.5 * (s + e))), 0, len(t) - 1))])
    return idx


def phone_kind(phone: str) -> str | None:
    """"bilabial" (/m b p/), "open vowel" (:data:`OPEN_VOWELS`) or None for an inventory phone."""
    return "bilabial" if phone in BILABIALS else ("open vowel" if phone in OPEN_VOWELS else None)


def phone_extremes(gap_mm: np.ndarray, phones: Sequence[tuple[str, float, float]], fps: float = 30.0
                   ) -> list[tuple[int, str, int, float]]:
    """Each bilabial's tightest and each open vowel's widest frame.

    Args:
        gap_mm: (T,) lip gap in mm at ``fps``.
        phones: inventory phones ``[(phone, start_s, end_s)]`` (only the first three fields
            of each entry are read).
    Returns:
        ``[(index into phones, "bilabial" | "open vowel", frame, gap_mm at that frame)]`` in
        the order of ``phones``; a phone covers the frames whose centre lies in it (or, when
        none does, the frame nearest its middle).
    """
    gap = np.asarray(gap_mm, np.float64).reshape(-1)
    t = frame_times(len(gap), fps)
    out = []
    for i, entry in enumerate(phones):
        kind = phone_kind(entry[0])
        if kind is not None:
            idx = _frames_in(t, float(entry[1]), float(entry[2]))
            k = int(idx[np.argmin(gap[idx])] if kind == "bilabial" else idx[np.argmax(gap[idx])])
            out.append((i, kind, k, float(gap[k])))
    return out


def bilabial_tightest(gap: np.ndarray, phones: Sequence[tuple[str, float, float]],
                      fps: float = 30.0) -> list[float]:
    """The tightest lip gap (in ``gap``'s unit) of every /m b p/ of ``phones`` (figure 1 of
    the module docstring, :func:`phone_extremes`; :mod:`memorytalker.evaluation.evaluate`
    uses it on the synthetic corpus's ground truth too)."""
    return [g for _, kind, _, g in phone_extremes(gap, phones, fps) if kind == "bilabial"]


def lip_figures(gap_mm: np.ndarray, phones: Sequence[tuple[str, float, float]], wav: np.ndarray,
                fps: float = 30.0, sr: int = 16000) -> dict[str, Any]:
    """The four figures of the module docstring for one clip.

    Args:
        gap_mm: (T,) lip gap of the prediction in mm at ``fps``.
        phones: inventory phones ``[(phone, start_s, end_s)]`` (holes are silence).
        wav: (N,) the clip's audio at ``sr`` (for the envelope).
    Returns:
        ``bilabial_mm`` (tightest frame of each /m b p/), ``bilabial_worst_mm``,
        ``bilabial_median_mm``, ``bilabial_mean_mm``, ``bilabials_ok`` (share <= 2.5 mm),
        ``open_vowel_mm`` (widest frame of each open vowel), ``open_vowel_mean_mm``,
        ``open_vowels_low`` (share under 4 mm), ``leading_silence_max_mm`` (None without
        100 ms of leading silence), ``leading_silence_mean_mm``, ``envelope_r``, ``n_frames``.
    """
    gap = np.asarray(gap_mm, np.float64).reshape(-1)
    n = len(gap)
    if n < 2 or not np.all(np.isfinite(gap)):
        raise MemoryTalkerError("lip_figures: need at least 2 finite lip-gap frames")
    t = frame_times(n, fps)
    ph = fill_silence(phones, n / fps)
    ext = phone_extremes(gap, ph, fps)
    bil = [g for _, kind, _, g in ext if kind == "bilabial"]
    opn = [g for _, kind, _, g in ext if kind == "open vowel"]
    first = next((s for p, s, _ in ph if p != "sil"), None)
    lead = gap[t < first - LEAD_GUARD_S] if first is not None else gap[:0]
    env = envelope_db(wav, n, fps, sr)
    r = float(np.corrcoef(gap, env)[0, 1]) if np.std(gap) > 0 and np.std(env) > 0 else float("nan")
    return {
        "bilabial_mm": [round(b, 3) for b in bil],
        "bilabial_worst_mm": max(bil) if bil else None,
        "bilabial_median_mm": float(np.median(bil)) if bil else None,
        "bilabial_mean_mm": float(np.mean(bil)) if bil else None,
        "bilabials_ok": float(np.mean(np.array(bil) <= BILABIAL_CLOSED_MM)) if bil else None,
        "open_vowel_mm": [round(o, 3) for o in opn],
        "open_vowel_mean_mm": float(np.mean(opn)) if opn else None,
        "open_vowels_low": float(np.mean(np.array(opn) < OPEN_VOWEL_OPEN_MM)) if opn else None,
        "leading_silence_max_mm": float(lead.max()) if lead.size else None,
        "leading_silence_mean_mm": float(lead.mean()) if lead.size else None,
        "envelope_r": r,
        "n_frames": n,
    }


def meets(figures: dict[str, Any]) -> dict[str, bool | None]:
    """Per target of :data:`TARGETS`: met (True/False) or not measurable (None)."""
    out: dict[str, bool | None] = {}
    for key, (op, limit) in TARGETS.items():
        v = figures.get(key)
        out[key] = None if v is None else (v <= limit if op == "<=" else v >= limit)
    return out
