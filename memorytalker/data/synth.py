"""The synthetic multi-speaker talking-face corpus (the project's default training set).

``generate_corpus(out_dir)`` writes the layout of docs/ARCHITECTURE.md ("Synthetic corpus on
disk"): ``wav/``, ``arkit/``, ``templates.pkl``, ``metadata.json`` and, with
``faceformer=True``, ``vertices_npy/``.

Speakers (12 by default, like VOCASET: 8 train speak sentences 1-40, 2 val and 2 test speak
sentences 21-40). Each speaker is a voice (espeak-ng variant or flite voice) with pitch,
speed and loudness knobs, an identity template, and a hidden **speaking style** that is
audible in the speech, so that an audio-only style encoder can infer it for unseen speakers:

- ``amplitude`` (mouth-opening scale, 0.6..1.4) rises monotonically with loudness: linear in
  dB of the amplitude knob between ``AMP_LO`` (55 -> 0.6) and ``AMP_HI`` (175 -> 1.4); the
  loudness knob sets the active-speech RMS level of the wav (see
  :mod:`memorytalker.data.speech`), so it is heard directly.
- ``protrusion`` (-1 spread .. +1 protruded) falls with the voice's measured median f0:
  ``clip(-1.2 * log2(f0 / 140 Hz), -1, 1)`` (low voices round more).
- ``smoothness`` (coarticulation width, 0.6..1.4) rises with the measured speaking rate
  (non-silent phones per second): ``clip(0.7 + 0.6 * (rate - 9.5) / 6.5, 0.6, 1.4)``;
  ``lead_s = 0.01 + 0.03 * (smoothness - 1) + N(0, 0.004)`` s (fast talkers anticipate).
- Non-audible random part: ``asymmetry`` ~ U(-0.12, 0.12), ``rest_jaw`` ~ U(0, 0.05).

f0 (librosa YIN) and rate are measured on calibration sentences 1-3 spoken by the speaker,
whatever sentences the corpus holds. Test speakers use voices and knob values that no
training speaker uses; ``HELD_OUT_VOICES`` (flite ``awb``, espeak ``en-us+m2``) appear in no
corpus at all and stay available as never-seen voices.

Everything is deterministic for a seed: the speaker RNG is seeded with
``(seed, 7, speaker_number)`` and each utterance's RNG with ``(seed, speaker_number,
sentence)``, so the number of worker processes does not change any output.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import pickle
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from memorytalker.errors import MemoryTalkerError
from memorytalker.media.audio import SAMPLE_RATE
from .phones import PHONES
from .sentences import EVAL_SENTENCES, SENTENCES, TRAIN_SENTENCES
from .speech import VoiceSpec, synthesize
from .visemes import STYLE_PARAMETERS, SpeakingStyle, arkit_weights

log = logging.getLogger(__name__)

FORMAT = "memorytalker-synth"
VERSION = 1
FPS = 30
AMP_LO, AMP_HI = 55.0, 175.0
CALIBRATION_SENTENCES = (1, 2, 3)
HELD_OUT_VOICES: tuple[tuple[str, str], ...] = (("flite", "awb"), ("espeak", "en-us+m2"))
"""Voices kept out of every generated corpus (never-seen voices for later checks)."""


@dataclass(frozen=True)
class SpeakerSpec:
    """One synthetic speaker before calibration (``style`` is derived from its audio)."""

    name: str
    split: str
    voice: VoiceSpec
    number: int


# voice, pitch, speed (wpm), amplitude
_BASE_TRAIN = (
    (VoiceSpec("espeak", "en-us+m3", 40, 165, 100)),
    (VoiceSpec("espeak", "en-us+f2", 60, 185, 135)),
    (VoiceSpec("espeak", "en+m1", 45, 150, 70)),
    (VoiceSpec("espeak", "en-us+f4", 70, 205, 115)),
    (VoiceSpec("flite", "rms", 45, 170, 85)),
    (VoiceSpec("flite", "slt", 55, 145, 160)),
    (VoiceSpec("espeak", "en+m5", 35, 215, 175)),
    (VoiceSpec("espeak", "en-us+f1", 50, 160, 55)),
)
_BASE_VAL = (
    VoiceSpec("espeak", "en-us+m7", 48, 175, 125),
    VoiceSpec("espeak", "en+f3", 62, 155, 80),
)
_BASE_TEST = (
    VoiceSpec("espeak", "en-us+m6", 38, 195, 150),
    VoiceSpec("espeak", "en+f5", 64, 140, 65),
)
_EXTRA_VOICES = (
    ("espeak", "en-us+m1"), ("espeak", "en+f2"), ("espeak", "en-us+m4"), ("espeak", "en+m3"),
    ("espeak", "en-us+f3"), ("espeak", "en+m8"), ("espeak", "en-us+m5"), ("espeak", "en+f1"),
    ("espeak", "en+m4"), ("espeak", "en-us+f5"), ("espeak", "en+m6"), ("espeak", "en+m7"),
    ("espeak", "en-us+m8"), ("espeak", "en+f4"), ("flite", "rms"), ("flite", "slt"),
)


def split_counts(n_speakers: int) -> tuple[int, int, int]:
    """(train, val, test) speaker counts: 8/2/2 for 12, extra speakers go to train."""
    n = int(n_speakers)
    if n < 1:
        raise MemoryTalkerError(f"--speakers must be at least 1, not {n}")
    if n >= 6:
        return n - 4, 2, 2
    if n >= 3:
        return n - 2, 1, 1
    return (1, 0, 1) if n == 2 else (1, 0, 0)


def speaker_specs(n_speakers: int = 12, seed: int = 0) -> list[SpeakerSpec]:
    """The speakers of a corpus: ``S01``.. in the order train, val, test."""
    n_tr, n_va, n_te = split_counts(n_speakers)
    voices = list(_BASE_TRAIN[:n_tr])
    rng = np.random.default_rng([int(seed), 99])
    for k in range(n_tr - len(_BASE_TRAIN)):
        engine, name = _EXTRA_VOICES[k % len(_EXTRA_VOICES)]
        voices.append(VoiceSpec(engine, name, float(rng.integers(30, 71)),
                                float(rng.integers(140, 216)), float(rng.integers(55, 176))))
    splits = ["train"] * n_tr + ["val"] * n_va + ["test"] * n_te
    voices += list(_BASE_VAL[:n_va]) + list(_BASE_TEST[:n_te])
    return [SpeakerSpec(f"S{i + 1:02d}", sp, v, i + 1)
            for i, (sp, v) in enumerate(zip(splits, voices))]


def amplitude_style(amplitude_knob: float) -> float:
    """Mouth-opening style amplitude (0.6..1.4) for a loudness knob: linear in dB."""
    x = 20 * math.log10(amplitude_knob / AMP_LO) / (20 * math.log10(AMP_HI / AMP_LO))
    return 0.6 + 0.8 * float(np.clip(x, 0.0, 1.0))


def style_from_measurements(amplitude_knob: float, f0_hz: float, phone_rate: float,
                            rng: np.random.Generator) -> SpeakingStyle:
    """The speaker's hidden style from its audible properties (see the module docstring)."""
    smooth = float(np.clip(0.7 + 0.6 * (phone_rate - 9.5) / 6.5, 0.6, 1.4))
    return SpeakingStyle(
        amplitude=round(amplitude_style(amplitude_knob), 6),
        protrusion=round(float(np.clip(-1.2 * math.log2(f0_hz / 140.0), -1.0, 1.0)), 6),
        smoothness=round(smooth, 6),
        lead_s=round(0.01 + 0.03 * (smooth - 1.0) + 0.004 * float(rng.standard_normal()), 6),
        asymmetry=round(float(rng.uniform(-0.12, 0.12)), 6),
        rest_jaw=round(float(rng.uniform(0.0, 0.05)), 6),
    )


def identity_coeffs(spec: SpeakerSpec, names: Sequence[str], rng: np.random.Generator
                    ) -> dict[str, float]:
    """Random identity coefficients in [-0.8, 0.8]; ``gender`` follows the voice."""
    out = {n: round(float(rng.uniform(-0.8, 0.8)), 4) for n in names}
    if "gender" in out:
        female = "+f" in spec.voice.voice or spec.voice.voice == "slt"
        out["gender"] = round((-1 if female else 1) * float(rng.uniform(0.3, 0.9)), 4)
    return out


# ----------------------------------------------------------------------------- workers
def _calibrate(voice: VoiceSpec) -> tuple[float, float]:
    """(median f0 in Hz, non-silent phones per second) over the calibration sentences."""
    import librosa

    wavs, n_ph, dur = [], 0, 0.0
    for s in CALIBRATION_SENTENCES:
        u = synthesize(SENTENCES[s - 1], voice)
        wavs.append(u.wav)
        speech = [p for p in u.phones if p[0] != "sil"]
        n_ph += len(speech)
        dur += sum(e - b for _, b, e in speech)
    f0 = librosa.yin(np.concatenate(wavs).astype(np.float64), fmin=60, fmax=400,
                     sr=SAMPLE_RATE, frame_length=1024)
    return float(np.median(f0)), n_ph / max(dur, 1e-6)


_FACE = None


def _face(path: str | None):
    global _FACE
    if _FACE is None:
        from memorytalker.media.face import load_face_asset

        _FACE = load_face_asset(path)
    return _FACE


@dataclass(frozen=True)
class _Job:
    out_dir: str
    seed: int
    speaker: str
    number: int
    sentence: int
    voice: VoiceSpec
    style: dict
    blendshape_names: tuple[str, ...]
    template: np.ndarray | None       # only with faceformer
    face_path: str | None


def _run_job(job: _Job) -> dict[str, Any]:
    import soundfile as sf

    text = SENTENCES[job.sentence - 1]
    utt = synthesize(text, job.voice)
    n_samples = len(utt.wav)
    n_frames = max(1, int(round(n_samples / SAMPLE_RATE * FPS)))
    rng = np.random.default_rng([job.seed, job.number, job.sentence])
    w = arkit_weights(utt.phones, n_frames, FPS, SpeakingStyle.from_dict(job.style),
                      job.blendshape_names, rng=rng)
    uid = f"{job.speaker}_sentence{job.sentence:02d}"
    out = Path(job.out_dir)
    sf.write(out / "wav" / f"{uid}.wav", utt.wav, SAMPLE_RATE, subtype="PCM_16")
    np.save(out / "arkit" / f"{uid}.npy", w)
    if job.template is not None:
        verts = _face(job.face_path).blend(w, job.template)
        np.save(out / "vertices_npy" / f"{uid}.npy", verts.reshape(n_frames, -1).astype(np.float32))
    return {
        "id": uid, "speaker": job.speaker, "sentence": job.sentence, "text": text,
        "n_frames": n_frames, "n_samples": n_samples,
        "phones": [[p, round(s, 6), round(e, 6)] for p, s, e in utt.phones],
        "raw_phones": [[p, round(s, 6), round(e, 6)] for p, s, e in utt.raw_phones],
    }


# ----------------------------------------------------------------------------- corpus
def _prepare_dir(out: Path, faceformer: bool) -> None:
    if out.exists() and not out.is_dir():
        raise MemoryTalkerError(f"output {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        meta = out / "metadata.json"
        try:
            is_corpus = json.loads(meta.read_text()).get("format") == FORMAT
        except (OSError, ValueError, AttributeError):
            is_corpus = False
        if not is_corpus:
            raise MemoryTalkerError(f"output folder {out} is not empty and holds no synthetic "
                                    f"corpus: choose an empty or new folder")
        for sub in ("wav", "arkit", "vertices_npy"):
            shutil.rmtree(out / sub, ignore_errors=True)
        meta.unlink()
    for sub in ("wav", "arkit") + (("vertices_npy",) if faceformer else ()):
        (out / sub).mkdir(parents=True, exist_ok=True)


def _pool_map(fn, items: list, workers: int, progress: bool, desc: str) -> list:
    from memorytalker.utils.progress import terminal_progress

    bar = terminal_progress(progress, unit="utt", leave=False)
    bar.start(len(items), desc)
    try:
        if workers <= 1 or len(items) <= 1:
            out = []
            for it in items:
                out.append(fn(it))
                bar.advance()
            return out
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        with ctx.Pool(min(workers, len(items))) as pool:
            out = []
            for res in pool.imap(fn, items, chunksize=4):
                out.append(res)
                bar.advance()
            return out
    finally:
        bar.close()


def generate_corpus(out_dir: str | os.PathLike, n_speakers: int = 12, seed: int = 0,
                    faceformer: bool = False, workers: int = 2, progress: bool = True,
                    sentences: Sequence[int] | None = None,
                    face_path: str | os.PathLike | None = None) -> Path:
    """Write the synthetic corpus to ``out_dir`` and return its path.

    Args:
        out_dir: new or empty folder (an earlier corpus there is replaced).
        n_speakers: speakers ``S01``..; 12 gives the 8/2/2 split, more go to train.
        seed: fixes every random choice (styles' random part, identities, jitter).
        faceformer: also write ``vertices_npy/<id>.npy`` (T, 3V) float32 (FaceFormer layout).
        workers: processes (the result does not depend on it).
        progress: show progress bars in the terminal.
        sentences: restrict to these sentence numbers (default: all; train speakers speak
            1-40, val/test 21-40, intersected with this).
        face_path: face asset npz (default: the bundled ``assets/face/head.npz``).
    """
    from memorytalker.media.face import load_face_asset

    t0 = time.perf_counter()
    out = Path(out_dir)
    face = load_face_asset(face_path)
    names = tuple(face.blendshape_names)
    specs = speaker_specs(n_speakers, seed)
    wanted = set(range(1, len(SENTENCES) + 1)) if sentences is None else {int(s) for s in sentences}
    bad = sorted(s for s in wanted if not 1 <= s <= len(SENTENCES))
    if bad:
        raise MemoryTalkerError(f"sentence numbers {bad} are out of range 1..{len(SENTENCES)}")
    _prepare_dir(out, faceformer)

    calib = _pool_map(_calibrate, [s.voice for s in specs], workers, progress, "calibrate")
    speakers: dict[str, dict[str, Any]] = {}
    templates: dict[str, np.ndarray] = {}
    jobs: list[_Job] = []
    for spec, (f0, rate) in zip(specs, calib):
        rng = np.random.default_rng([int(seed), 7, spec.number])
        style = style_from_measurements(spec.voice.amplitude, f0, rate, rng)
        ident = identity_coeffs(spec, face.identity_names, rng)
        templates[spec.name] = face.template(ident).astype(np.float32)
        speakers[spec.name] = {
            "split": spec.split, "engine": spec.voice.engine, "voice": spec.voice.voice,
            "pitch": spec.voice.pitch, "speed": spec.voice.speed,
            "amplitude": spec.voice.amplitude, "identity": ident, "style": style.to_dict(),
            "measured": {"f0_hz": round(f0, 3), "phone_rate_hz": round(rate, 4)},
        }
        nums = TRAIN_SENTENCES if spec.split == "train" else EVAL_SENTENCES
        for s in nums:
            if s in wanted:
                jobs.append(_Job(str(out), int(seed), spec.name, spec.number, s, spec.voice,
                                 style.to_dict(), names,
                                 templates[spec.name] if faceformer else None,
                                 None if face_path is None else str(face_path)))
    utts = _pool_map(_run_job, jobs, workers, progress, "synthesise")
    with open(out / "templates.pkl", "wb") as fh:
        pickle.dump(templates, fh, protocol=2)
    meta = {
        "format": FORMAT, "version": VERSION, "fps": FPS, "sample_rate": SAMPLE_RATE,
        "seed": int(seed), "face_asset_sha256": face.sha256, "blendshape_names": list(names),
        "phone_inventory": list(PHONES), "style_parameters": list(STYLE_PARAMETERS),
        "held_out_voices": [list(v) for v in HELD_OUT_VOICES],
        "speakers": speakers, "utterances": utts,
    }
    tmp = out / "metadata.json.tmp"
    tmp.write_text(json.dumps(meta, indent=1))
    tmp.replace(out / "metadata.json")
    log.info("wrote %d utterances of %d speakers to %s in %.1f s", len(utts), len(specs), out,
             time.perf_counter() - t0)
    return out


# ----------------------------------------------------------------------------- CLI
def add_synth_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``memorytalker data synth``."""
    parser.add_argument("--out", required=True, help="output folder (new or empty)")
    parser.add_argument("--speakers", type=int, default=12, help="number of speakers (default 12)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--faceformer", action="store_true",
                        help="also write vertices_npy/ (T, 3V) float32, FaceFormer layout")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--sentences", type=str, default=None,
                        help="restrict to sentence numbers, e.g. '1-5,21'")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def _parse_ranges(text: str) -> list[int]:
    out: list[int] = []
    try:
        for part in text.split(","):
            if "-" in part:
                a, b = part.split("-")
                out += list(range(int(a), int(b) + 1))
            elif part.strip():
                out.append(int(part))
    except ValueError:
        raise MemoryTalkerError(f"--sentences {text!r}: expected numbers like '1-5,21'") from None
    return out


def run_synth(args: argparse.Namespace) -> int:
    """Run ``memorytalker data synth`` with parsed ``args``; returns the exit code."""
    t0 = time.perf_counter()
    out = generate_corpus(args.out, n_speakers=args.speakers, seed=args.seed,
                          faceformer=args.faceformer, workers=args.workers,
                          progress=not getattr(args, "no_progress", False),
                          sentences=_parse_ranges(args.sentences) if args.sentences else None)
    meta = json.loads((out / "metadata.json").read_text())
    print(f"wrote {len(meta['utterances'])} utterances of {len(meta['speakers'])} speakers "
          f"to {out} in {time.perf_counter() - t0:.1f} s")
    return 0


def main_synth(argv: list[str] | None = None) -> int:
    """Stand-alone entry point (``python -m memorytalker.data.synth --out DIR``)."""
    parser = argparse.ArgumentParser(prog="memorytalker data synth", description=__doc__.split("\n")[0])
    add_synth_arguments(parser)
    try:
        return run_synth(parser.parse_args(argv))
    except MemoryTalkerError as err:
        parser.exit(2, f"memorytalker: error: {err}\n")


if __name__ == "__main__":
    raise SystemExit(main_synth())
