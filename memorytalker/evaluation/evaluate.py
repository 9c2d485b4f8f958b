"""Evaluation with the paper's metrics: one row per checkpoint (the ablation), as Markdown + JSON.

    memorytalker eval --checkpoint CKPT --data DIR --split test
    memorytalker eval --checkpoint A --name "no memory" --checkpoint B --name "+ stage 1" \\
        --checkpoint C --name "+ stage 2" --oracle --data DIR --split test --json table.json

A stage-1 (or no-memory) checkpoint is evaluated with the generic memory, a stage-2 one with
its predicted style. Every row gets bootstrap 95 % intervals (utterances resampled) of LVE
and of the per-utterance mouth-opening amplitude r, the per-speaker amplitude order and, for
stylised rows, the speaker silhouette of the style features; consecutive rows get a paired
bootstrap interval of their LVE ratio; ``--sweep`` overrides the last checkpoint's style scale
(0 -> 3) and compares the resulting mouth-opening amplitudes with the speakers' true range. ``--oracle`` adds a ceiling
row for the last checkpoint: per test speaker
the style weights are fitted to that speaker's ground truth (the best that stylising the
memory can do; it is given the true style, by the data, not by the audio).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch

from memorytalker.data.datasets import open_dataset
from memorytalker.errors import MemoryTalkerError
from memorytalker.evaluation.metrics import (
    METRIC_INFO,
    MetricAccumulator,
    format_table,
    mouth_opening_amplitude,
    pearson_r,
    silhouette,
)
from memorytalker.evaluation.speech_proxies import BILABIAL_CLOSED_MM, bilabial_tightest
from memorytalker.media.face import load_face_asset
from memorytalker.model.inference import Engine, Overrides
from memorytalker.training.batch import Batch
from memorytalker.training.features import default_cache_dir, load_or_compute
from memorytalker.training.motion_space import MotionSpace
from memorytalker.utils.device import resolve_device
from memorytalker.utils.files import atomic_output, check_not_an_input, check_output_path

log = logging.getLogger(__name__)


def _clips_for(engine, dataset, cache_dir: Path, progress: bool):
    """ClipFeatures per sequence (backbone features read from / written to the cache)."""
    feats = load_or_compute(dataset, engine.backbone, cache_dir, engine.config, progress)
    return {sid: engine.features_from(h, m, m.shape[0] / 100.0) for sid, (h, m) in feats.items()}


def fit_oracle_weights(engine, clips: list, targets: list, space, steps: int = 60,
                       lr: float = 0.05) -> np.ndarray:
    """Per-speaker oracle: style weights (n,) minimising the vertex MSE on that speaker's GT.

    ``targets`` per clip: (T, K) motion-basis coefficients when ``space`` has a basis (the
    synthetic corpus: the loss needs no (T, V, 3) tensors), else (T, V, 3) offsets from the
    template; ``space`` a :class:`memorytalker.training.motion_space.MotionSpace`. All the
    speaker's clips go through the decoder as one padded batch per Adam step.
    """
    model = engine.model
    head = model.decoder.head
    start = torch.stack([model.style_weights(c.style)[0] for c in clips]).mean(0)
    w = torch.nn.Parameter(start.clone())
    opt = torch.optim.Adam([w], lr=lr)
    lens = [min(c.n_frames, len(t)) for c, t in zip(clips, targets, strict=False)]
    t_max, b = max(lens), len(clips)

    def pad(x: torch.Tensor, t: int) -> torch.Tensor:  # (1, T', d) -> (t, d)
        out = torch.zeros(t, x.shape[-1], dtype=x.dtype)
        n = min(t, x.shape[1])
        out[:n] = x[0, :n]
        return out

    k = model.cfg.frames_per_content
    parts = [torch.stack([pad(getattr(c.content, f), t_max * k) for c in clips])
             for f in ("logits", "key_address", "text_features")]
    dev = engine.device
    content = type(clips[0].content)(*(x.to(dev) for x in parts))
    mask = torch.zeros(b, t_max, dtype=torch.bool)
    shape = np.asarray(targets[0]).shape[1:]
    tgt = torch.zeros((b, t_max) + shape)
    for i, (t, target) in enumerate(zip(lens, targets, strict=False)):
        mask[i, :t] = True
        tgt[i, :t] = torch.as_tensor(np.asarray(target[:t], dtype=np.float32))
    basis = space.basis is not None
    mask, tgt = mask.to(dev), tgt.to(dev)
    batch = Batch(None, None, None, None if basis else tgt, mask, None, tgt if basis else None)
    with torch.no_grad():
        grams = space.grams(head) if basis else None
    for _ in range(steps):
        opt.zero_grad()
        y = model.decode(content, w[None].expand(b, -1), padding_mask=~mask, head=False).features
        space.terms(head, y, batch, grams=grams, want=("mse",))["mse"].backward()
        opt.step()
    return w.detach().cpu().numpy()


def evaluate_checkpoint(engine, dataset, *, generic: bool | None = None, oracle: bool = False,
                        closure: str = "auto", cache_dir: Path | None = None,
                        progress: bool = True) -> dict[str, Any]:
    """Metrics of one checkpoint on one split, plus per-speaker style figures; ``closure``
    the bilabial closure mode of the decode (:class:`~memorytalker.model.inference.Overrides`)."""
    n_model, n_data = int(engine.config.n_vertices), int(dataset.n_vertices)
    if n_model != n_data:                # before the (slow) features
        raise MemoryTalkerError(f"{engine.checkpoint_path}: the model animates {n_model} vertices, but "
                                f"the {dataset.kind} dataset at {dataset.root} has {n_data}: evaluate "
                                "a checkpoint of this dataset's mesh")
    stage = engine.checkpoint.info.get("stage")
    if generic is None:
        generic = stage != 2
    lip_gap_pairs = face = None
    if dataset.kind == "synthetic":
        face = load_face_asset()
        lip_gap_pairs = face.lip_gap_pairs
    acc = MetricAccumulator(dataset.require_lip_indices(), dataset.upper_face_indices,
                            lip_gap_pairs=lip_gap_pairs)
    cache_dir = cache_dir or default_cache_dir(dataset.root)
    torch.set_grad_enabled(False)
    clips = _clips_for(engine, dataset, cache_dir, progress)
    per_speaker: dict[str, dict[str, list]] = {}
    seqs = [dataset[i] for i in range(len(dataset))]
    dataset_index = {q.id: i for i, q in enumerate(seqs)}
    oracle_w: dict[str, np.ndarray] = {}
    style_features: list[np.ndarray] = []
    phone_hits = phone_total = 0
    tightest: dict[str, list[float]] = {"pred": [], "gt": []}     # mm, per bilabial
    if oracle:
        space = MotionSpace(engine.config.n_vertices, dataset.require_lip_indices(),
                            basis=dataset.motion_basis, unit="mm")
        torch.set_grad_enabled(True)
        for subj, idx in dataset.indices_by_subject().items():
            targets = [dataset.motion_coefficients(i) if space.basis is not None
                       else seqs[i].vertices - seqs[i].template[None] for i in idx]
            oracle_w[subj] = fit_oracle_weights(engine, [clips[seqs[i].id] for i in idx], targets, space)
        torch.set_grad_enabled(False)
    for seq in seqs:
        clip = clips[seq.id]
        ov = Overrides(generic=generic, closure=closure)
        if oracle:
            ov = Overrides(slot_weights=tuple(enumerate(map(float, oracle_w[seq.subject]))), closure=closure)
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
        style_features.append(np.asarray(res.style_features, dtype=np.float64))
        if lip_gap_pairs is not None:
            rec["amp_pred"].append(mouth_opening_amplitude(res.vertices[:t], lip_gap_pairs))
            rec["amp_gt"].append(mouth_opening_amplitude(seq.vertices[:t], lip_gap_pairs))
        phones = getattr(dataset.info(dataset_index[seq.id]), "phones", None) if face is not None else None
        if phones and face is not None:
            for key, verts in (("pred", res.vertices[:t]), ("gt", seq.vertices[:t])):
                tightest[key] += bilabial_tightest(1e3 * face.lip_gap(verts), phones, dataset.fps)
    torch.set_grad_enabled(True)
    results: dict[str, Any] = dict(acc.results())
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
    if tightest["pred"]:
        results.update(closure_figures(tightest["pred"], tightest["gt"]))
    results["per_sequence"] = [{k: r[k] for k in ("id", "n_frames", "lve", "amp_pred", "amp_gt") if k in r}
                               for r in acc.per_sequence]
    for r, seq in zip(results["per_sequence"], seqs, strict=False):
        r["speaker"] = seq.subject
    results.update(_intervals(results["per_sequence"]))
    if lip_gap_pairs is not None and len(speakers) >= 2:
        results.update(_speaker_order(speakers))
    if not generic and len(speakers) >= 2:
        results["style_silhouette"] = silhouette(np.stack(style_features), [q.subject for q in seqs])
    results["mode"] = "oracle" if oracle else ("generic" if generic else "stylised")
    results["closure"] = closure if engine.closure(closure) is not None else "off"
    results["checkpoint_sha256"] = engine.checkpoint_sha256
    results["n_sequences"] = len(seqs)
    return results


def closure_figures(pred_mm: list[float], gt_mm: list[float]) -> dict[str, Any]:
    """Bilabial closure of a split from the tightest lip gap (mm) of every /m b p/ in the
    prediction and the ground truth (:func:`~memorytalker.evaluation.speech_proxies.bilabial_tightest`
    of :meth:`~memorytalker.media.face.FaceAsset.lip_gap`): the share closed (tightest frame
    <= ``BILABIAL_CLOSED_MM``, 2.5 mm) and the median tightest gap, in metres like the other metrics."""
    p, g = np.asarray(pred_mm, np.float64), np.asarray(gt_mm, np.float64)
    return {"bilabials_closed": float(np.mean(p <= BILABIAL_CLOSED_MM)),
            "bilabial_median_gap": 1e-3 * float(np.median(p)),
            "gt_bilabials_closed": float(np.mean(g <= BILABIAL_CLOSED_MM)),
            "gt_bilabial_median_gap": 1e-3 * float(np.median(g)),
            "n_bilabials": int(p.size)}


BOOTSTRAP = 2000
"""Resamples of the bootstrap 95 % intervals (utterances drawn with replacement, seed 0)."""
FEW_UTTERANCES = 10
"""Below this many utterances ``eval`` warns that its bootstrap intervals are too narrow to
trust (resampling 2 utterances gives at most 3 distinct corpus means)."""


def _resamples(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, n, size=(BOOTSTRAP, n))


def _lve_of(seqs: list[dict], idx: np.ndarray) -> np.ndarray:
    """Corpus LVE (frame-weighted) of each resample row of ``idx``."""
    lve = np.array([r["lve"] for r in seqs])
    n = np.array([r["n_frames"] for r in seqs], dtype=np.float64)
    return (lve[idx] * n[idx]).sum(1) / n[idx].sum(1)


def _intervals(seqs: list[dict]) -> dict[str, Any]:
    """Bootstrap 95 % intervals of LVE and of the per-utterance amplitude r."""
    idx = _resamples(len(seqs))
    out: dict[str, Any] = {"lve_ci": np.percentile(_lve_of(seqs, idx), [2.5, 97.5]).tolist()}
    if seqs and "amp_pred" in seqs[0] and len(seqs) > 2:
        p = np.array([r["amp_pred"] for r in seqs])
        g = np.array([r["amp_gt"] for r in seqs])
        pi, gi = p[idx], g[idx]
        pc, gc = pi - pi.mean(1, keepdims=True), gi - gi.mean(1, keepdims=True)
        den = np.sqrt((pc ** 2).sum(1) * (gc ** 2).sum(1))
        r = np.where(den > 0, (pc * gc).sum(1) / np.where(den > 0, den, 1.0), np.nan)
        out["mouth_amplitude_r_ci"] = np.nanpercentile(r, [2.5, 97.5]).tolist()
    return out


def paired_lve_ratio(a: list[dict], b: list[dict]) -> dict[str, Any]:
    """LVE(a) / LVE(b) on the same sequences, with a paired bootstrap 95 % interval."""
    ids = [r["id"] for r in a]
    if ids != [r["id"] for r in b]:
        raise MemoryTalkerError("paired_lve_ratio: the two rows hold different sequences")
    idx = _resamples(len(a), seed=1)
    ratio = _lve_of(a, idx) / _lve_of(b, idx)
    full = np.arange(len(a))[None]
    return {"ratio": float((_lve_of(a, full) / _lve_of(b, full))[0]),
            "ci": np.percentile(ratio, [2.5, 97.5]).tolist()}


def _ranks(x: np.ndarray) -> np.ndarray:
    r = np.empty(len(x))
    r[np.argsort(x, kind="stable")] = np.arange(len(x))
    return r


def _speaker_order(speakers: dict[str, dict]) -> dict[str, Any]:
    """Do the speakers' predicted mouth-opening amplitudes come in the order of the true ones?
    Spearman rank correlation of the per-speaker means and whether the orders are equal."""
    names = [s for s, v in speakers.items() if v["mouth_amplitude_gt_mm"] is not None]
    pred = np.array([speakers[s]["mouth_amplitude_pred_mm"] for s in names])
    gt = np.array([speakers[s]["mouth_amplitude_gt_mm"] for s in names])
    rp, rg = _ranks(pred), _ranks(gt)
    rho = float(np.corrcoef(rp, rg)[0, 1]) if np.std(rp) > 0 and np.std(rg) > 0 else float("nan")
    return {"speaker_order_spearman": rho, "speaker_order_ok": bool(np.array_equal(rp, rg)),
            "speaker_order": [names[i] for i in np.argsort(gt)]}


def style_scale_sweep(engine, dataset, scales, cache_dir: Path | None = None,
                      progress: bool = True, closure: str = "auto") -> dict[str, Any]:
    """Mean mouth-opening amplitude (mm) of the split with the style scale overridden to each
    of ``scales``, against the range of the speakers' true (ground-truth) amplitudes: the sweep
    *spans* that range when its lowest value is at most the quietest speaker's and its highest
    at least the loudest speaker's."""
    pairs = dataset.lip_gap_pairs
    if pairs is None:
        raise MemoryTalkerError("the style-scale sweep needs lip-gap pairs (the synthetic corpus)")
    with torch.no_grad():
        clips = _clips_for(engine, dataset, cache_dir or default_cache_dir(dataset.root), progress)
        seqs = [dataset[i] for i in range(len(dataset))]
        gt: dict[str, list[float]] = {}
        for seq in seqs:
            gt.setdefault(seq.subject, []).append(mouth_opening_amplitude(seq.vertices, pairs))
        amp = []
        for s in scales:
            vals = [mouth_opening_amplitude(engine.decode(clips[q.id], Overrides(style_scale=float(s), closure=closure),
                                                          template=q.template).vertices, pairs) for q in seqs]
            amp.append(1e3 * float(np.mean(vals)))
    spk = {k: 1e3 * float(np.mean(v)) for k, v in gt.items()}
    lo, hi = min(spk.values()), max(spk.values())
    return {"scales": [float(s) for s in scales], "amplitude_mm": amp, "speaker_gt_mm": spk,
            "gt_range_mm": [lo, hi], "spans": bool(min(amp) <= lo and max(amp) >= hi)}


_NAN_REASONS = {
    "mouth_amplitude_r": "a correlation over {n} utterance(s) needs at least 3, with amplitudes "
                         "that differ (nan: undefined)",
    "mouth_amplitude_r_ci": "nan: too many resamples of so few utterances have no spread",
    "speaker_order_spearman": "nan: one speaker, or the speakers' amplitudes tie",
    "style_silhouette": "nan: needs at least 2 speakers with 2 utterances or more each",
}


def nan_reason(key: str, n_sequences: int) -> str:
    """Why the figure ``key`` of ``eval`` is nan on a split of ``n_sequences`` utterances."""
    return _NAN_REASONS.get(key, "nan: undefined on this split").format(n=n_sequences)


def _value(v: float, reason: str = "", digits: int = 3) -> str:
    """``v`` with ``digits`` decimals, or "nan (why)"."""
    v = float(v)
    if np.isnan(v):
        return f"nan ({reason})" if reason else "nan"
    return f"{v:.{digits}f}"


def few_utterances_warning(n_sequences: int) -> list[str]:
    """The warning ``eval`` prints (and writes to ``--json``) when its intervals rest on fewer
    than :data:`FEW_UTTERANCES` utterances; none otherwise."""
    if n_sequences >= FEW_UTTERANCES:
        return []
    return [f"the 95% intervals rest on {n_sequences} utterance(s) only: a bootstrap over so few "
            f"(fewer than {FEW_UTTERANCES}) draws the same few utterances again and again, so the "
            "intervals come out far too narrow to trust; evaluate a split with more utterances"]


def run_eval(args) -> int:
    resolve_device(args.device)  # a clear error before the dataset is read
    names = args.name or []
    if len(names) > len(args.checkpoint):
        raise MemoryTalkerError("more --name than --checkpoint arguments")
    scales = None
    if getattr(args, "sweep", None):
        try:
            scales = [float(x) for x in args.sweep.split(",") if x.strip()]
        except ValueError:
            raise MemoryTalkerError(f"--sweep {args.sweep!r}: expected numbers like 0,0.5,1,2,3") from None
        if not scales or not all(np.isfinite(scales)) or min(scales) < 0:
            raise MemoryTalkerError(f"--sweep {args.sweep!r}: expected finite scales >= 0")
    for out in (args.json, args.markdown):   # before the (long) evaluation, not after it
        if out is not None:
            check_output_path(out)
    check_not_an_input([args.json, args.markdown], {"a checkpoint": args.checkpoint})
    if args.json is not None and args.markdown is not None and \
            args.json.expanduser().resolve() == args.markdown.expanduser().resolve():
        raise MemoryTalkerError(f"--json and --markdown both name {args.json}")
    dataset = open_dataset(args.data, args.split, args.kind, lip_indices=args.lip_indices,
                           upper_face_indices=args.upper_face_indices)
    rows: dict[str, dict] = {}
    engine = None
    name = ""
    base = "off" if args.closure_row else "auto"
    for i, ckpt in enumerate(args.checkpoint):
        engine = Engine.from_checkpoint(ckpt, device=args.device)
        if args.closure_row and i == len(args.checkpoint) - 1 and engine.closure("auto") is None:
            raise MemoryTalkerError(f"--closure-row: {ckpt} has no bilabial closure (no closure "
                                    "detector, or a mesh other than the bundled face)")
        name = names[i] if i < len(names) else ckpt.stem
        rows[name] = evaluate_checkpoint(engine, dataset, generic=True if args.generic else None,
                                         closure=base, progress=not args.no_progress)
        rows[name]["checkpoint"] = str(ckpt)
    last = name
    pairs = list(zip(list(rows)[:-1], list(rows)[1:], strict=False))
    if args.oracle and engine is not None:     # of the last checkpoint, named so
        oracle = f"oracle style of {last} (ceiling)"
        rows[oracle] = dict(evaluate_checkpoint(engine, dataset, oracle=True, closure=base,
                                                progress=not args.no_progress),
                            checkpoint=str(args.checkpoint[-1]))
        pairs.append((last, oracle))
    if args.closure_row and engine is not None:
        closed = f"{last} + bilabial closure"
        rows[closed] = dict(evaluate_checkpoint(engine, dataset, generic=True if args.generic else None,
                                                closure="auto", progress=not args.no_progress),
                            checkpoint=str(args.checkpoint[-1]))
        pairs.append((last, closed))
    sweep = None
    if scales is not None and engine is not None:
        sweep = style_scale_sweep(engine, dataset, scales, progress=not args.no_progress, closure=base)
        sweep.update(name=last, checkpoint=str(args.checkpoint[-1]))
    kind = "synthetic" if dataset.kind == "synthetic" else dataset.kind
    table = format_table({name: {k: v for k, v in r.items() if k in METRIC_INFO}
                          for name, r in rows.items()}, dataset=kind)
    n_seq = len(dataset)
    extra = ["", f"split: {args.split} ({n_seq} sequences, {len(dataset.subjects)} speakers)"]
    warnings = few_utterances_warning(n_seq)
    for w in warnings:
        log.warning("%s", w)
    extra += [f"warning: {w}" for w in warnings]
    for row_name, r in rows.items():
        if any(isinstance(v, float) and np.isnan(v) for k, v in r.items() if k in METRIC_INFO):
            extra.append(f"{row_name}: nan in the table: that metric is undefined on this split "
                         "(no frames or vertices it is computed over)")
    for name, r in rows.items():
        if "phone_frame_accuracy" in r:
            extra.append(f"{name}: content-head phone frame accuracy = {r['phone_frame_accuracy']:.3f}")
        if "bilabials_closed" in r:
            extra.append(f"{name}: bilabial closure (tightest lip gap <= 2.5 mm) {100 * r['bilabials_closed']:.1f}% "
                         f"of {r['n_bilabials']} (ground truth {100 * r['gt_bilabials_closed']:.1f}%), median "
                         f"tightest {1e3 * r['bilabial_median_gap']:.2f} mm (ground truth "
                         f"{1e3 * r['gt_bilabial_median_gap']:.2f} mm)")
        if "mouth_amplitude_r" in r:
            ci = r.get("mouth_amplitude_r_ci")
            extra.append(f"{name}: Pearson r (mouth-opening amplitude, pred vs GT, per utterance) = "
                         f"{_value(r['mouth_amplitude_r'], nan_reason('mouth_amplitude_r', n_seq))}"
                         + (f" [95% CI {_value(ci[0])}, {_value(ci[1])}]" if ci else "")
                         + (f" ({nan_reason('mouth_amplitude_r_ci', n_seq)})"
                            if ci and not np.isnan(r["mouth_amplitude_r"]) and np.isnan(ci).any() else "")
                         + f"; mode {r['mode']}")
        extra.append(f"{name}: LVE {r['lve'] * 1e5:.3f} [95% CI {r['lve_ci'][0] * 1e5:.3f}, "
                     f"{r['lve_ci'][1] * 1e5:.3f}] x1e-5 m^2")
        if "speaker_order_spearman" in r:
            rho = _value(r['speaker_order_spearman'], nan_reason('speaker_order_spearman', n_seq), 2)
            extra.append(f"{name}: per-speaker amplitude order {'right' if r['speaker_order_ok'] else 'WRONG'} "
                         f"(Spearman {rho})")
        if "style_silhouette" in r:
            extra.append(f"{name}: speaker silhouette of the style features f_s = "
                         f"{_value(r['style_silhouette'], nan_reason('style_silhouette', n_seq))}")
    ratios = {}
    for prev, cur in pairs:
        ratios[f"{cur} / {prev}"] = paired_lve_ratio(rows[cur]["per_sequence"], rows[prev]["per_sequence"])
    for key, v in ratios.items():
        extra.append(f"LVE ratio {key} = {v['ratio']:.3f} [95% CI {v['ci'][0]:.3f}, {v['ci'][1]:.3f}] "
                     "(paired bootstrap over utterances)")
    if sweep is not None:
        pts = ", ".join(f"{s:g}: {a:.1f}" for s, a in zip(sweep["scales"], sweep["amplitude_mm"], strict=False))
        extra.append(f"style-scale sweep of {sweep['name']} (scale: mean mouth-opening amplitude mm) {pts}; "
                     "the speakers' "
                     f"true amplitudes span {sweep['gt_range_mm'][0]:.1f}-{sweep['gt_range_mm'][1]:.1f} mm: "
                     f"{'spanned' if sweep['spans'] else 'NOT spanned'}")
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
        doc, nulls = json_nulls({"split": args.split, "data": str(args.data), "rows": rows,
                                 "lve_ratios": ratios, "sweep": sweep, "warnings": warnings})
        for where, why in nulls.items():
            log.warning("%s is not a number on this split, written as null: %s", where, why)
        with atomic_output(args.json) as tmp:
            tmp.write_text(json.dumps({**doc, "nulls": nulls}, indent=2, allow_nan=False))
    return 0


#: Why a figure can be undefined (NaN) on a split (``eval --json`` writes null and this reason).
NULL_REASONS = {
    "mouth_amplitude_r": "the Pearson r of the mouth-opening amplitudes needs 3 or more utterances "
                         "whose amplitudes vary",
    "mouth_amplitude_r_ci": "the Pearson r of the mouth-opening amplitudes needs 3 or more "
                            "utterances whose amplitudes vary",
    "speaker_order_spearman": "the speakers' amplitude order needs 2 or more speakers whose "
                              "amplitudes differ",
    "style_silhouette": "the speaker silhouette needs 2 or more speakers with 2 or more "
                        "utterances each",
}


def json_nulls(obj: Any, where: str = "") -> tuple[Any, dict[str, str]]:
    """``(obj, nulls)``: ``obj`` with every NaN or infinite number replaced by None (strict
    JSON has no NaN), numpy values as plain Python, and ``{"rows/NAME/key": why}`` for each
    one replaced (the reason from :data:`NULL_REASONS`, else a general one)."""
    nulls: dict[str, str] = {}

    def walk(x: Any, path: str, key: str) -> Any:
        if isinstance(x, dict):
            return {k: walk(v, f"{path}/{k}" if path else str(k), str(k)) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [walk(v, f"{path}[{i}]", key) for i, v in enumerate(x)]
        if isinstance(x, np.ndarray):
            return walk(x.tolist(), path, key)
        if isinstance(x, np.generic):
            x = x.item()
        if isinstance(x, float) and not np.isfinite(x):
            nulls[path] = NULL_REASONS.get(key, f"{x} (not defined on this split)")
            return None
        return x

    return walk(obj, where, ""), nulls
