"""Phone alignments of a clip: ``[(phone, start_s, end_s)]`` in the phone inventory.

:func:`read_alignment` reads Praat TextGrid (the phone tier), label files (``start end
phone`` per line, seconds; HTK ``.lab`` in 100 ns units) and JSON (``[[phone, start, end],
...]`` or ``{"phones": ...}``, the ``CLIP.phones.json`` sidecar the studio reads beside a
clip); ARPAbet (with stress digits) and this project's inventory
(:data:`memorytalker.data.phones.PHONES`) are understood, silence labels (``""``, ``sil``,
``sp``, ``spn``, ``<eps>``, ``+noise+``, ...) become ``sil``. Used by the real-speech proxies
(``memorytalker.evaluation.speech_proxies``) and the studio's slot inspector.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

from memorytalker.data.phones import PHONES, map_symbol
from memorytalker.errors import MemoryTalkerError

__all__ = ["AlignmentError", "normalise_phone", "read_alignment", "SIDECAR_SUFFIXES",
           "alignment_beside"]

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


def _read_textgrid(text: str) -> list[tuple[str, float, float]]:
    tiers = re.split(r"\n\s*item\s*\[\d+\]\s*:", text)
    if len(tiers) < 2:
        raise AlignmentError("no tier found (expected a long-format Praat TextGrid)")
    best = None
    for tier in tiers[1:]:
        name = re.search(r'name\s*=\s*"([^"]*)"', tier)
        ivs = re.findall(r'xmin\s*=\s*([-\d.eE+]+)\s*xmax\s*=\s*([-\d.eE+]+)\s*text\s*=\s*"((?:[^"]|"")*)"', tier)
        if not ivs:
            continue
        entry = [(t.replace('""', '"'), float(a), float(b)) for a, b, t in ivs]
        if name and re.search(r"phone", name.group(1), re.IGNORECASE):
            return entry
        best = best or entry
    if best is None:
        raise AlignmentError("the TextGrid has no interval tier")
    return best  # no tier called "phones": the first interval tier


def read_alignment(path: str | Path, *, require_phone: bool = True) -> list[tuple[str, float, float]]:
    """Inventory phones ``[(phone, start_s, end_s)]`` of an alignment file (see the module
    docstring for the formats); zero-length intervals are dropped. Raises
    :class:`AlignmentError` naming the file and the entry: unreadable, an unknown label, times
    that are not finite or not ``0 <= start <= end``, or (``require_phone``) only silence."""
    p = Path(path)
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
            raw = [(lab, a * scale, b * scale) for a, b, lab in vals]
        phones = []
        for i, (lab, s, e) in enumerate(raw):
            if not (math.isfinite(s) and math.isfinite(e) and 0.0 <= s <= e):
                raise AlignmentError(f"entry {i} ({lab!r}, {s}, {e}): bad times (need finite "
                                     f"0 <= start <= end seconds)")
            if e > s:
                phones.append((normalise_phone(lab), s, e))
    except AlignmentError as err:
        raise AlignmentError(f"{p}: {err}") from None
    except (ValueError, TypeError, IndexError, AttributeError) as err:
        raise AlignmentError(f"{p}: not a TextGrid, label or JSON alignment (not a readable "
                             f"file: {err})") from None
    if require_phone and not any(ph != "sil" for ph, _, _ in phones):
        raise AlignmentError(f"{p}: the alignment holds no phone")
    return phones


def _read_json(text: str) -> list[tuple[str, float, float]]:
    data = json.loads(text)
    items = data.get("phones") if isinstance(data, dict) else data
    if not isinstance(items, list):
        raise AlignmentError("expected a list of [phone, start_s, end_s] (or {\"phones\": [...]})")
    out = []
    for i, row in enumerate(items):
        try:
            ph, a, b = row[-3:] if isinstance(row, list) and len(row) == 4 else row  # [word, phone, s, e]
            out.append((str(ph), float(a), float(b)))
        except (TypeError, ValueError):
            raise AlignmentError(f"entry {i} {row!r} is not [phone, start_s, end_s] "
                                 "(or [word, phone, start_s, end_s])") from None
    return out
