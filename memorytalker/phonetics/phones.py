"""The unified phone inventory and the maps from engine phone symbols into it.

``PHONES`` is the model's slot inventory: memory slot ``k`` of MemoryTalker stands for phone
``PHONES[k]``. It is the 39 phones of the CMU/ARPAbet set (lower case, stress removed) plus
``"sil"`` at index 0, in a fixed order. **Keep it stable**: checkpoints store slot counts and the
debugger labels slots with these names; append, never reorder.

Two separate maps lead into it (mixing them mis-maps, e.g. espeak ``"a"`` is /ae/ while ARPAbet
``"aa"`` is /ah/ as in *father*):

- :data:`ESPEAK_MAP`: espeak-ng English phoneme mnemonics (voices ``en``, ``en-us`` and their
  ``+variants``) -> inventory phones;
- :data:`ARPABET_MAP`: ARPAbet as printed by flite and Festival (``pau``, ``ax``, ...) ->
  inventory phones.

A map value is a tuple of inventory phones: one phone, several phones (an r-coloured or
syllabic espeak vowel such as ``"@L"`` = /ah l/ splits its duration equally), or the empty
tuple, meaning "no sound of its own: the time belongs to the phone before" (espeak's linking
mark ``";"``).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from memorytalker.errors import MemoryTalkerError

PHONES: tuple[str, ...] = (
    "sil",
    # vowels (15)
    "aa", "ae", "ah", "ao", "aw", "ay", "eh", "er", "ey", "ih", "iy", "ow", "oy", "uh", "uw",
    # consonants (24)
    "b", "ch", "d", "dh", "f", "g", "hh", "jh", "k", "l", "m", "n", "ng", "p", "r", "s", "sh",
    "t", "th", "v", "w", "y", "z", "zh",
)
"""Unified phone inventory; index 0 is silence. 40 entries."""

PHONE_INDEX: dict[str, int] = {p: i for i, p in enumerate(PHONES)}
SIL = 0
VOWELS: frozenset[str] = frozenset(PHONES[1:16])
BILABIALS: frozenset[str] = frozenset({"p", "b", "m"})


def _m(*phones: str) -> tuple[str, ...]:
    for p in phones:
        assert p in PHONE_INDEX, p
    return tuple(phones)


ARPABET_MAP: dict[str, tuple[str, ...]] = {p: _m(p) for p in PHONES[1:]}
ARPABET_MAP.update({
    "pau": _m("sil"), "sil": _m("sil"), "h#": _m("sil"), "brth": _m("sil"), "sp": _m("sil"),
    "ax": _m("ah"), "axr": _m("er"), "ix": _m("ih"), "ux": _m("uw"), "dx": _m("d"),
    "el": _m("ah", "l"), "em": _m("ah", "m"), "en": _m("ah", "n"), "nx": _m("n"),
    "hv": _m("hh"), "q": _m("sil"),
})
"""ARPAbet (flite, CMUdict; lower case, stress digits removed first) -> inventory phones."""

ESPEAK_MAP: dict[str, tuple[str, ...]] = {
    # pauses
    "_": _m("sil"), "_:": _m("sil"), "_!": _m("sil"), "_^_": _m("sil"), "_|": _m("sil"),
    # linking mark between vowels: no sound of its own
    ";": (),
    # plosives, affricates
    "p": _m("p"), "b": _m("b"), "t": _m("t"), "d": _m("d"), "k": _m("k"), "g": _m("g"),
    "t#": _m("d"), "d#": _m("d"), "t2": _m("t"), "d2": _m("d"), "?": _m("t"), "t[": _m("t"),
    "tS": _m("ch"), "dZ": _m("jh"),
    # fricatives
    "f": _m("f"), "v": _m("v"), "T": _m("th"), "D": _m("dh"), "s": _m("s"), "z": _m("z"),
    "S": _m("sh"), "Z": _m("zh"), "h": _m("hh"), "x": _m("hh"), "s2": _m("s"), "z2": _m("z"),
    # nasals, approximants
    "m": _m("m"), "n": _m("n"), "N": _m("ng"), "n-": _m("ah", "n"), "m-": _m("ah", "m"),
    "l": _m("l"), "l/": _m("l"), "l/2": _m("l"), "L": _m("l"), "r": _m("r"), "r-": _m("r"),
    "w": _m("w"), "j": _m("y"), "W": _m("w"), "w#": _m("w"),
    # schwas
    "@": _m("ah"), "@2": _m("ah"), "@5": _m("ah"), "@-": _m("ah"), "a#": _m("ah"),
    "@L": _m("ah", "l"), "@r": _m("er"), "3": _m("er"), "3:": _m("er"), "3:r": _m("er"),
    # monophthongs
    "a": _m("ae"), "aa": _m("ae"), "a2": _m("ae"), "A:": _m("aa"), "A": _m("aa"),
    "0": _m("aa"), "0#": _m("aa"), "O": _m("ao"), "O:": _m("ao"), "O2": _m("ao"),
    "V": _m("ah"), "e": _m("eh"), "E": _m("eh"), "E2": _m("eh"),
    "i": _m("iy"), "i:": _m("iy"), "I": _m("ih"), "I2": _m("ih"), "I#": _m("ih"),
    "u:": _m("uw"), "U": _m("uh"), "u": _m("uw"),
    # diphthongs
    "eI": _m("ey"), "aI": _m("ay"), "aI2": _m("ay"), "aU": _m("aw"), "OI": _m("oy"), "oU": _m("ow"),
    "o": _m("ow"), "o:": _m("ow"), "@U": _m("ow"), "oU#": _m("ow"),
    # r-coloured / centring vowels
    "A@": _m("aa", "r"), "A@r": _m("aa", "r"), "e@": _m("eh", "r"), "i@": _m("ih", "r"),
    "i@3": _m("ih", "r"), "o@": _m("ao", "r"), "O@": _m("ao", "r"), "0@": _m("ao", "r"),
    "U@": _m("uh", "r"), "VR": _m("ah", "r"), "aI@": _m("ay", "er"), "aU@": _m("aw", "er"), "aI3": _m("ay", "er"),
    "aU3": _m("aw", "er"), "I@": _m("ih", "r"),
}
"""espeak-ng English phoneme mnemonics (as in ``espeak-ng -x`` and phoneme events) of every
accent in :data:`memorytalker.data.voices.ESPEAK_ACCENTS` (Scottish ``aI2 VR w#``, Caribbean
dental ``t[``)."""

_STRESS = re.compile(r"[0-2]$")


def map_symbol(symbol: str, engine: str) -> tuple[str, ...]:
    """Inventory phones for one engine symbol (see the module docstring for the tuple).

    Raises ``MemoryTalkerError`` for a symbol the map does not know.
    """
    if engine == "espeak":
        table, key = ESPEAK_MAP, symbol
    elif engine in ("flite", "festival", "arpabet"):
        table, key = ARPABET_MAP, _STRESS.sub("", symbol.lower())
    else:
        raise MemoryTalkerError(f"unknown speech engine {engine!r} (espeak, flite or festival)")
    try:
        return table[key]
    except KeyError:
        raise MemoryTalkerError(
            f"phone symbol {symbol!r} of engine {engine!r} is not in the phone map "
            f"(memorytalker/phonetics/phones.py)") from None


def map_phones(raw: Sequence[tuple[str, float, float]], engine: str
               ) -> list[tuple[str, float, float]]:
    """Map engine phones ``[(symbol, start_s, end_s)]`` into the inventory.

    Multi-phone symbols split their interval equally; empty mappings extend the phone before;
    zero-length results are dropped and consecutive ``sil`` merged. The output keeps the
    time span of the input.
    """
    out: list[list] = []
    for sym, start, end in raw:
        start, end = float(start), float(end)
        mapped = map_symbol(sym, engine)
        if not mapped:
            if out:
                out[-1][2] = max(out[-1][2], end)
            else:
                out.append(["sil", start, end])
            continue
        step = (end - start) / len(mapped)
        for i, p in enumerate(mapped):
            s, e = start + i * step, start + (i + 1) * step
            if out and p == "sil" and out[-1][0] == "sil" and abs(out[-1][2] - s) < 1e-9:
                out[-1][2] = e
                continue
            out.append([p, s, e])
    return [(p, s, e) for p, s, e in out if e > s]


def fill_silence(phones: Sequence[tuple[str, float, float]], duration_s: float
                 ) -> list[tuple[str, float, float]]:
    """``phones`` covering ``0 .. duration_s`` without holes: gaps (before the first phone,
    between phones, after the last) become ``sil``, merged with neighbouring ``sil``."""
    out: list[list] = []

    def add(p: str, s: float, e: float) -> None:
        if e <= s:
            return
        if out and p == "sil" and out[-1][0] == "sil" and s <= out[-1][2] + 1e-9:
            out[-1][2] = max(out[-1][2], e)
        else:
            out.append([p, s, e])

    t = 0.0
    for p, s, e in phones:
        s, e = float(s), float(e)
        if s > t + 1e-9:
            add("sil", t, s)
        add(p, max(s, t) if out else s, e)
        t = max(t, e)
    if duration_s > t + 1e-9:
        add("sil", t, float(duration_s))
    return [(p, s, e) for p, s, e in out]


def phone_index(phone: str | int) -> int:
    """Inventory index of ``phone`` (a name in :data:`PHONES` or an index)."""
    if isinstance(phone, (int, np.integer)):
        if not 0 <= int(phone) < len(PHONES):
            raise MemoryTalkerError(f"phone index {phone} out of range 0..{len(PHONES) - 1}")
        return int(phone)
    try:
        return PHONE_INDEX[phone]
    except KeyError:
        raise MemoryTalkerError(f"{phone!r} is not a phone of the inventory") from None


def frame_times(n_frames: int, fps: float = 30.0) -> np.ndarray:
    """Frame centre times ``(k + 0.5) / fps`` in seconds, (T,) float64."""
    return (np.arange(int(n_frames), dtype=np.float64) + 0.5) / float(fps)


def frame_phone_labels(phones: Iterable[Sequence[Any]], n_frames: int,
                       fps: float = 30.0) -> np.ndarray:
    """The phone at each frame centre, (T,) int64 indices into :data:`PHONES`.

    Frame ``k`` covers ``[k/fps, (k+1)/fps)``; its centre ``(k+0.5)/fps`` is labelled with the
    phone whose ``[start_s, end_s)`` interval contains it (the later phone wins on overlap),
    ``sil`` (0) where none does.
    """
    t = frame_times(n_frames, fps)
    labels = np.zeros(int(n_frames), dtype=np.int64)
    for phone, start, end in phones:
        idx = phone_index(phone)
        labels[(t >= float(start)) & (t < float(end))] = idx
    return labels
