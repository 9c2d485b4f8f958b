"""The phone timings of the bundled sample clips: ``assets/audio/CLIP.phones.json``.

    .venv/bin/python scripts/build_sample_phones.py [--check]

The clips of ``assets/audio/`` were made by the project's synthesiser
(:func:`memorytalker.data.speech.synthesize`, voices in ``assets/audio/README.md``) with a
quarter second of silence before and after (:func:`memorytalker.data.realism.pad_silence`,
no breath). This script makes them again from the same text and voices, refuses to write
unless the result is the committed wav (to one PCM16 step: the wav is that synthesis, so the
synthesiser's exact phone times are its alignment), and writes the sidecar the studio and
``scripts/real_speech_proxies.py`` read (:func:`memorytalker.studio.inspection.
phones_for_audio`): ``{"text", "voice", "lead_s", "phones": [[phone, start_s, end_s], ...]}``,
covering the whole clip, ``sil`` in the pauses. Deterministic: espeak-ng and flite give the
same audio and times on every run. ``--check``: write nothing, exit 1 when a committed
sidecar differs from what would be written.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from memorytalker.data.speech import VoiceSpec
from memorytalker.errors import MemoryTalkerError

TEXT = "Memory helps me move my mouth. Open wide, then press the lips for a big map."
LEAD_S = 0.25                                   # silence before and after the speech
VOICES: dict[str, VoiceSpec] = {
    "sample.wav": VoiceSpec(engine="espeak", voice="en-us+m2", pitch=45.0, amplitude=120.0),
    "sample_quiet.wav": VoiceSpec(engine="flite", voice="awb", amplitude=65.0),
}
PCM16_STEP = 1.0 / 32768


def sidecar_path(wav_path: Path) -> Path:
    from memorytalker.data.alignment import SIDECAR_SUFFIXES

    return wav_path.with_name(wav_path.stem + SIDECAR_SUFFIXES[0])


def sample_alignment(wav_path: Path, voice: VoiceSpec) -> dict:
    """The sidecar document of ``wav_path``, synthesised again with ``voice``; raises
    MemoryTalkerError when the synthesis is not the committed clip."""
    import soundfile as sf

    from memorytalker.data.realism import pad_silence
    from memorytalker.data.speech import synthesize

    utt = synthesize(TEXT, voice)
    wav, phones, _ = pad_silence(utt.wav, list(utt.phones), np.random.default_rng(0),
                                 lead=(LEAD_S, LEAD_S), trail=(LEAD_S, LEAD_S), p_breath=0.0)
    have, sr = sf.read(wav_path, dtype="float32")
    if sr != 16000 or have.ndim != 1 or len(have) != len(wav):
        raise MemoryTalkerError(f"{wav_path}: {len(have)} samples at {sr} Hz, the synthesis has "
                                f"{len(wav)} at 16000 Hz: the clip is not this text and voice")
    err = float(np.max(np.abs(have - wav)))
    if err > 1.5 * PCM16_STEP:
        raise MemoryTalkerError(f"{wav_path}: differs from the synthesis by up to {err:.5f}: the "
                                "clip is not this text and voice (was it made again?)")
    return {"text": TEXT, "voice": dataclasses.asdict(voice), "lead_s": LEAD_S,
            "phones": [[p, round(float(s), 6), round(float(e), 6)] for p, s, e in phones]}


def sidecar_text(doc: dict) -> str:
    """The JSON text of a sidecar document: one line per phone."""
    head = {k: v for k, v in doc.items() if k != "phones"}
    rows = ",\n".join(f"  {json.dumps(r)}" for r in doc["phones"])
    return json.dumps(head, indent=1)[:-2] + ',\n "phones": [\n' + rows + "\n ]\n}\n"


def main(argv: list[str] | None = None) -> int:
    from memorytalker.paths import assets_dir
    from memorytalker.utils.files import atomic_output

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the committed sidecars only")
    args = ap.parse_args(argv)
    stale = []
    try:
        for name, voice in VOICES.items():
            wav_path = assets_dir() / "audio" / name
            text = sidecar_text(sample_alignment(wav_path, voice))
            dest = sidecar_path(wav_path)
            if args.check:
                if not dest.is_file() or dest.read_text(encoding="utf-8") != text:
                    stale.append(str(dest))
                continue
            with atomic_output(dest) as tmp:
                tmp.write_text(text, encoding="utf-8")
            print(f"wrote {dest}")
    except MemoryTalkerError as err:
        print(f"build_sample_phones: error: {err}", file=sys.stderr)
        return 2
    if stale:
        print("not what the synthesis gives: " + ", ".join(stale), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
