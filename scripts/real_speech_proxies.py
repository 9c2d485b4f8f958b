"""The real-speech lip figures of a checkpoint, for any wav + phone alignment (or transcript).

    .venv/bin/python scripts/real_speech_proxies.py CLIP.wav --align CLIP.TextGrid
    .venv/bin/python scripts/real_speech_proxies.py ../shared/real-speech/*.wav [--closure off]
    .venv/bin/python scripts/real_speech_proxies.py CLIP.wav --text "what was said" [--save-alignment A.TextGrid]
    .venv/bin/python scripts/real_speech_proxies.py --proxy-set [--data data/synth] [--markdown T.md]

Runs the checkpoint (``--checkpoint``, default the bundled one; ``--closure`` as for
``memorytalker infer``) on the audio and reports the four figures of
:mod:`memorytalker.evaluation.speech_proxies`: every bilabial's tightest lip gap (target
<= 2.5 mm each; their share closed and median), the open vowels' mean widest gap (>= 8 mm;
the share of them under 4 mm), the leading silence (<= 2.5 mm) and the correlation of lip
opening with the speech envelope. Several clips (each with its alignment beside it) are
summarised as one set, e.g. the real-speech development set.

Alignment: ``--align`` reads a TextGrid / label / JSON file (default: an alignment
beside the clip, ``CLIP.phones.json`` / ``CLIP.TextGrid`` / ``CLIP.lab``, as for ``assets/audio/sample.wav``);
``--text`` aligns the transcript
to the audio with **pocketsphinx** (``pip install pocketsphinx==5.1.1``: its US English model
ships in the wheel; forced alignment of words, then phones, 10 ms resolution; words missing
from its dictionary are pronounced by flite), the same aligner as ``memorytalker lipsync
--transcript``. pocketsphinx is a development dependency, not a run-time one of the package.

``--proxy-set``: no real recordings can be had here, so the stand-ins are (1) the corpus's
held-out test voices (families no training speaker uses) saying test sentences, each passed
through the recording-realism chain of :mod:`memorytalker.data.realism` (0.6-1.2 s leading
silence with a breath, room, noise, band limits, level, codecs; fixed seeds), and (2) the
three Festival voices (diphone and statistical, closest to human speech here) saying the
same sentences, clean and with realism. Phones are the synthesiser's exact ones; with
``--forced-align`` they come from pocketsphinx instead, as they would for a real recording.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from memorytalker.errors import MemoryTalkerError

SENTENCES_PER_VOICE = 4
FESTIVAL = ("kal_diphone", "ked_diphone", "cmu_us_slt_arctic_hts")


# ------------------------------------------------------------------------------ alignment
def forced_align(wav: np.ndarray, text: str, sr: int = 16000) -> list[tuple[str, float, float]]:
    """Inventory phones ``[(phone, start_s, end_s)]`` of ``text`` aligned to ``wav`` (16 kHz)
    by pocketsphinx (:func:`memorytalker.evaluation.lipsync.align_transcript`, which the
    ``memorytalker lipsync`` command and the studio use too)."""
    from memorytalker.evaluation.lipsync import align_transcript

    return align_transcript(wav, text, sr).triples()


# ------------------------------------------------------------------------------ figures
def clip_figures(engine, face, wav: np.ndarray, phones, closure: str = "auto") -> tuple[dict, np.ndarray]:
    from memorytalker.evaluation.speech_proxies import lip_figures
    from memorytalker.model.inference import Overrides

    res = engine.infer(wav, Overrides(closure=closure))
    gap = 1e3 * face.lip_gap(res.vertices)
    return lip_figures(gap, phones, wav, res.fps), gap


def summarise(figs: list[dict]) -> dict:
    """Corpus-level figures of several clips: worst / mean / median / share closed of the
    bilabials, mean and share under 4 mm of the open vowels, worst leading silence, mean
    envelope r."""
    bil = [b for f in figs for b in f["bilabial_mm"]]
    opn = [o for f in figs for o in f["open_vowel_mm"]]
    lead = [f["leading_silence_max_mm"] for f in figs if f["leading_silence_max_mm"] is not None]
    return {
        "clips": len(figs), "bilabials": len(bil),
        "bilabial_worst_mm": max(bil) if bil else None,
        "bilabial_mean_mm": float(np.mean(bil)) if bil else None,
        "bilabial_median_mm": float(np.median(bil)) if bil else None,
        "bilabials_ok": float(np.mean(np.array(bil) <= 2.5)) if bil else None,
        "open_vowels": len(opn), "open_vowel_mean_mm": float(np.mean(opn)) if opn else None,
        "open_vowels_under_4mm": float(np.mean(np.array(opn) < 4.0)) if opn else None,
        "leading_silence_max_mm": max(lead) if lead else None,
        "leading_silence_mean_mm": float(np.mean(lead)) if lead else None,
        "envelope_r": float(np.nanmean([f["envelope_r"] for f in figs])),
    }


def table(rows: dict[str, dict]) -> str:
    from memorytalker.evaluation.speech_proxies import meets

    def cell(v, ok=None):
        if v is None:
            return "-"
        mark = "" if ok is None else (" ✓" if ok else " ✗")
        return f"{v:.2f}{mark}"

    out = ["| clips | bilabial tightest: worst / mean / median mm (<= 2.5), share ok | open vowels mean mm "
           "(>= 8), share < 4 mm | leading silence max mm (<= 2.5) | envelope r |", "|---|---|---:|---:|---:|"]
    for name, s in rows.items():
        ok = meets(s)
        out.append(f"| {name} ({s['clips']} clips, {s['bilabials']} bilabials) | "
                   f"{cell(s['bilabial_worst_mm'], ok['bilabial_worst_mm'])} / {cell(s['bilabial_mean_mm'])} / "
                   f"{cell(s['bilabial_median_mm'])}, {100 * (s['bilabials_ok'] or 0):.0f}% | "
                   f"{cell(s['open_vowel_mean_mm'], ok['open_vowel_mean_mm'])}, "
                   f"{100 * (s['open_vowels_under_4mm'] or 0):.0f}% | "
                   f"{cell(s['leading_silence_max_mm'], ok['leading_silence_max_mm'])} | {s['envelope_r']:.2f} |")
    return "\n".join(out)


# ------------------------------------------------------------------------------ proxy set
def proxy_clips(data: Path, seed: int = 0, split: str = "test"):
    """(group, name, wav, exact phones, text) of the proxy set (see the module docstring);
    ``split`` "val": the validation voices instead of the held-out test voices (for screening
    training changes without looking at test)."""
    from memorytalker.data.realism import pad_silence, record
    from memorytalker.data.sentences import EVAL_SENTENCES, sentence
    from memorytalker.data.speech import VoiceSpec, synthesize_many
    from memorytalker.data.synth import effort_tilt

    meta = json.loads((data / "metadata.json").read_text())
    nums = EVAL_SENTENCES[:: len(EVAL_SENTENCES) // SENTENCES_PER_VOICE][:SENTENCES_PER_VOICE]
    texts = [sentence(n) for n in nums]
    voices = []
    for name, sp in sorted(meta["speakers"].items()):
        if sp["split"] == split:
            group = "held-out voices + realism" if split == "test" else f"{split} voices + realism"
            voices.append((group, f"{name} {sp['engine']} {sp['voice']}",
                           VoiceSpec(sp["engine"], sp["voice"], sp["pitch"], sp["speed"], sp["amplitude"],
                                     sp["formant"], effort_tilt(sp["amplitude"])), True))
    for v in FESTIVAL:
        voices.append(("Festival voices, clean", v, VoiceSpec("festival", v), False))
        voices.append(("Festival voices + realism", v, VoiceSpec("festival", v), True))
    for k, (group, label, spec, realism) in enumerate(voices):
        for j, (n, utt) in enumerate(zip(nums, synthesize_many(texts, spec), strict=False)):
            wav, phones = utt.wav, list(utt.phones)
            if realism:
                rng = np.random.default_rng([seed, 31, k, j])
                wav, phones, _ = pad_silence(wav, phones, rng, lead=(0.6, 1.2), p_breath=1.0)
                wav, _ = record(wav, rng)
            yield group, f"{label} s{n}", np.asarray(wav, np.float32), phones, utt.text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("audio", nargs="*", type=Path, help="wav file(s) (any rate; mixed to mono, 16 kHz); "
                                                       "several: one summary of them all")
    ap.add_argument("--align", type=Path, help="phone alignment: TextGrid, label file or JSON "
                                               "(default: CLIP.phones.json beside the clip)")
    ap.add_argument("--text", help="transcript to align with pocketsphinx (instead of --align)")
    ap.add_argument("--save-alignment", type=Path, help="write the pocketsphinx alignment as a TextGrid")
    ap.add_argument("--proxy-set", action="store_true", help="the held-out-voice and Festival proxies")
    ap.add_argument("--data", type=Path, default=Path("data/synth"), help="corpus for --proxy-set")
    ap.add_argument("--forced-align", action="store_true", help="--proxy-set: phones from pocketsphinx")
    ap.add_argument("--split", choices=("test", "val"), default="test",
                    help="--proxy-set: the corpus voices to use (val: for screening, test: the report)")
    ap.add_argument("--checkpoint", type=Path, help="checkpoint (default: the bundled one)")
    ap.add_argument("--closure", choices=("auto", "off"), default="auto",
                    help="the bilabial closure step of the decode (as memorytalker infer --closure)")
    ap.add_argument("--json", type=Path, help="write every figure as JSON")
    ap.add_argument("--markdown", type=Path, help="write the table as Markdown")
    args = ap.parse_args(argv)
    try:
        return _run(args)
    except MemoryTalkerError as err:
        print(f"real_speech_proxies: error: {err}", file=sys.stderr)
        return 2


def _run(args) -> int:
    from memorytalker.data.alignment import read_alignment
    from memorytalker.evaluation.speech_proxies import meets
    from memorytalker.media.audio import load_audio
    from memorytalker.media.face import load_face_asset
    from memorytalker.model.inference import Engine

    if args.proxy_set == bool(args.audio):
        raise MemoryTalkerError("give audio file(s) or --proxy-set")
    if len(args.audio) > 1 and (args.align is not None or args.text is not None or args.save_alignment):
        raise MemoryTalkerError("--align, --text and --save-alignment take one clip; several clips "
                                "need their alignments beside them (CLIP.phones.json / CLIP.TextGrid)")
    aligns = {}
    for clip in args.audio:
        aligns[clip] = args.align
        if args.align is None and args.text is None:
            from memorytalker.data.alignment import alignment_beside

            aligns[clip] = alignment_beside(clip)   # e.g. the bundled assets/audio/sample.wav
            if aligns[clip] is None:
                raise MemoryTalkerError(f"{clip}: no alignment: give --align or --text (or put "
                                        "CLIP.phones.json or CLIP.TextGrid beside the clip)")
    if args.align is not None and args.text is not None:
        raise MemoryTalkerError("give only one of --align and --text")
    for out in (args.json, args.markdown, args.save_alignment):
        if out is not None and not out.parent.is_dir():
            raise MemoryTalkerError(f"{out}: the folder {out.parent} does not exist")
    face = load_face_asset()
    engine = Engine.from_checkpoint(args.checkpoint)
    if engine.config.n_vertices != face.n_vertices:
        raise MemoryTalkerError("the lip gap needs a checkpoint on the bundled face "
                                f"({face.n_vertices} vertices), not {engine.config.n_vertices}")
    results: dict = {}
    if args.audio:
        figs = []
        for clip in args.audio:
            wav = load_audio(clip)
            if aligns[clip] is not None:
                phones = read_alignment(aligns[clip])
            else:
                from memorytalker.data.alignment import write_textgrid
                from memorytalker.evaluation.lipsync import align_transcript

                aligned = align_transcript(wav, args.text)
                phones = aligned.triples()
                if args.save_alignment:
                    write_textgrid(args.save_alignment, [(p.phone, p.start_s, p.end_s, p.word)
                                                         for p in aligned.phones], len(wav) / 16000)
            fig, _ = clip_figures(engine, face, wav, phones, args.closure)
            results[str(clip)] = fig
            figs.append(fig)
            print(f"{clip.name}: bilabials (tightest frame, mm) {fig['bilabial_mm']}; open vowels "
                  f"(widest frame, mm) {fig['open_vowel_mm']}")
        folders = {clip.resolve().parent.name for clip in args.audio}
        name = args.audio[0].name if len(figs) == 1 else (folders.pop() if len(folders) == 1 else "clips")
        rows = {name: summarise(figs)}
    else:
        groups: dict[str, list] = {}
        for group, name, wav, phones, text in proxy_clips(args.data, split=args.split):
            if args.forced_align:
                phones = forced_align(wav, text)
            fig, _ = clip_figures(engine, face, wav, phones, args.closure)
            groups.setdefault(group, []).append(fig)
            results[name] = {"group": group, **fig}
        rows = {g: summarise(f) for g, f in groups.items()}
    text = table(rows)
    print(text)
    for name, s in rows.items():
        missed = [k for k, ok in meets(s).items() if ok is False]
        print(f"{name}: {'all targets met' if not missed else 'missed: ' + ', '.join(missed)}")
    if args.markdown:
        args.markdown.write_text(text + "\n")
    if args.json:
        args.json.write_text(json.dumps({"summary": rows, "clips": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
