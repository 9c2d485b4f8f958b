"""Phone alignments of a clip: ``[(phone, start_s, end_s)]`` in the phone inventory.

:func:`read_alignment` reads Praat TextGrid (the phone tier), label files (``start end
phone`` per line, seconds; HTK ``.lab`` in 100 ns units) and JSON (``[[phone, start, end],
...]``, ``[[word, phone, start, end], ...]`` as in ``../shared/real-speech``, or
``{"phones": ...}``: the ``CLIP.phones.json`` sidecar the studio reads beside a clip);
ARPAbet (with stress digits) and this project's inventory
(:data:`memorytalker.phonetics.phones.PHONES`) are understood, silence labels (``""``, ``sil``,
``sp``, ``spn``, ``<eps>``, ``+noise+``, ...) become ``sil``. :func:`read_alignment_words`
also gives each phone its word (a JSON row's, or the TextGrid word tier's interval around
the phone; None for label files and silences; pocketsphinx's ``the(2)`` read as ``the``); :func:`write_textgrid` writes
both tiers. Used by the real-speech proxies (``memorytalker.evaluation.speech_proxies``), the lip-sync
check (``memorytalker.evaluation.lipsync``) and the studio.
"""

from __future__ import annotations

import bisect
import json
import math
import re
from pathlib import Path

from memorytalker.errors import MemoryTalkerError
from memorytalker.phonetics.phones import PHONES, map_symbol
from memorytalker.utils.files import atomic_output, check_input_file

__all__ = ["AlignmentError", "normalise_phone", "spoken_word", "read_alignment", "read_alignment_words",
           "write_textgrid", "SIDECAR_SUFFIXES", "alignment_beside"]

SIDECAR_SUFFIXES = (".phones.json", ".TextGrid", ".lab")
"""Alignment files found beside a clip ``CLIP.wav`` (:func:`alignment_beside`), in this order:
the project's ``CLIP.phones.json`` (written for the bundled samples), an aligner's
``CLIP.TextGrid`` (Montreal Forced Aligner, Praat) or ``CLIP.lab``."""


def alignment_beside(audio: str | Path) -> Path | None:
    """The first existing ``CLIP<suffix>`` of :data:`SIDECAR_SUFFIXES` beside ``audio``, or None."""
    p = Path(audio)
    for suffix in SIDECAR_SUFFIXES:
        sidecar = p.with_name(p.stem + suffix)
        if sidecar.is_file():
            return sidecar
    return None

_SILENCE = re.compile(r"^(|sil|sp|spn|pau|<eps>|<sil>|<s>|</s>|\+.*\+|\[.*\]|#|_|h#|ns|noise|lg|br)$",
                      re.IGNORECASE)


def spoken_word(label: str) -> str | None:
    """A word label as spoken: pocketsphinx's alternate-pronunciation mark dropped
    (``"the(2)"`` -> ``"the"``); None for an empty or silence label."""
    w = re.sub(r"\(\d+\)$", "", str(label).strip())
    return None if not w or _SILENCE.match(w) else w


class AlignmentError(MemoryTalkerError):
    """An alignment file that cannot be read or names phones outside the inventory."""


def normalise_phone(label: str) -> str:
    """An aligner's phone label -> an inventory phone (silences -> ``sil``)."""
    lab = label.strip()
    if _SILENCE.match(lab):
        return "sil"
    low = re.sub(r"[0-2]$", "", lab.lower())
    if low in PHONES:
        return low
    try:
        mapped = map_symbol(lab, "arpabet")
    except MemoryTalkerError:
        raise AlignmentError(f"unknown phone label {label!r}: neither ARPAbet nor an inventory "
                             f"phone ({', '.join(PHONES)})") from None
    return mapped[0] if mapped else "sil"


def _textgrid_tiers(text: str) -> list[tuple[str, list[tuple[str, float, float]]]]:
    """``[(tier name, [(label, xmin, xmax)])]`` of the interval tiers of a long-format TextGrid."""
    tiers = re.split(r"\n\s*item\s*\[\d+\]\s*:", text)
    if len(tiers) < 2:
        raise AlignmentError("no tier found (expected a long-format Praat TextGrid)")
    out = []
    for tier in tiers[1:]:
        name = re.search(r'name\s*=\s*"([^"]*)"', tier)
        ivs = re.findall(r'xmin\s*=\s*([-\d.eE+]+)\s*xmax\s*=\s*([-\d.eE+]+)\s*text\s*=\s*"((?:[^"]|"")*)"', tier)
        if ivs:
            out.append((name.group(1) if name else "",
                        [(t.replace('""', '"'), float(a), float(b)) for a, b, t in ivs]))
    if not out:
        raise AlignmentError("the TextGrid has no interval tier")
    return out


def _read_textgrid(text: str) -> list[tuple[str, float, float, str | None]]:
    """The phone tier (a tier named "phone(s)", else the first interval tier), each interval
    with the label of the word tier's (a tier named "word(s)") interval around its middle."""
    tiers = _textgrid_tiers(text)
    phones = next((iv for name, iv in tiers if re.search(r"phone", name, re.IGNORECASE)), tiers[0][1])
    words = sorted(next((iv for name, iv in tiers if re.search(r"word", name, re.IGNORECASE)), []),
                   key=lambda iv: iv[1])
    starts = [a for _, a, _ in words]

    def word_at(t: float) -> str | None:
        k = bisect.bisect_right(starts, t) - 1
        if k < 0:
            return None
        lab, a, b = words[k]
        return spoken_word(lab) if a <= t < b else None

    return [(lab, a, b, word_at(0.5 * (a + b))) for lab, a, b in phones]


def read_alignment(path: str | Path, *, require_phone: bool = True) -> list[tuple[str, float, float]]:
    """Inventory phones ``[(phone, start_s, end_s)]`` of an alignment file (see the module
    docstring for the formats); zero-length intervals are dropped. Raises
    :class:`AlignmentError` naming the file and the entry: unreadable, an unknown label, times
    that are not finite or not ``0 <= start <= end``, or (``require_phone``) only silence."""
    return [(p, s, e) for p, s, e, _ in read_alignment_words(path, require_phone=require_phone)]


def read_alignment_words(path: str | Path, *, require_phone: bool = True
                         ) -> list[tuple[str, float, float, str | None]]:
    """:func:`read_alignment` with each phone's word: ``[(phone, start_s, end_s, word)]``,
    ``word`` None where the file names none (label files, silences)."""
    p = check_input_file(path, AlignmentError, "alignment")
    try:
        text = p.read_text(encoding="utf-8-sig", errors="strict")
    except FileNotFoundError:
        raise AlignmentError(f"{p}: no such alignment file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise AlignmentError(f"{p}: cannot read the alignment ({err})") from None
    try:
        if p.suffix.lower() == ".textgrid" or text.lstrip().startswith('File type = "ooTextFile"'):
            raw = _read_textgrid(text)
        elif p.suffix.lower() == ".json":
            raw = _read_json(text)
        else:
            rows = [line.split() for line in text.splitlines() if line.strip() and not line.startswith("#")]
            vals = [(float(r[0]), float(r[1]), r[2] if len(r) > 2 else "") for r in rows]
            htk = p.suffix.lower() == ".lab" and vals and max(b for _, b, _ in vals) > 1e4
            scale = 1e-7 if htk else 1.0
            raw = [(lab, a * scale, b * scale, None) for a, b, lab in vals]
        phones = []
        for i, (lab, s, e, word) in enumerate(raw):
            if not (math.isfinite(s) and math.isfinite(e) and 0.0 <= s <= e):
                raise AlignmentError(f"entry {i} ({lab!r}, {s}, {e}): bad times (need finite "
                                     f"0 <= start <= end seconds)")
            if e > s:
                phone = normalise_phone(lab)
                phones.append((phone, s, e, word if phone != "sil" else None))
    except AlignmentError as err:
        raise AlignmentError(f"{p}: {err}") from None
    except (ValueError, TypeError, IndexError, AttributeError) as err:
        raise AlignmentError(f"{p}: not a TextGrid, label or JSON alignment (not a readable "
                             f"file: {err})") from None
    if require_phone and not any(ph != "sil" for ph, _, _, _ in phones):
        raise AlignmentError(f"{p}: the alignment holds no phone")
    return phones


def _read_json(text: str) -> list[tuple[str, float, float, str | None]]:
    data = json.loads(text)
    items = data.get("phones") if isinstance(data, dict) else data
    if not isinstance(items, list):
        raise AlignmentError("expected a list of [phone, start_s, end_s] or [word, phone, start_s, "
                             "end_s] (or {\"phones\": [...]})")
    out = []
    for i, row in enumerate(items):
        try:
            if isinstance(row, (list, tuple)) and len(row) == 4:
                word, ph, a, b = row
                word = spoken_word(word)
            else:
                (ph, a, b), word = row, None
            out.append((str(ph), float(a), float(b), word))
        except (TypeError, ValueError):
            raise AlignmentError(f"entry {i} {row!r} is not [phone, start_s, end_s] or "
                                 f"[word, phone, start_s, end_s]") from None
    return out


def write_textgrid(path: str | Path, phones, duration_s: float) -> None:
    """Write a long-format Praat TextGrid (atomically): a tier ``phones`` of ``phones``
    (``[(phone, start_s, end_s)]`` or ``[(phone, start_s, end_s, word)]``) and, when words
    are given, a tier ``words`` (consecutive phones of one word joined) that
    :func:`read_alignment_words` reads back."""
    rows = [(str(r[0]), float(r[1]), float(r[2]), r[3] if len(r) > 3 else None) for r in phones]
    words: list[list] = []
    for _ph, s, e, w in rows:
        if w and words and words[-1][0] == w and abs(words[-1][2] - s) < 1e-6:
            words[-1][2] = e
        elif w:
            words.append([w, s, e])
    tiers = [("phones", [(s, e, ph) for ph, s, e, _ in rows])]
    if words:
        tiers.append(("words", [(s, e, w) for w, s, e in words]))
    lines = ['File type = "ooTextFile"', 'Object class = "TextGrid"', "", "xmin = 0",
             f"xmax = {duration_s:.6f}", "tiers? <exists>", f"size = {len(tiers)}", "item []:"]
    for k, (name, ivs) in enumerate(tiers, 1):
        lines += [f"    item [{k}]:", '        class = "IntervalTier"', f'        name = "{name}"',
                  "        xmin = 0", f"        xmax = {duration_s:.6f}", f"        intervals: size = {len(ivs)}"]
        for i, (s, e, lab) in enumerate(ivs, 1):
            lab = str(lab).replace('"', '""')
            lines += [f"        intervals [{i}]:", f"            xmin = {s:.6f}", f"            xmax = {e:.6f}",
                      f'            text = "{lab}"']
    with atomic_output(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
