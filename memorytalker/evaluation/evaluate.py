"""Evaluation with the paper's metrics: one row per checkpoint (the ablation), as Markdown + JSON.

    memorytalker eval --checkpoint CKPT --data DIR --split test
    memorytalker eval --checkpoint A --name "no memory" --checkpoint B --name "+ stage 1" \\
        --checkpoint C --name "+ stage 2" --oracle --data DIR --split test --json table.json

A stage-1 (or no-memory) checkpoint is evaluated with the generic memory, a stage-2 one with
its predicted style. ``--oracle`` adds a ceiling row for the last checkpoint: per test speaker
the style weights are fitted to that speaker's ground truth (the best that stylising the
memory can do; it is given the true style, by the data, not by the audio).
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from memorytalker.errors import MemoryTalkerError
from memorytalker.utils.files import atomic_output, check_output_path, output_path_arg

log = logging.getLogger(__name__)


def _clips_for(engine, dataset, cache_dir: Path, progress: bool):
    """ClipFeatures per sequence (backbone features read from / written to the cache)."""
    from memorytalker.training.features import load_or_compute

    feats = load_or_compute(dataset, engine.backbone, cache_dir, engine.config, progress)
    return {sid: engine.features_from(h, m, m.shape[0] / 100.0) for sid, (h, m) in feats.items()}


def fit_oracle_weights(engine, clips: list, gts: list, templates: list, steps: int = 60,
                       lr: float = 0.05) -> np.ndarray:
    """Per-speaker oracle: style weights (n,) minimising vertex MSE on that speaker's GT."""
    import torch

    model = engine.model
    start = torch.stack([model.style_weights(c.style)[0] for c in clips]).mean(0)
    w = torch.nn.Parameter(start.clone())
    opt = torch.optim.Adam([w], lr=lr)
    for _ in range(steps):
        opt.zero_grad()
        loss = 0.0
        for c, gt, tpl in zip(clips, gts, templates):
            with torch.no_grad():
                content = type(c.content)(c.content.logits.clone(), c.content.key_address.clone(),
                                          c.content.text_features.clone())
            out = model.decode(content, w[None])
            pred = torch.from_numpy(tpl).to(engine.device)[None] + out.offsets[0]
            loss = loss + ((pred - torch.from_numpy(gt).to(engine.device)) ** 2).mean()
        (loss / len(clips)).backward()
        opt.step()
    return w.detach().cpu().numpy()


def evaluate_checkpoint(engine, dataset, *, generic: bool | None = None, oracle: bool = False,
                        cache_dir: Path | None = None, progress: bool = True) -> dict[str, Any]:
    """Metrics of one checkpoint on one split, plus per-speaker style figures."""
    import torch

    from memorytalker.media.face import load_face_asset
    from memorytalker.model.inference import Overrides
    from memorytalker.evaluation.metrics import MetricAccumulator, mouth_opening_amplitude, pearson_r

    stage = engine.checkpoint.info.get("stage")
    if generic is None:
        generic = stage != 2
    lip_gap_pairs = None
    if dataset.kind == "synthetic":
        lip_gap_pairs = load_face_asset().lip_gap_pairs
    acc = MetricAccumulator(dataset.require_lip_indices(), dataset.upper_face_indices,
                            lip_gap_pairs=lip_gap_pairs)
    cache_dir = cache_dir or Path(dataset.root) / "cache"
    torch.set_grad_enabled(False)
    clips = _clips_for(engine, dataset, cache_dir, progress)
    per_speaker: dict[str, dict[str, list]] = {}
    seqs = [dataset[i] for i in range(len(dataset))]
    oracle_w: dict[str, np.ndarray] = {}
    phone_hits = phone_total = 0
    if oracle:
        torch.set_grad_enabled(True)
        for subj, idx in dataset.indices_by_subject().items():
            oracle_w[subj] = fit_oracle_weights(engine, [clips[seqs[i].id] for i in idx],
                                                [seqs[i].vertices for i in idx],
                                                [seqs[i].template for i in idx])
        torch.set_grad_enabled(False)
    for seq in seqs:
        clip = clips[seq.id]
        ov = Overrides(generic=generic)
        if oracle:
            ov = Overrides(slot_weights=tuple(enumerate(map(float, oracle_w[seq.subject]))))
        res = engine.decode(clip, ov, template=seq.template)
        t = min(res.n_frames, seq.n_frames)
        acc.add(res.vertices[:t], seq.vertices[:t], seq.template, seq_id=seq.id)
        if seq.phone_labels is not None and engine.config.head == "phone":
            labels = np.asarray(seq.phone_labels)[:t]
            phone_hits += int((res.content_logits[:t].argmax(1) == labels).sum())
            phone_total += int(labels.size)
        rec = per_speaker.setdefault(seq.subject, {"scale": [], "weights": [], "amp_pred": [], "amp_gt": []})
        rec["scale"].append(res.style_scale)
        rec["weights"].append(res.style_weights)
        if lip_gap_pairs is not None:
            rec["amp_pred"].append(mouth_opening_amplitude(res.vertices[:t], lip_gap_pairs))
            rec["amp_gt"].append(mouth_opening_amplitude(seq.vertices[:t], lip_gap_pairs))
    torch.set_grad_enabled(True)
    results = dict(acc.results())
    speakers = {}
    for subj, rec in per_speaker.items():
        true_style = dataset.speaker(subj) or {}
        speakers[subj] = {
            "style_scale_mean": float(np.mean(rec["scale"])),
            "style_weights_mean": np.mean(rec["weights"], axis=0).round(4).tolist(),
            "mouth_amplitude_pred_mm": 1e3 * float(np.mean(rec["amp_pred"])) if rec["amp_pred"] else None,
            "mouth_amplitude_gt_mm": 1e3 * float(np.mean(rec["amp_gt"])) if rec["amp_gt"] else None,
            "true_style": dict(true_style["style"]) if "style" in true_style else None,
        }
    results["speakers"] = speakers
    if lip_gap_pairs is not None:
        amp_p = [a for r in per_speaker.values() for a in r["amp_pred"]]
        amp_g = [a for r in per_speaker.values() for a in r["amp_gt"]]
        results["mouth_amplitude_r"] = pearson_r(amp_p, amp_g) if len(amp_p) > 2 else float("nan")
    if phone_total:
        results["phone_frame_accuracy"] = phone_hits / phone_total
    results["mode"] = "oracle" if oracle else ("generic" if generic else "stylised")
    results["checkpoint_sha256"] = engine.checkpoint_sha256
    results["n_sequences"] = len(seqs)
    return results


METRICS_HELP = (
    "Metrics: LVE = mean over frames of the largest squared lip-vertex error; FVE = mean squared "
    "error over all vertices (VOCASET tables print it x1e-6); FDD = CodeTalker's upper-face "
    "dynamics deviation: per upper-face vertex the temporal std of the squared motion norm "
    "||v_t - template||^2, mean over vertices, GT minus prediction, averaged over sequences "
    "(squared units; VOCASET x1e-7). Lip max L2 (mean over frames of the largest lip-vertex L2 "
    "error) and LDTW (DTW between the lip trajectories, divided by the warping-path length) are "
    "this project's definitions: the paper names them but gives no formula or code.")


def add_eval_arguments(p: argparse.ArgumentParser) -> None:
    from memorytalker.utils.device import add_device_argument

    p.epilog = METRICS_HELP
    p.add_argument("--checkpoint", type=Path, action="append", required=True,
                   help="checkpoint(s); one table row each")
    p.add_argument("--name", action="append", help="row name for each --checkpoint")
    p.add_argument("--data", type=Path, required=True, help="dataset root")
    p.add_argument("--kind", default="auto", help="synthetic | vocaset | biwi | auto")
    p.add_argument("--split", default="test")
    p.add_argument("--lip-indices", help="lip vertex indices (.npy/.txt or FLAME_masks.pkl)")
    p.add_argument("--upper-face-indices", help="upper-face vertex indices")
    p.add_argument("--oracle", action="store_true", help="add the oracle-style row for the last checkpoint")
    p.add_argument("--generic", action="store_true", help="evaluate every checkpoint with the generic memory")
    p.add_argument("--json", type=output_path_arg, help="write the results as JSON")
    p.add_argument("--markdown", type=output_path_arg, help="write the table as Markdown")
    p.add_argument("--no-progress", action="store_true")
    add_device_argument(p, "cpu")


def run_eval(args) -> int:
    from memorytalker.data.datasets import open_dataset
    from memorytalker.model.inference import Engine
    from memorytalker.evaluation.metrics import METRIC_INFO, format_table

    from memorytalker.utils.device import resolve_device

    resolve_device(args.device)  # a clear error before the dataset is read
    names = args.name or []
    if len(names) > len(args.checkpoint):
        raise MemoryTalkerError("more --name than --checkpoint arguments")
    for out in (args.json, args.markdown):   # before the (long) evaluation, not after it
        if out is not None:
            check_output_path(out)
    if args.json is not None and args.markdown is not None and \
            args.json.expanduser().resolve() == args.markdown.expanduser().resolve():
        raise MemoryTalkerError(f"--json and --markdown both name {args.json}")
    dataset = open_dataset(args.data, args.split, args.kind, lip_indices=args.lip_indices,
                           upper_face_indices=args.upper_face_indices)
    rows: dict[str, dict] = {}
    engine = None
    for i, ckpt in enumerate(args.checkpoint):
        engine = Engine.from_checkpoint(ckpt, device=args.device)
        name = names[i] if i < len(names) else ckpt.stem
        rows[name] = evaluate_checkpoint(engine, dataset, generic=True if args.generic else None,
                                         progress=not args.no_progress)
    if args.oracle and engine is not None:
        rows["oracle style (ceiling)"] = evaluate_checkpoint(engine, dataset, oracle=True,
                                                             progress=not args.no_progress)
    kind = "synthetic" if dataset.kind == "synthetic" else dataset.kind
    table = format_table({name: {k: v for k, v in r.items() if k in METRIC_INFO}
                          for name, r in rows.items()}, dataset=kind)
    extra = ["", f"split: {args.split} ({len(dataset)} sequences, {len(dataset.subjects)} speakers)"]
    for name, r in rows.items():
        if "phone_frame_accuracy" in r:
            extra.append(f"{name}: content-head phone frame accuracy = {r['phone_frame_accuracy']:.3f}")
        if "mouth_amplitude_r" in r:
            extra.append(f"{name}: Pearson r (mouth-opening amplitude, pred vs GT, per utterance) = "
                         f"{r['mouth_amplitude_r']:.3f}; mode {r['mode']}")
    for name, r in rows.items():
        extra.append(f"{name}: style per speaker (true amplitude style -> predicted scale, mean w_s, "
                     "mouth-opening amplitude pred/GT):")
        for subj, sp in r["speakers"].items():
            true = (sp.get("true_style") or {}).get("amplitude")
            amp = ("" if sp["mouth_amplitude_pred_mm"] is None else
                   f", {sp['mouth_amplitude_pred_mm']:.1f}/{sp['mouth_amplitude_gt_mm']:.1f} mm")
            extra.append(f"    {subj}: {'-' if true is None else f'{true:.2f}'} -> scale "
                         f"{sp['style_scale_mean']:.2f}, mean w {np.mean(sp['style_weights_mean']):.2f}{amp}")
    text = table + "\n" + "\n".join(extra)
    print(text)
    if args.markdown:
        with atomic_output(args.markdown) as tmp:
            tmp.write_text(text + "\n")
    if args.json:
        with atomic_output(args.json) as tmp:
            tmp.write_text(json.dumps({"split": args.split, "data": str(args.data), "rows": rows},
                                      indent=2, default=float))
    return 0
