"""Re-run the check that chose the corpus's voices (memorytalker.data.voices).

    .venv/bin/python scripts/check_voices.py [--variants-dir DIR]

Every espeak-ng variant file in ``voices/!v`` is spoken on ``en-us`` with two sentences; a
variant *works* when it synthesises with phone events covering the audio, its duration is
within 0.6-1.6x of the plain voice, and it is voiced (librosa pYIN finds f0 in >= 30 % of the
frames: the hidden style's pitch part needs an f0). Then every accent of ``ESPEAK_ACCENTS``,
every flite and Festival voice of the pool says the same text. Prints one line per voice and
whether the lists in ``memorytalker/data/voices.py`` agree.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TEXT = "Bob bought a big blue balloon for his mother. Please pass me the warm apple pie."


def voiced_share(wav: np.ndarray) -> tuple[float, float]:
    import librosa

    f0, voiced, _ = librosa.pyin(wav.astype(np.float64), fmin=50, fmax=500, sr=16000, frame_length=1024)
    return float(np.mean(voiced)), float(np.nanmedian(f0)) if np.any(voiced) else float("nan")


def main() -> int:
    from memorytalker.data import voices as V
    from memorytalker.data.speech import VoiceSpec, synthesize
    from memorytalker.errors import MemoryTalkerError

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variants-dir", type=Path,
                    default=Path("/usr/lib/x86_64-linux-gnu/espeak-ng-data/voices/!v"))
    args = ap.parse_args()
    ref = synthesize(TEXT, VoiceSpec("espeak", "en-us")).duration_s
    working, failing = [], []
    for name in sorted(p.name for p in args.variants_dir.iterdir()):
        try:
            u = synthesize(TEXT, VoiceSpec("espeak", f"en-us+{name}"))
        except MemoryTalkerError as err:
            failing.append(name)
            print(f"{name:16s} FAILS: {err}")
            continue
        share, f0 = voiced_share(u.wav)
        ok = 0.6 <= u.duration_s / ref <= 1.6 and share >= 0.3 and len(u.phones) > 20
        (working if ok else failing).append(name)
        print(f"{name:16s} {'ok ' if ok else 'NO '} {u.duration_s:5.2f} s  voiced {share:.2f}  f0 {f0:6.1f} Hz")
    others = [VoiceSpec("espeak", a) for a in V.ESPEAK_ACCENTS]
    others += [VoiceSpec("flite", v) for v in V.FLITE_POOL] + [VoiceSpec("festival", v) for v in V.FESTIVAL_POOL]
    for spec in others:
        u = synthesize(TEXT, spec)
        share, f0 = voiced_share(u.wav)
        print(f"{spec.engine} {spec.voice:24s} {u.duration_s:5.2f} s  voiced {share:.2f}  f0 {f0:6.1f} Hz")
    same = set(working) == set(V.ESPEAK_VARIANTS) and set(failing) == set(V.ESPEAK_EXCLUDED_VARIANTS)
    print(f"{len(working)} working variants, {len(failing)} not ({', '.join(failing)}); "
          f"voices.py {'agrees' if same else 'DISAGREES'}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
