"""Inference benchmark: backbone / model / override times, real-time factor, peak RSS.

    .venv/bin/python bench/inference.py [--checkpoint CKPT] [--lengths 1 10 60 600] [--threads 2]
    .venv/bin/python bench/inference.py --release [--checkpoint OUT.safetensors] [--precision float32 bfloat16]

Uses the bundled default checkpoint (whisper-tiny backbone) when present, else a randomly
initialised model of the default architecture on the bundled face (same cost). Audio is
speech-like noise (amplitude-modulated harmonics). Each length runs three passes after a
warm-up; the median is printed. Peak RSS is read from the kernel (VmHWM) after each length,
so it is monotone over the run. Targets: RTF <= 0.03 for 10 s, 60 s and 10 min clips;
override re-run <= 50 ms for 10 s.

``--release``: an imported full-size release model (hubert-base, 5,023 vertices = 15,069-d
output, stage 2). Without ``--checkpoint`` one is made from random weights in a child process
(a release-named state dict written with ``torch.save`` and converted by ``import_release``,
so the loading process's peak RSS is the engine's alone). Each ``--precision`` runs in its own
process (so each peak RSS is its own) and reports its largest vertex deviation from the
float32 result in mm. The same run times a baseline with the same threads and clips: the
release's forward as the release code computes it (``bench/release_baseline.py``: plain
transformers ``HubertModel`` + the release's ops, float32, eager, on the checkpoint's weights
exported under the release's names), in its own process (its row, peak RSS, and vertices:
their deviation from ours is printed), then once more in one process with each precision,
passes alternated, for the ratios ours / baseline of wall and CPU time (they hold under a
drifting load, where wall times do not). Context (issue 9): the release code
took 0.55-0.85 s for 10 s on an idle machine of this type, peak RSS 1.17 GB; the target is
>= 2x faster than the release with outputs within 0.1 mm of float32.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def speechlike(seconds: float, seed: int = 0) -> np.ndarray:
    sr = 16000
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * sr)) / sr
    f0 = 120 + 30 * np.sin(2 * np.pi * 0.7 * t)
    phase = 2 * np.pi * np.cumsum(f0) / sr
    voiced = sum(np.sin(k * phase) / k for k in range(1, 12))
    env = np.clip(np.sin(2 * np.pi * 2.5 * t), 0, None) ** 0.5
    return (0.2 * env * voiced + 0.005 * rng.standard_normal(t.size)).astype(np.float32)


def peak_rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def make_engine(checkpoint: str | None, tmp: Path):
    """The engine to time and what it is: ``checkpoint``, else the bundled default, else a
    random model of the default architecture saved in the folder ``tmp``."""
    from memorytalker.model.inference import Engine
    from memorytalker.paths import default_checkpoint

    path = checkpoint or (default_checkpoint() if default_checkpoint().exists() else None)
    if path:
        return Engine.from_checkpoint(path), str(path)
    from memorytalker.config import load_json, model_config_from_dict
    from memorytalker.media.face import load_face_asset
    from memorytalker.model import MemoryTalker
    from memorytalker.model.checkpoint import save_checkpoint
    from memorytalker.phonetics.phones import PHONES

    asset = load_face_asset()
    mcfg = load_json(Path(__file__).resolve().parents[1] / "configs" / "default.json")["model"]
    cfg = model_config_from_dict({**mcfg, "n_vertices": asset.n_vertices, "n_slots": len(PHONES),
                                  "slot_labels": list(PHONES)})
    path = tmp / "random.safetensors"
    save_checkpoint(path, MemoryTalker(cfg), asset.neutral, asset.triangles, {"stage": 0})
    return Engine.from_checkpoint(path), "random init (default architecture)"


RELEASE_SECONDS_10S = (0.55, 0.85)   # the release code, 10 s clip, this machine type (issue 9)
RELEASE_PEAK_RSS_GB = 1.17


def make_release_checkpoint(out: Path, n_vertices: int = 5023, seed: int = 0) -> Path:
    """A full-size random release model (hubert-base, stage 2) as the release saves it, imported."""
    import torch
    from transformers import HubertConfig

    from memorytalker.config import BackboneConfig, ModelConfig, StyleEncoderConfig
    from memorytalker.model import MemoryTalker
    from memorytalker.model.release_import import import_release, release_state_dict
    from memorytalker.model.speech import clean_hubert_config

    hub = clean_hubert_config(HubertConfig(vocab_size=32).to_dict())  # transformers' defaults = hubert-base
    cfg = ModelConfig(n_vertices=n_vertices, variant="release", n_slots=32, channels=96, key_kappa=None,
                      head="motion", ppe_dropout=0.1, motion_bias=True,
                      backbone=BackboneConfig(name="hubert", hidden_dim=768, hubert=hub),
                      style=StyleEncoderConfig(bank_channels=128, channels=128, kernel=5, embedding=256,
                                               projection=32))
    torch.manual_seed(seed)
    model = MemoryTalker(cfg)
    with torch.no_grad():  # as the reference harness: un-zero the output head, un-saturate sigmoid(f_s)
        model.decoder.head.weight.normal_(0.0, 1e-3)
        model.style_encoder.to_slots.weight.mul_(0.01)
    pth = out.with_suffix(".pth")
    torch.save(release_state_dict(model), pth)
    template = (np.random.default_rng(seed).standard_normal((n_vertices, 3)) * 0.05).astype(np.float32)
    import_release(pth, out, dataset="vocaset", template=template)
    pth.unlink()
    return out


def export_release_files(checkpoint: str, folder: Path) -> None:
    """What the baseline reads: the checkpoint's weights under the release's names
    (``state_dict.pth``, as the release saves them), its HuBERT config and template."""
    import json

    import torch

    from memorytalker.model.checkpoint import build_model, load_checkpoint
    from memorytalker.model.release_import import release_state_dict

    ckpt = load_checkpoint(checkpoint)
    if ckpt.config.variant != "release" or ckpt.config.frames_per_content != 1:
        sys.exit(f"{checkpoint}: the baseline is the release's VOCASET model; this checkpoint is not one")
    folder.mkdir(parents=True, exist_ok=True)
    torch.save(release_state_dict(build_model(ckpt)), folder / "state_dict.pth")
    (folder / "hubert_config.json").write_text(json.dumps(ckpt.config.backbone.hubert))
    np.save(folder / "template.npy", np.asarray(ckpt.template, np.float32))


def baseline_run(folder: str, seconds: list[float], threads: int, repeats: int, save: str | None) -> None:
    """The release's forward (bench/release_baseline.py) in this process: one row per length."""
    import json

    import torch
    from release_baseline import ReleaseForward

    torch.set_num_threads(threads)
    d = Path(folder)
    t0 = time.perf_counter()
    model = ReleaseForward(torch.load(d / "state_dict.pth", weights_only=True),
                           json.loads((d / "hubert_config.json").read_text()), np.load(d / "template.npy"))
    load = time.perf_counter() - t0
    model(speechlike(2.0))  # warm-up
    for s in seconds:
        if int(s * 50) / 50 * 30 > model.max_frames:
            print(f"| release code (baseline) | {s:g} s | the release cannot run it: its PPE table ends at "
                  f"{model.max_frames} frames ({model.max_frames / 30:.0f} s) |", flush=True)
            continue
        wav = speechlike(s)
        tots, cpus, parts = [], [], []
        for _ in range(repeats if s <= 60 else 1):
            t, c = time.perf_counter(), time.process_time()
            vertices, p = model(wav)
            tots.append(time.perf_counter() - t)
            cpus.append(time.process_time() - c)
            parts.append(p)
        print_row("release code (baseline)", s, load, tots, cpus, parts, None)
        if save and s == 10:
            np.save(save, vertices - model.template.numpy().reshape(1, -1, 3))


def paired_run(folder: str, checkpoint: str, precision: str, seconds: float, threads: int, pairs: int) -> dict:
    """Baseline and engine in one process, passes alternated (B, O, B, O, ...) on one clip: the
    per-pair ratios ours / baseline see the same load, however it drifts."""
    import json

    import torch
    from release_baseline import ReleaseForward

    from memorytalker.model.inference import Engine

    torch.set_num_threads(threads)
    d = Path(folder)
    base = ReleaseForward(torch.load(d / "state_dict.pth", weights_only=True),
                          json.loads((d / "hubert_config.json").read_text()), np.load(d / "template.npy"))
    engine = Engine.from_checkpoint(checkpoint, precision=precision)
    wav = speechlike(seconds)

    def ours():
        np.asarray(engine.decode(engine.encode(wav)).vertices)

    base(speechlike(2.0))
    ours()
    walls, cpus = [], []
    for _ in range(pairs):
        pair = []
        for f in (lambda: base(wav), ours):
            t, c = time.perf_counter(), time.process_time()
            f()
            pair.append((time.perf_counter() - t, time.process_time() - c))
        walls.append(pair[1][0] / pair[0][0])
        cpus.append(pair[1][1] / pair[0][1])
    return {"wall": statistics.median(walls), "cpu": statistics.median(cpus), "walls": walls, "cpus": cpus}


def print_row(name: str, s: float, load: float, tots: list[float], cpus: list[float], parts: list[dict],
              ovs: list[float] | None) -> None:
    """One row of the --release table (median pass; its stage times)."""
    med = statistics.median
    i = tots.index(med(tots)) if len(tots) % 2 else 0
    p = parts[i]
    print(f"| {name} | {s:g} s | {load:.2f} | {p['backbone']:.3f} | {p['content']:.3f} | {p['style']:.3f} | "
          f"{p['decode']:.3f} | {med(tots):.3f} (min {min(tots):.3f}) | {min(cpus):.3f} | {med(tots) / s:.4f} | "
          f"{'-' if ovs is None else f'{med(ovs):.3f}'} | {peak_rss_mb():.0f} |", flush=True)


def release_run(checkpoint: str, precision: str, seconds: list[float], threads: int, repeats: int,
                save: str | None) -> None:
    """One precision in this process: timings, override, peak RSS; vertices of 10 s saved."""
    import torch

    from memorytalker.model.inference import Engine, Overrides

    torch.set_num_threads(threads)
    t0 = time.perf_counter()
    engine = Engine.from_checkpoint(checkpoint, precision=precision)
    load = time.perf_counter() - t0
    engine.infer(speechlike(2.0))  # warm-up
    for s in seconds:
        wav = speechlike(s)
        tots, cpus, ovs, parts = [], [], [], []
        for r in range(repeats if s <= 60 else 1):
            t, c = time.perf_counter(), time.process_time()
            clip = engine.encode(wav)
            res = engine.decode(clip)
            np.asarray(res.vertices)  # every frame's vertices computed
            tots.append(time.perf_counter() - t)
            cpus.append(time.process_time() - c)
            stages = {k: res.timings[k] for k in ("backbone", "content", "style")}
            parts.append({**stages, "decode": tots[-1] - sum(stages.values())})  # all frames' vertices
            t = time.perf_counter()
            engine.decode(clip, Overrides(style_scale=1.7 + r))
            ovs.append(time.perf_counter() - t)
        print_row(precision, s, load, tots, cpus, parts, ovs)
        if save and s == 10:
            np.save(save, np.asarray(res.vertices) - res.template[None])  # offsets (T, V, 3)


def release_main(args, tmp: Path) -> None:
    import subprocess

    ckpt = args.checkpoint
    if not ckpt:
        ckpt = str(tmp / "release_random.safetensors")
        t = time.perf_counter()
        subprocess.run([sys.executable, __file__, "--make-release", ckpt], check=True)
        print(f"checkpoint: random full-size release model (hubert-base, 5,023 vertices, stage 2), "
              f"made and imported in {time.perf_counter() - t:.1f} s")
    else:
        print(f"checkpoint: {ckpt}")
    print(f"threads: {args.threads}; audio: speech-like, {', '.join(f'{s:g} s' for s in args.lengths)}")
    files = tmp / "release_files"
    subprocess.run([sys.executable, __file__, "--export-release", ckpt, "--save", str(files)], check=True)
    print()
    print("| run | audio | load s | CNN s | transformer+head s | style s | decode s | total s | CPU s (min) | RTF "
          "| override s | peak RSS MB |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    common = ["--threads", str(args.threads), "--repeats", str(args.repeats), "--lengths", *map(str, args.lengths)]
    outs = {}
    for run in ["baseline", *args.precision]:
        outs[run] = tmp / f"{run}.npy"
        what = ["--baseline-run", str(files)] if run == "baseline" else ["--release-run", ckpt, "--precision", run]
        subprocess.run([sys.executable, __file__, *what, *common, "--save", str(outs[run])], check=True)
    import json

    print(f"\nours / release code, 10 s clip, in one process with passes alternated (baseline, ours) x "
          f"{args.repeats}: median of the per-pair ratios (< 1 is faster; target <= 0.5)")
    for prec in args.precision:
        paired = tmp / f"paired_{prec}.json"
        subprocess.run([sys.executable, __file__, "--paired-run", str(files), "--checkpoint", ckpt, "--precision", prec,
                        "--threads", str(args.threads), "--repeats", str(args.repeats), "--times", str(paired)],
                       check=True)
        r = json.loads(paired.read_text())
        print(f"  {prec}: wall {r['wall']:.2f} (pairs {', '.join(f'{x:.2f}' for x in r['walls'])}), "
              f"CPU {r['cpu']:.2f} (pairs {', '.join(f'{x:.2f}' for x in r['cpus'])})", flush=True)
    base = np.load(outs["baseline"])
    ref = outs.get("float32")
    for prec, path in outs.items():  # offsets: their difference is the vertices' difference
        if prec == "baseline" or not path.exists():
            continue
        d = 1e3 * np.linalg.norm(np.load(path) - base, axis=-1)  # (T, V) mm
        print(f"\n{prec} vs the release code, 10 s clip: vertex deviation max {d.max():.4f} mm, mean {d.mean():.4f} mm")
        if prec != "float32" and ref and ref.exists():
            d = 1e3 * np.linalg.norm(np.load(path) - np.load(ref), axis=-1)
            print(f"{prec} vs float32, 10 s clip: vertex deviation max {d.max():.4f} mm, 99.9th percentile "
                  f"{np.percentile(d, 99.9):.4f} mm, mean {d.mean():.4f} mm (target: max <= 0.1 mm)")
    print(f"(the float32 offsets reach {1e3 * float(np.linalg.norm(base, axis=-1).max()):.1f} mm; CPU s: the "
          "process's CPU time for the pass, all threads; on a machine shared\n with other jobs it stays nearer "
          "the unloaded cost than the wall time does)")
    lo, hi = RELEASE_SECONDS_10S
    print(f"context (issue 9): the release code took {lo}-{hi} s for 10 s on an idle machine of this type, "
          f"peak RSS {RELEASE_PEAK_RSS_GB} GB")


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint")
    ap.add_argument("--lengths", type=float, nargs="+", default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--release", action="store_true", help="benchmark an imported full-size release model")
    ap.add_argument("--precision", nargs="+", default=["float32", "bfloat16"], choices=["float32", "bfloat16"])
    ap.add_argument("--make-release", help=argparse.SUPPRESS)
    ap.add_argument("--release-run", help=argparse.SUPPRESS)
    ap.add_argument("--save", help=argparse.SUPPRESS)
    ap.add_argument("--export-release", help=argparse.SUPPRESS)
    ap.add_argument("--baseline-run", help=argparse.SUPPRESS)
    ap.add_argument("--paired-run", help=argparse.SUPPRESS)
    ap.add_argument("--times", help=argparse.SUPPRESS)
    return ap.parse_args()


def main() -> None:
    """Run the benchmark with SIGTERM and SIGHUP raised like Ctrl-C
    (:func:`memorytalker.utils.signals.signals_as_exceptions`): on every exit the child
    process that runs is killed (by ``subprocess.run``) and the temporary folder (the
    ``--release`` checkpoint and outputs, about 400 MB) is removed; an interruption exits
    with 128 + the signal number. The child processes (hidden options) write only into the
    parent's folder."""
    import tempfile

    from memorytalker.utils.signals import exit_status, signals_as_exceptions

    args = parse_args()
    try:
        with signals_as_exceptions():
            if not child_run(args):
                with tempfile.TemporaryDirectory(prefix="mt-bench-") as tmp:
                    run(args, Path(tmp))
    except KeyboardInterrupt as err:
        print(f"bench/inference.py: {str(err) or 'interrupted'}; temporary files removed", file=sys.stderr)
        sys.exit(exit_status(err))


def child_run(args: argparse.Namespace) -> bool:
    """Run the step of a child process (the hidden options); False: this is the parent."""
    if args.make_release:
        make_release_checkpoint(Path(args.make_release))
        return True
    if args.export_release:
        export_release_files(args.export_release, Path(args.save))
        return True
    if args.release_run:
        release_run(args.release_run, args.precision[0], args.lengths, args.threads, args.repeats, args.save)
        return True
    if args.baseline_run:
        baseline_run(args.baseline_run, args.lengths, args.threads, args.repeats, args.save)
        return True
    if args.paired_run:
        import json

        r = paired_run(args.paired_run, args.checkpoint, args.precision[0], 10.0, args.threads, args.repeats)
        Path(args.times).write_text(json.dumps(r))
        return True
    return False


def run(args: argparse.Namespace, tmp: Path) -> None:
    """The benchmark, its temporaries in the folder ``tmp``."""
    if args.release:
        args.lengths = args.lengths or [10, 60]
        release_main(args, tmp)
        return
    args.lengths = args.lengths or [1, 10, 60, 600]
    import torch

    from memorytalker.model.inference import Overrides

    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    engine, source = make_engine(args.checkpoint, tmp)
    bb = engine.backbone
    print(f"checkpoint: {source}")
    print(f"backbone: {bb.name}  params {bb.num_parameters():,}  (load {time.perf_counter() - t0:.2f} s)")
    counts = engine.model.parameter_counts()
    print("model params: " + ", ".join(f"{k} {v:,}" for k, v in counts.items()) +
          f"  (total {sum(counts.values()):,})")
    print(f"threads: {torch.get_num_threads()}")
    engine.infer(speechlike(2.0))  # warm-up
    print()
    print("| audio | backbone s | content+style s | decode s | total s | RTF | override s | peak RSS MB |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for seconds in args.lengths:
        wav = speechlike(seconds)
        reps = args.repeats if seconds <= 60 else 1
        bbs, cs, ds, tots, ovs = [], [], [], [], []
        for r in range(reps):
            t = time.perf_counter()
            clip = engine.encode(wav)
            res = engine.decode(clip)
            tots.append(time.perf_counter() - t)
            bbs.append(clip.timings["backbone"])
            cs.append(clip.timings["content"] + clip.timings["style"])
            ds.append(res.timings["decode"])
            t = time.perf_counter()
            engine.decode(clip, Overrides(style_scale=1.7 + r))
            ovs.append(time.perf_counter() - t)
            del res
        med = statistics.median
        print(f"| {seconds:g} s | {med(bbs):.3f} | {med(cs):.3f} | {med(ds):.3f} | {med(tots):.3f} | "
              f"{med(tots) / seconds:.4f} | {med(ovs):.3f} | {peak_rss_mb():.0f} |", flush=True)
    print("\ntargets: RTF <= 0.03 (10 s, 60 s, 10 min); override <= 0.050 s for 10 s")


if __name__ == "__main__":
    main()
