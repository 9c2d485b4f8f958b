"""Check an imported release model against arrays the release code computed (equivalence check).

A reference folder has the layout of ``release-tiny`` (see ``tests/data/release_tiny/``):
``hubert_config.json`` (optional), ``template.npy``, and one folder per case with
``state_dict.pth`` and ``ref_<clip>.npz`` files holding the release's ``model_input``
waveform, ``template`` and intermediates. For each case the state dict is imported
(:func:`memorytalker.model.release_import.import_release`), the checkpoint is opened with the
ordinary :class:`~memorytalker.model.inference.Engine`, the clip is run through
``Engine.infer`` and every array the reference holds is compared with what that pass made
(intermediates are read off the real modules with forward hooks), against
``max|a - ref| <= atol + rtol * max|ref|`` (1e-6 + 1e-5 * max|ref| in float32; the mel
1e-2 dB, since its FFT arithmetic may differ; see the manifest).

    python -m memorytalker.model.release_reference REF_DIR [--case vocaset] [--dataset vocaset]

The same check runs on full-size models (hubert-base, 5,023 / 23,370 vertices): nothing here
depends on the sizes.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from memorytalker.errors import MemoryTalkerError
from memorytalker.media.audio import load_audio, normalise_waveform
from memorytalker.model.encoders import SpeakerEncoder
from memorytalker.model.inference import Engine
from memorytalker.model.release_import import import_release

#: array -> (atol, rtol); the criterion is max|a - ref| <= atol + rtol * max|ref|.
TOLERANCE: dict[str, tuple[float, float]] = {"mel": (1e-2, 0.0)}
DEFAULT_TOLERANCE = (1e-6, 1e-5)


@dataclass(frozen=True)
class ArrayCheck:
    name: str
    max_abs_err: float
    bound: float
    shape: tuple[int, ...]

    @property
    def ok(self) -> bool:
        return self.max_abs_err <= self.bound


def run_with_intermediates(engine: Engine, model_input: np.ndarray) -> dict[str, np.ndarray]:
    """Run ``engine.infer`` on a waveform and return the release's arrays from that very pass.

    ``model_input`` is the release's normalised waveform; the engine normalises again, which
    changes a zero-mean, unit-variance clip by about 1e-5 relative (var 0.99997), so the raw
    clip should be given when it is known. Keys follow the reference files (``hubert_conv``,
    ``hubert_hidden``, ``txt_logits``, ``f_txt``, ``mel``, ``style_emb256``, ``f_s``,
    ``style_scale``, ``w_s``, ``M_m_tilde`` / ``M_m``, ``K_txt``, ``f_m_key``, ``fusion``,
    ``decoded``, ``vertices``), time-major as there (``mel`` (80, F), ``vertices`` (T, 3V)).
    """
    model = engine.model
    hubert = model.hubert
    if hubert is None or not isinstance(model.style_encoder, SpeakerEncoder):
        raise MemoryTalkerError("the release's intermediate arrays need a release-variant engine")
    seen: dict[str, torch.Tensor] = {}

    def keep(name: str, pick: Callable[[Any], torch.Tensor] = lambda o: o) -> Callable[..., None]:
        def hook(_module: torch.nn.Module, _inputs: object, output: Any) -> None:
            seen[name] = pick(output).detach().clone()
        return hook

    handles = [
        hubert.feature_extractor.register_forward_hook(keep("hubert_conv", lambda o: o.transpose(1, 2)[0])),
        hubert.encoder.register_forward_hook(keep("hubert_hidden", lambda o: o.last_hidden_state[0])),
        model.style_encoder.output_layer.register_forward_hook(keep("style_emb256", lambda o: o[0])),
        model.fuse.register_forward_hook(keep("fusion", lambda o: o[0])),
        model.decoder.decoder.register_forward_hook(keep("decoded", lambda o: o[0])),
    ]
    try:
        clip = engine.encode(model_input)
        res = engine.decode(clip)
    finally:
        for h in handles:
            h.remove()
    stage = engine.checkpoint.info.get("stage")
    out = {k: v.numpy() for k, v in seen.items()}
    out.update(
        txt_logits=clip.content.logits[0].numpy(), f_txt=clip.content.text_features[0].numpy(),
        mel=clip.mel.numpy().T, K_txt=res.key_address, f_m_key=res.retrieved,
        vertices=np.asarray(res.vertices).reshape(res.n_frames, -1))
    if stage == 2:
        out.update(f_s=res.style_features, style_scale=np.array([res.predicted_style_scale], np.float32),
                   w_s=res.predicted_style_weights, M_m_tilde=res.stylised_memory)
    else:
        out.update(M_m=res.generic_memory)
    return out


def compare(ours: dict[str, np.ndarray], ref: Mapping[str, np.ndarray] | np.lib.npyio.NpzFile,
            skip: Collection[str] = ("model_input", "template")) -> list[ArrayCheck]:
    """One :class:`ArrayCheck` per reference array (a missing or misshapen one fails)."""
    checks = []
    for name in ref.files if hasattr(ref, "files") else ref:
        if name in skip:
            continue
        r = np.asarray(ref[name], dtype=np.float64)
        atol, rtol = TOLERANCE.get(name, DEFAULT_TOLERANCE)
        bound = atol + rtol * float(np.abs(r).max())
        a = ours.get(name)
        if a is None or np.shape(a) != r.shape:
            checks.append(ArrayCheck(name, float("inf"), bound, tuple(np.shape(a)) if a is not None else ()))
            continue
        err = float(np.abs(np.asarray(a, dtype=np.float64) - r).max())
        checks.append(ArrayCheck(name, err, bound, r.shape))
    return checks


def check_case(case_dir: Path, dataset: str, *, hubert_config: str | Path | dict[str, Any] | None = None,
               template: np.ndarray | None = None, clips: Collection[str] | None = None,
               work: Path | None = None) -> dict[str, list[ArrayCheck]]:
    """Import ``case_dir/state_dict.pth`` and check every ``ref_*.npz`` there: {clip: checks}."""
    refs = sorted(case_dir.glob("ref_*.npz"))
    if clips:
        refs = [r for r in refs if r.stem[4:] in clips]
    first = np.load(refs[0])
    tpl = np.asarray(first["template"] if template is None else template, np.float32).reshape(-1, 3)
    with tempfile.TemporaryDirectory(dir=work) as tmp:
        out = Path(tmp) / "imported.safetensors"
        import_release(case_dir / "state_dict.pth", out, dataset=dataset, template=tpl, hubert_config=hubert_config)
        engine = Engine.from_checkpoint(out)
        results = {}
        for ref_path in refs:
            ref = np.load(ref_path)
            wav = raw_clip(case_dir, ref_path.stem[4:], ref["model_input"])
            results[ref_path.stem[4:]] = compare(run_with_intermediates(engine, wav), ref)
    return results


def raw_clip(case_dir: Path, clip: str, model_input: np.ndarray) -> np.ndarray:
    """The clip's samples (``clip_<name>.wav`` beside the cases) when present and consistent with
    the reference's normalised ``model_input``; else ``model_input`` itself."""
    wav_path = case_dir.parent / f"clip_{clip}.wav"
    if wav_path.is_file():
        wav = load_audio(wav_path)
        if wav.shape == model_input.shape and np.array_equal(normalise_waveform(wav), model_input):
            return wav
    return np.asarray(model_input, np.float32)


def dataset_of(case: str) -> str:
    return "biwi" if "biwi" in case.lower() else "vocaset"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ref_dir", type=Path)
    ap.add_argument("--case", action="append", help="case folder(s) (default: every folder with a state_dict.pth)")
    ap.add_argument("--dataset", help="vocaset | biwi (default: from the case name)")
    ap.add_argument("--clip", action="append", help="clip name(s), e.g. 2s (default: all)")
    args = ap.parse_args(argv)
    cfg = args.ref_dir / "hubert_config.json"
    cases = args.case or sorted(p.parent.name for p in args.ref_dir.glob("*/state_dict.pth"))
    bad = 0
    for case in cases:
        res = check_case(args.ref_dir / case, args.dataset or dataset_of(case),
                         hubert_config=cfg if cfg.is_file() else None, clips=args.clip)
        for clip, checks in res.items():
            for c in checks:
                bad += not c.ok
                print(f"{case:16s} {clip:4s} {c.name:14s} max|err| {c.max_abs_err:.3g}  bound {c.bound:.3g}  "
                      f"{'ok' if c.ok else 'FAIL'}")
    print("all arrays within tolerance" if not bad else f"{bad} array(s) outside tolerance")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
