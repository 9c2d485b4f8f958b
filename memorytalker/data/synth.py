"""The synthetic multi-speaker talking-face corpus (the project's default training set).

``generate_corpus(out_dir)`` writes the layout of docs/ARCHITECTURE.md ("Synthetic corpus on
disk"): ``wav/``, ``arkit/``, ``templates.pkl``, ``metadata.json`` and, with
``faceformer=True``, ``vertices_npy/``.

**Speakers** (105 by default: 93 train, 6 val, 6 test; :func:`memorytalker.data.voices.split_counts`).
Each speaker is a voice of :mod:`memorytalker.data.voices` (espeak-ng variants on eight
accents, flite, Festival) with pitch, speed, loudness and vocal-tract knobs, an identity
template, and a hidden **speaking style**. Val and test speakers use voice families no
training speaker uses. **Sentences**: each training speaker says ``per_speaker`` (9) of
sentences 1-60 (a rotating window, so every sentence is said by many speakers), val and test
speakers say all of 61-80, which no training speaker says (:mod:`memorytalker.data.sentences`).

**Hidden style** (:class:`~memorytalker.phonetics.visemes.SpeakingStyle`), audible so that an
audio-only style encoder can infer it for unseen speakers, plus a part that is not:

- ``amplitude`` (mouth-opening scale, 0.6..1.4) rises with **loudness**: linear in dB of the
  loudness knob between ``AMP_LO`` (55 -> 0.6) and ``AMP_HI`` (175 -> 1.4). The knob sets the
  active-speech RMS level of the wav *and* its vocal-effort spectral tilt (-2 dB quiet ..
  +2 dB loud, :func:`effort_tilt`), so it stays audible when the recording level changes.
- ``protrusion`` (-1 spread .. +1 protruded) falls with the voice's **pitch** (measured median
  f0): ``clip(-1.2 * log2(f0 / 140 Hz), -1, 1)`` (low voices round more).
- ``smoothness`` (coarticulation width, 0.6..1.4) rises with the measured speaking **rate**
  (non-silent phones per second): ``clip(0.7 + 0.6 * (rate - 9.5) / 6.5, 0.6, 1.4)``;
  ``lead_s = 0.01 + 0.03 * (smoothness - 1) + N(0, 0.004)`` s (fast talkers anticipate).
- Not audible (random): ``asymmetry`` ~ U(-0.12, 0.12), ``rest_jaw`` ~ U(0, 0.05).

f0 (YIN, :mod:`memorytalker.media.pitch`) and rate are measured on calibration sentences 1-3 spoken by the speaker
(clean), whatever sentences the corpus holds; ``metadata.json`` records the knobs, the
measurements and the style.

**Recording realism** (training utterances only; :mod:`memorytalker.data.realism`): leading
and trailing silence of 0.05-1.2 / 0.05-0.8 s (with a breath in half of the long leads), then
with probability ``P_RECORDING`` a room / noise / microphone / level / codec chain. The
ground truth keeps the mouth closed in all added time (it is ``sil``); what was applied is in
each utterance's ``recording`` record. Val and test stay clean.

**Deterministic**: speaker ``k``'s RNG is seeded with ``(seed, 7, k)``, each utterance's with
``(seed, 2, k, sentence)``; the number of worker processes does not change any byte.

**Safe regeneration**: the corpus is built in a hidden sibling folder and swapped in at the
end; Ctrl-C or SIGTERM leave the old corpus as it was and no temporary folder.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import pickle
import shutil
import signal
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf

from memorytalker.errors import MemoryTalkerError
from memorytalker.media.audio import SAMPLE_RATE
from memorytalker.media.face import load_face_asset
from memorytalker.media.pitch import yin
from memorytalker.phonetics.phones import PHONES
from memorytalker.phonetics.visemes import STYLE_PARAMETERS, SpeakingStyle, arkit_weights
from memorytalker.utils.files import remove_stale_siblings, temp_sibling
from memorytalker.utils.processes import process_map
from memorytalker.utils.progress import terminal_progress

from .realism import pad_silence, record
from .sentences import EVAL_SENTENCES, SENTENCES, TRAIN_SENTENCES
from .speech import VoiceSpec, synthesize_many
from .synth_presets import DEFAULT_SPEAKERS, PRESETS, SENTENCES_PER_TRAIN_SPEAKER
from .voices import Voice, speaker_voices

log = logging.getLogger(__name__)

FORMAT = "memorytalker-synth"
VERSION = 2
FPS = 30
AMP_LO, AMP_HI = 55.0, 175.0
CALIBRATION_SENTENCES = (1, 2, 3)
P_RECORDING = 0.8
"""Share of training utterances passed through the recording chain (all get silences)."""

STYLE_AUDIBLE = {"amplitude": "loudness (active level and effort tilt)", "protrusion": "pitch",
                 "smoothness": "speaking rate", "lead_s": "speaking rate (plus noise)"}
STYLE_INAUDIBLE = ("asymmetry", "rest_jaw")


@dataclass(frozen=True)
class SpeakerSpec:
    """One synthetic speaker before calibration (``style`` is derived from its audio)."""

    name: str
    split: str
    voice: VoiceSpec
    number: int
    sentences: tuple[int, ...]


def _sentence_plan(split: str, index: int, wanted: set[int], per_speaker: int) -> tuple[int, ...]:
    if split != "train":
        return tuple(s for s in EVAL_SENTENCES if s in wanted)
    pool = [s for s in TRAIN_SENTENCES if s in wanted]
    if not pool:
        return ()
    k = min(per_speaker, len(pool))
    return tuple(sorted(pool[(index * k + j) % len(pool)] for j in range(k)))


def speaker_specs(n_speakers: int = DEFAULT_SPEAKERS, seed: int = 0,
                  sentences: Sequence[int] | None = None,
                  per_speaker: int = SENTENCES_PER_TRAIN_SPEAKER) -> list[SpeakerSpec]:
    """The speakers of a corpus: ``S001``.. in the order train, val, test."""
    wanted = set(range(1, len(SENTENCES) + 1)) if sentences is None else {int(s) for s in sentences}
    out = []
    index = {"train": 0, "val": 0, "test": 0}
    for i, (split, voice) in enumerate(speaker_voices(n_speakers, seed)):
        out.append(SpeakerSpec(f"S{i + 1:03d}", split, voice, i + 1,
                               _sentence_plan(split, index[split], wanted, per_speaker)))
        index[split] += 1
    return out


def amplitude_position(amplitude_knob: float) -> float:
    """Where a loudness knob lies between ``AMP_LO`` and ``AMP_HI``, in dB, clipped to 0..1."""
    x = 20 * math.log10(amplitude_knob / AMP_LO) / (20 * math.log10(AMP_HI / AMP_LO))
    return float(np.clip(x, 0.0, 1.0))


def amplitude_style(amplitude_knob: float) -> float:
    """Mouth-opening style amplitude (0.6..1.4) for a loudness knob: linear in dB."""
    return 0.6 + 0.8 * amplitude_position(amplitude_knob)


def effort_tilt(amplitude_knob: float) -> float:
    """Vocal-effort spectral tilt (dB, -2 quiet .. +2 loud) that goes with a loudness knob."""
    return round(-2.0 + 4.0 * amplitude_position(amplitude_knob), 4)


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


def identity_coeffs(names: Sequence[str], f0_hz: float, rng: np.random.Generator) -> dict[str, float]:
    """Random identity coefficients in [-0.8, 0.8]; ``gender`` follows the voice's f0."""
    out = {n: round(float(rng.uniform(-0.8, 0.8)), 4) for n in names}
    if "gender" in out:
        out["gender"] = round((-1 if f0_hz > 165.0 else 1) * float(rng.uniform(0.3, 0.9)), 4)
    return out


# ----------------------------------------------------------------------------- workers
def _measure(utts) -> tuple[float, float]:
    """(median f0 in Hz, non-silent phones per second) of clean utterances."""
    n_ph, dur = 0, 0.0
    for u in utts:
        speech = [p for p in u.phones if p[0] != "sil"]
        n_ph += len(speech)
        dur += sum(e - b for _, b, e in speech)
    f0 = yin(np.concatenate([u.wav for u in utts]), fmin=60, fmax=400, sr=SAMPLE_RATE, frame_length=1024)
    return float(np.median(f0)), n_ph / max(dur, 1e-6)


_FACE: dict[str | None, Any] = {}


def _face(path: str | None):
    if path not in _FACE:
        _FACE[path] = load_face_asset(path)
    return _FACE[path]


@dataclass(frozen=True)
class _Job:
    out_dir: str
    seed: int
    spec: SpeakerSpec
    faceformer: bool
    face_path: str | None


def _run_speaker(job: _Job) -> tuple[dict[str, Any], np.ndarray, list[dict[str, Any]]]:
    """Calibrate one speaker, derive its style and write its utterances.

    Returns (speaker record, template (V,3) float32, utterance records)."""
    spec, seed = job.spec, job.seed
    face = _face(job.face_path)
    voice = replace(spec.voice, effort_tilt=effort_tilt(spec.voice.amplitude))
    nums = list(CALIBRATION_SENTENCES) + [s for s in spec.sentences if s not in CALIBRATION_SENTENCES]
    made = dict(zip(nums, synthesize_many([SENTENCES[s - 1] for s in nums], voice), strict=True))
    f0, rate = _measure([made[s] for s in CALIBRATION_SENTENCES])
    rng = np.random.default_rng([seed, 7, spec.number])
    style = style_from_measurements(voice.amplitude, f0, rate, rng)
    ident = identity_coeffs(face.identity_names, f0, rng)
    template = face.template(ident).astype(np.float32)
    speaker = {
        "split": spec.split, "engine": voice.engine, "voice": voice.voice,
        "family": _family(voice), "pitch": voice.pitch, "speed": voice.speed,
        "amplitude": voice.amplitude, "formant": voice.formant, "effort_tilt": voice.effort_tilt,
        "identity": ident, "style": style.to_dict(),
        "measured": {"f0_hz": round(f0, 3), "phone_rate_hz": round(rate, 4)},
        "sentences": list(spec.sentences),
    }
    out = Path(job.out_dir)
    utts = []
    for s in spec.sentences:
        utt = made[s]
        urng = np.random.default_rng([seed, 2, spec.number, s])
        wav, phones = utt.wav, list(utt.phones)
        rec: dict[str, Any] = {}
        if spec.split == "train":
            wav, phones, rec = pad_silence(wav, phones, urng)
            if urng.uniform() < P_RECORDING:
                wav, chain = record(wav, urng)
                rec.update(chain)
        n_samples = len(wav)
        n_frames = max(1, int(round(n_samples / SAMPLE_RATE * FPS)))
        w = arkit_weights(phones, n_frames, FPS, style, face.blendshape_names, rng=urng)
        uid = f"{spec.name}_sentence{s:02d}"
        sf.write(out / "wav" / f"{uid}.wav", np.asarray(wav, np.float32), SAMPLE_RATE, subtype="PCM_16")
        np.save(out / "arkit" / f"{uid}.npy", w)
        if job.faceformer:
            verts = face.blend(w, template)
            np.save(out / "vertices_npy" / f"{uid}.npy", verts.reshape(n_frames, -1).astype(np.float32))
        shift = rec.get("lead_silence_s", 0.0)
        utts.append({
            "id": uid, "speaker": spec.name, "sentence": s, "text": utt.text,
            "n_frames": n_frames, "n_samples": n_samples,
            "phones": [[p, round(a, 6), round(b, 6)] for p, a, b in phones],
            "raw_phones": [[p, round(a + shift, 6), round(b + shift, 6)] for p, a, b in utt.raw_phones],
            "recording": rec,
        })
    return speaker, template, utts


def _family(voice: VoiceSpec) -> str:
    return Voice(voice.engine, voice.voice).family


# ----------------------------------------------------------------------------- corpus
def _is_corpus(folder: Path) -> bool:
    try:
        return json.loads((folder / "metadata.json").read_text()).get("format") == FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def _check_target(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise MemoryTalkerError(f"output {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not _is_corpus(out):
        raise MemoryTalkerError(f"output folder {out} is not empty and holds no synthetic "
                                f"corpus: choose an empty or new folder")


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt (like Ctrl-C) while the corpus is being built."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _pool_map(fn, items: list, workers: int, progress: bool, desc: str,
              describe=repr) -> list:
    """``[fn(it) for it in items]`` in ``workers`` processes, with a progress bar; a worker
    that dies ends it at once (:func:`memorytalker.utils.processes.process_map`)."""
    bar = terminal_progress(progress, unit="speaker", leave=False)
    bar.start(len(items), desc)
    try:
        return process_map(fn, items, workers, describe=describe, on_result=lambda i, r: bar.advance())
    finally:
        bar.close()


def _swap_in(built: Path, out: Path) -> None:
    """Replace ``out`` by ``built`` with two renames (signals blocked meanwhile)."""
    old = None
    blocked = {signal.SIGINT, signal.SIGTERM}
    prev = signal.pthread_sigmask(signal.SIG_BLOCK, blocked)
    try:
        if out.exists():
            old = out.with_name(f".{out.name}.old-{os.getpid()}")
            out.rename(old)
        built.rename(out)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, prev)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def split_summary(utterances: Sequence[dict], speakers: dict[str, dict]) -> dict[str, int]:
    """Utterances per split."""
    counts = {"train": 0, "val": 0, "test": 0}
    for u in utterances:
        counts[speakers[u["speaker"]]["split"]] += 1
    return counts


def corpus_warnings(counts: dict[str, int], speakers: dict[str, dict]) -> list[str]:
    """What a corpus lacks for training and evaluation (empty splits, a single train speaker)."""
    msgs = []
    empty = [s for s in ("train", "val", "test") if counts[s] == 0]
    if empty:
        msgs.append(f"split(s) {', '.join(empty)} came out empty: training needs train and val "
                    f"utterances and evaluation needs test ones (val/test speakers say sentences "
                    f"{EVAL_SENTENCES[0]}-{EVAL_SENTENCES[-1]}, train speakers "
                    f"{TRAIN_SENTENCES[0]}-{TRAIN_SENTENCES[-1]}; at least 4 speakers are needed). "
                    f"The smallest working corpus: --preset smoke (--speakers 4 --sentences 1-3,61-62)")
    n_train = sum(1 for sp in speakers.values() if sp["split"] == "train" and sp["sentences"])
    if counts["train"] and n_train < 2:
        msgs.append("only one training speaker has utterances: stage 2 (the style triplet loss) "
                    "needs at least 2")
    return msgs


def generate_corpus(out_dir: str | os.PathLike, n_speakers: int = DEFAULT_SPEAKERS, seed: int = 0,
                    faceformer: bool = False, workers: int = 2, progress: bool = True,
                    sentences: Sequence[int] | None = None,
                    face_path: str | os.PathLike | None = None,
                    per_speaker: int = SENTENCES_PER_TRAIN_SPEAKER) -> Path:
    """Write the synthetic corpus to ``out_dir`` and return its path.

    Args:
        out_dir: new or empty folder, or an earlier corpus (replaced only once the new one is
            complete; interrupted, the old one stays as it was).
        n_speakers: speakers ``S001``..; see :func:`memorytalker.data.voices.split_counts`.
        seed: fixes every random choice (knobs, styles' random part, identities, realism).
        faceformer: also write ``vertices_npy/<id>.npy`` (T, 3V) float32 (FaceFormer layout).
        workers: processes (the result does not depend on it).
        progress: show progress in the terminal.
        sentences: restrict to these sentence numbers (default: all).
        face_path: face asset npz (default: the bundled ``assets/face/head.npz``).
        per_speaker: sentences per training speaker (a rotating window over 1-60).
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2 ** 63:
        raise MemoryTalkerError(f"--seed {seed}: the seed must be a whole number from 0 to 2^63-1")
    face = load_face_asset(face_path)
    if sentences is not None:
        bad = sorted(int(s) for s in sentences if not 1 <= int(s) <= len(SENTENCES))
        if bad:
            raise MemoryTalkerError(f"sentence numbers {bad} are out of range 1..{len(SENTENCES)}")
    if per_speaker < 1:
        raise MemoryTalkerError(f"sentences per training speaker must be at least 1, not {per_speaker}")
    specs = speaker_specs(n_speakers, seed, sentences, per_speaker)
    _check_target(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_siblings(out, "building")
        build = temp_sibling(out, "building", "")
        for sub in ("wav", "arkit") + (("vertices_npy",) if faceformer else ()):
            (build / sub).mkdir(parents=True)
    except OSError as err:
        raise MemoryTalkerError(f"cannot create the corpus next to {out}: {err.strerror or err}") from err
    swapped = False
    try:
        with _sigterm_as_interrupt():
            jobs = [_Job(str(build), int(seed), spec, faceformer,
                         None if face_path is None else str(face_path)) for spec in specs]
            done = _pool_map(_run_speaker, jobs, workers, progress, "speakers",
                             describe=lambda job: f"speaker {job.spec.name}")
            speakers = {spec.name: rec for spec, (rec, _, _) in zip(specs, done, strict=True)}
            templates = {spec.name: tpl for spec, (_, tpl, _) in zip(specs, done, strict=True)}
            utts = [u for _, _, us in done for u in us]
            with open(build / "templates.pkl", "wb") as fh:
                pickler = pickle.Pickler(fh, protocol=2)
                pickler.fast = True  # no memo: the bytes do not depend on object identity
                pickler.dump(templates)
            counts = split_summary(utts, speakers)
            meta = {
                "format": FORMAT, "version": VERSION, "fps": FPS, "sample_rate": SAMPLE_RATE,
                "seed": int(seed), "face_asset_sha256": face.sha256,
                "blendshape_names": list(face.blendshape_names), "phone_inventory": list(PHONES),
                "style_parameters": list(STYLE_PARAMETERS),
                "style_audible": STYLE_AUDIBLE, "style_inaudible": list(STYLE_INAUDIBLE),
                "sentence_pools": {"train": list(TRAIN_SENTENCES), "eval": list(EVAL_SENTENCES)},
                "split_utterances": counts, "speakers": speakers, "utterances": utts,
            }
            (build / "metadata.json").write_text(json.dumps(meta, indent=1))
            _swap_in(build, out)
            swapped = True
    finally:
        if not swapped:
            shutil.rmtree(build, ignore_errors=True)
    for msg in corpus_warnings(counts, speakers):
        log.warning("%s: %s", out, msg)
    log.info("wrote %d utterances of %d speakers to %s in %.1f s", len(utts), len(specs), out,
             time.perf_counter() - t0)
    return out


# ----------------------------------------------------------------------------- CLI
def _parse_ranges(text: str) -> list[int]:
    out: list[int] = []
    try:
        for part in text.split(","):
            if "-" in part:
                a, b = part.split("-")
                if int(a) > int(b):
                    raise MemoryTalkerError(f"--sentences {text!r}: the range {part.strip()} runs "
                                            f"backwards (write {int(b)}-{int(a)})")
                out += list(range(int(a), int(b) + 1))
            elif part.strip():
                out.append(int(part))
    except ValueError:
        raise MemoryTalkerError(f"--sentences {text!r}: expected numbers like '1-5,61'") from None
    return out


def run_synth(args: argparse.Namespace) -> int:
    """Run ``memorytalker data synth`` with parsed ``args``; returns the exit code."""
    t0 = time.perf_counter()
    preset = PRESETS[getattr(args, "preset", None) or "default"]
    speakers = args.speakers if args.speakers is not None else preset["speakers"]
    text = args.sentences if args.sentences is not None else preset["sentences"]
    out = generate_corpus(args.out, n_speakers=speakers, seed=args.seed,
                          faceformer=args.faceformer, workers=args.workers,
                          progress=not getattr(args, "no_progress", False),
                          sentences=_parse_ranges(text) if text else None,
                          per_speaker=getattr(args, "per_speaker", SENTENCES_PER_TRAIN_SPEAKER))
    meta = json.loads((out / "metadata.json").read_text())
    counts = meta["split_utterances"]
    print(f"wrote {len(meta['utterances'])} utterances of {len(meta['speakers'])} speakers "
          f"(train {counts['train']}, val {counts['val']}, test {counts['test']}) "
          f"to {out} in {time.perf_counter() - t0:.1f} s")
    return 0

