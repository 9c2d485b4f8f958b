"""Two-stage training: stage 1 (memorizing) and stage 2 (animating, style encoder only).

    memorytalker train --stage 1 --config configs/default.json [--resume]
    memorytalker train --stage 2 --config configs/default.json [--init STAGE1.safetensors]

With ``head = "phone"`` stage 1 starts with step 0: the content head is trained as a
frame-level phone recogniser on the corpus's exact phone labels (cross-entropy), so slot k
stands for phone k; it is then frozen. With ``head = "motion"`` (the release's way) the head
is trained only through the motion losses.

Runs unchanged under ``torchrun --nproc_per_node N`` (DistributedDataParallel; gloo on CPU,
NCCL on GPUs): each rank takes a strided share of every epoch's batches, rank 0 validates,
logs and writes checkpoints.

Output folder layout (``out/stage{1,2}/``): ``best.safetensors`` (best on validation, never on
test), ``last.safetensors``, ``state.pt`` (written after every epoch: weights, optimizer,
epoch, best loss and random states for --resume; plain tensors, read with
``weights_only=True``), ``log.jsonl`` (one line per epoch). A stage folder that holds an
earlier run is continued with ``--resume`` or started again with ``--overwrite``, never
silently replaced; interrupted (Ctrl-C, SIGTERM), the finished epochs stay, resumable.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import random
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from memorytalker.config import (
    ModelConfig,
    TrainConfig,
    backbone_config_from_dict,
    check_type,
    load_json,
    model_config_from_dict,
    parse_assignments,
    to_dict,
    train_config_from_dict,
    with_dataset_timing,
)
from memorytalker.errors import MemoryTalkerError
from memorytalker.training.batch import Clip, collate
from memorytalker.utils.device import add_device_argument, resolve_device
from memorytalker.utils.files import atomic_output, check_output_path, removing_new_empty_dirs

if TYPE_CHECKING:
    from memorytalker.backbones.hubert import HubertBackbone

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------------------
# run configuration
@dataclass
class RunConfig:
    """One JSON file: {"data": {...}, "model": {...}, "stage1": {...}, "stage2": {...}, "out": ...}."""

    data_root: str
    data_kind: str
    lip_indices: str | None
    upper_face_indices: str | None
    model: dict
    stage1: TrainConfig
    stage2: TrainConfig
    head_epochs: int
    head_lr: float
    out: str
    cache_dir: str | None


_RUN_KEYS = {"": {"data", "out", "model", "phone_head", "stage1", "stage2"},
             "data": {"root", "kind", "lip_indices", "upper_face_indices", "cache_dir"},
             "phone_head": {"epochs", "lr"}}


def _check_keys(section: Any, where: str, known: set[str] | None = None) -> dict:
    """``section`` as a dict; MemoryTalkerError for a non-object or an unknown key (a typo;
    ``known`` None: any key)."""
    if not isinstance(section, dict):
        raise MemoryTalkerError(f"{where}: expected a JSON object, got {type(section).__name__}")
    unknown = sorted(set(section) - known) if known is not None else []
    if unknown and known is not None:
        raise MemoryTalkerError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")
    return section


def load_run_config(path: str | Path | None, overrides: dict | None = None) -> RunConfig:
    """The run configuration from a JSON file plus dotted ``overrides`` ({"stage1.epochs": 3}).

    Everything is validated here, before any data is read: unknown keys (a typo), values of
    the wrong type and numbers out of range are a MemoryTalkerError naming the file and the
    key, for the model section too (checked as a ModelConfig; its vertex count comes from the
    data later).
    """
    raw = load_json(path) if path else {}
    where = str(path) if path else "run config"
    _check_keys(raw, where, _RUN_KEYS[""])
    for k, v in (overrides or {}).items():  # dotted keys: "stage1.epochs": 3
        node = raw
        *parents, leaf = k.split(".")
        for i, p in enumerate(parents):
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise MemoryTalkerError(f"{where}: {'.'.join(parents[:i + 1])} is not a JSON object; "
                                        f"cannot set {k}")
        node[leaf] = v
    _check_keys(raw, where, _RUN_KEYS[""])
    data = _check_keys(raw.get("data", {}), f"{where}: data", _RUN_KEYS["data"])
    head = _check_keys(raw.get("phone_head", {}), f"{where}: phone_head", _RUN_KEYS["phone_head"])
    for key, tp in (("root", str), ("kind", str), ("lip_indices", str | None),
                    ("upper_face_indices", str | None), ("cache_dir", str | None)):
        if key in data:
            check_type(data[key], tp, f"{where}: data.{key}")
    kinds = ("auto", "synthetic", "vocaset", "biwi")
    if data.get("kind", "auto") not in kinds:
        raise MemoryTalkerError(f"{where}: data.kind {data['kind']!r} is not one of {', '.join(kinds)}")
    out = check_type(raw.get("out", "runs/default"), str, f"{where}: out")
    if not out.strip():
        raise MemoryTalkerError(f"{where}: out is empty; name the run's output folder")
    head_epochs = check_type(head.get("epochs", 20), int, f"{where}: phone_head.epochs")
    head_lr = check_type(head.get("lr", 3e-3), float, f"{where}: phone_head.lr")
    if head_epochs < 0 or not (math.isfinite(head_lr) and head_lr > 0):
        raise MemoryTalkerError(f"{where}: phone_head needs epochs >= 0 and lr > 0 "
                                f"(got {head_epochs}, {head_lr})")
    model = _check_keys(raw.get("model", {}), f"{where}: model")
    model_config_from_dict({"n_vertices": 1, **model}, f"{where}: model")  # V comes from the data
    stages = {n: train_config_from_dict({"stage": n, **_check_keys(raw.get(f"stage{n}", {}),
                                                                   f"{where}: stage{n}")},
                                        f"{where}: stage{n}") for n in (1, 2)}
    return RunConfig(
        data_root=data.get("root", "data/synth"), data_kind=data.get("kind", "auto"),
        lip_indices=data.get("lip_indices"), upper_face_indices=data.get("upper_face_indices"),
        model=model, stage1=stages[1], stage2=stages[2], head_epochs=head_epochs,
        head_lr=float(head_lr), out=out, cache_dir=data.get("cache_dir"))


# ----------------------------------------------------------------------------------------
# distributed helpers
@dataclass
class Dist:
    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0

    def barrier(self) -> None:
        if self.world > 1:
            import torch.distributed as dist

            dist.barrier()

    def mean(self, value: float) -> float:
        if self.world == 1:
            return value
        import torch
        import torch.distributed as dist

        t = torch.tensor([value], dtype=torch.float64)
        dist.all_reduce(t)
        return float(t.item()) / self.world


def init_distributed(device: str | None = None) -> Dist:
    """Join the ``torchrun`` process group (NCCL when training on GPUs, gloo on CPU)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Dist()
    import torch.distributed as dist

    backend = "nccl" if resolve_device(device).type == "cuda" else "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend)
    return Dist(dist.get_rank(), dist.get_world_size())


def device_for(dist_info: Dist, device: str | None = None):
    """This rank's device: ``cuda:LOCAL_RANK`` for ``--device cuda`` (or none given and a GPU
    present), else the CPU."""
    import torch

    dev = resolve_device(device)
    if dev.type == "cuda":
        dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(dev)
    return dev


def seed_everything(seed: int) -> None:
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


# ----------------------------------------------------------------------------------------
# data in memory
def load_clips(dataset, backbone, cache_dir: Path, cfg: ModelConfig, progress: bool) -> list[Clip]:
    """Every sequence with its cached features; the motion as basis coefficients when the
    dataset has a motion basis (the synthetic corpus: (T, 52) instead of (T, V, 3) per clip)."""
    import torch

    from memorytalker.training.features import load_or_compute

    feats = load_or_compute(dataset, backbone, cache_dir, cfg, progress)
    basis = getattr(dataset, "motion_basis", None) is not None
    clips = []
    for i in range(len(dataset)):
        info = dataset.info(i)
        hidden, mel = feats[info.id]
        if basis:
            coeffs = torch.from_numpy(dataset.motion_coefficients(i))
            phone_labels, style = dataset.phone_labels(i), dataset.style_of(i)
            offsets = None
        else:
            seq = dataset[i]
            offsets = torch.from_numpy(np.ascontiguousarray(seq.vertices - seq.template[None], dtype=np.float32))
            coeffs, phone_labels, style = None, seq.phone_labels, seq.style
        phones = None if phone_labels is None else torch.from_numpy(np.array(phone_labels))
        clips.append(Clip(info.id, info.subject, hidden, mel, offsets, coeffs, phones, style))
    return clips


def batches(n: int, batch_size: int, rng: random.Random, dist_info: Dist, shuffle: bool = True,
            lengths: list[int] | None = None) -> list[list[int]]:
    """Index batches for one epoch; with ``lengths`` clips of similar length are grouped
    (less padding), and the batch order is shuffled."""
    order = list(range(n))
    if shuffle:
        rng.shuffle(order)
    if lengths is not None:  # bucket: sort shuffled windows of 8 batches by length
        span = batch_size * 8
        order = [i for w in range(0, n, span) for i in sorted(order[w:w + span], key=lambda j: lengths[j])]
    chunks = [order[i:i + batch_size] for i in range(0, n, batch_size)]
    if shuffle:
        rng.shuffle(chunks)
    # every rank gets the same number of steps (DDP needs matching collectives)
    steps = len(chunks) // dist_info.world if dist_info.world > 1 else len(chunks)
    return chunks[dist_info.rank::dist_info.world][:steps] if dist_info.world > 1 else chunks


# ----------------------------------------------------------------------------------------
# evaluation used for model selection
def validate(model, clips: list[Clip], stage: int, k: int, device, space) -> dict[str, float]:
    """Validation figures: vertex MSE (m^2) and LVE (m^2) of the stage's inference path."""
    import torch

    model.eval()
    sq, lve, frames = 0.0, 0.0, 0
    with torch.no_grad():
        for c in clips:
            b = collate([c], k, device)
            content = model.content(b.hidden)
            w = None
            if stage == 2:
                w = model.style_weights(model.style(b.mel, b.mel_lengths, content))
            y = model.decode(content, w, head=False).features
            per_frame, lips = space.errors(model.decoder.head, y, b)
            sq += float(per_frame.sum())
            lve += float(lips.max(1).values.sum())
            frames += int(per_frame.shape[0])
    model.train()
    return {"val_mse": sq / max(frames, 1) / space.n_coords, "val_lve": lve / max(frames, 1)}


def gradient_shares(terms: dict, params: list) -> dict[str, float]:
    """Each weighted loss term's share of the gradient: ``||grad term|| / sum_k ||grad term_k||``
    over the trainable parameters (the graph is kept for the step's own backward)."""
    import torch

    norms = {}
    for name, value in terms.items():
        if not value.requires_grad:
            continue
        grads = torch.autograd.grad(value, params, retain_graph=True, allow_unused=True)
        square = cast(torch.Tensor, sum((g.double() ** 2).sum() for g in grads if g is not None))
        norms[name] = float(torch.sqrt(square))
    total = sum(norms.values()) or 1.0
    return {name: round(v / total, 6) for name, v in norms.items()}


def phone_accuracy(model, clips: list[Clip], k: int, device) -> float:
    """Frame accuracy of the content head's argmax against the phone labels."""
    import torch

    correct = total = 0
    with torch.no_grad():
        for c in clips:
            if c.phones is None:
                continue
            logits = model.content_head(c.hidden.to(device)[None])
            if k > 1:
                logits = logits.reshape(1, -1, k, logits.shape[-1]).mean(2)
            pred = logits.argmax(-1)[0, : c.phones.shape[0]].cpu()
            correct += int((pred == c.phones[: pred.shape[0]]).sum())
            total += int(pred.shape[0])
    return correct / max(total, 1)


def label_slots(model, clips: list[Clip], k: int, device, top: int = 2) -> list[str] | None:
    """Name each slot by the phones that activate it most on data (motion-trained heads).

    For every slot, the mean key address over the frames of each phone; the ``top`` phones
    with the highest mean name the slot ("AA/AE"). None when the clips carry no phones.
    """
    import torch

    from memorytalker.phonetics.phones import PHONES

    n = model.cfg.n_slots
    sums = torch.zeros(len(PHONES), n)
    counts = torch.zeros(len(PHONES))
    with torch.no_grad():
        for c in clips:
            if c.phones is None:
                return None
            key = model.mesh_rate(model.content(c.hidden.to(device)[None])).key_address[0].cpu()
            t = min(key.shape[0], c.phones.shape[0])
            sums.index_add_(0, c.phones[:t], key[:t])
            counts += torch.bincount(c.phones[:t], minlength=len(PHONES)).float()
    mean = sums / counts.clamp(min=1)[:, None]
    labels = []
    for slot in range(n):
        best = torch.argsort(mean[:, slot], descending=True)[:top].tolist()
        labels.append("/".join(PHONES[i] for i in best if counts[i] > 0) or f"slot {slot}")
    return labels


# ----------------------------------------------------------------------------------------
def _open_split(run: RunConfig, split: str):
    from memorytalker.data.datasets import open_dataset

    return open_dataset(run.data_root, split, run.data_kind, lip_indices=run.lip_indices,
                        upper_face_indices=run.upper_face_indices)


def _make_optimizer(params, tc: TrainConfig):
    import torch

    return torch.optim.Adam([p for p in params if p.requires_grad], lr=tc.lr)


def _state_path(out: Path) -> Path:
    return out / "state.pt"


#: What a stage's folder holds once an epoch has finished (an earlier run: --resume or --overwrite).
RUN_FILES = ("best.safetensors", "last.safetensors", "state.pt", "log.jsonl")


def _save_state(out: Path, optimizer, epoch: int, best: float, model, batch_rng: random.Random) -> None:
    """``state.pt`` after ``epoch``: what ``--resume`` continues from exactly (the weights, the
    optimizer, the best validation loss, and the random states: Python's, numpy's, torch's
    and the batch order's). Plain tensors and tuples: read with ``weights_only=True``."""
    import torch

    name, keys, pos, has_gauss, gauss = np.random.get_state()
    rng = {"python": random.getstate(), "batches": batch_rng.getstate(), "torch": torch.get_rng_state(),
           "numpy": (str(name), torch.from_numpy(np.asarray(keys, dtype=np.int64)), int(pos),
                     int(has_gauss), float(gauss))}
    with atomic_output(_state_path(out)) as tmp:
        torch.save({"optimizer": optimizer.state_dict(), "epoch": epoch, "best": best, "rng": rng,
                    "model": {k: v.detach().cpu() for k, v in model.state_dict().items()}}, tmp)


def _restore_rng(state: dict, batch_rng: random.Random) -> None:
    """The random states of a ``state.pt`` (one written before they were kept: left as they are)."""
    import torch

    rng = state.get("rng")
    if not isinstance(rng, dict):
        log.warning("the training state has no random states (an older state.pt): the resumed "
                    "run's batch order and dropout differ from an uninterrupted one")
        return
    random.setstate(rng["python"])
    batch_rng.setstate(rng["batches"])
    torch.set_rng_state(rng["torch"])
    name, keys, pos, has_gauss, gauss = rng["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, gauss))


def _trim_log(path: Path, start_epoch: int) -> None:
    """Drop the lines of epochs >= ``start_epoch`` (logged, then interrupted before the state
    was saved) from ``log.jsonl``: the resumed run logs them again."""
    if not path.is_file():
        return
    lines = path.read_text().splitlines()
    keep = [ln for ln in lines if ln.strip() and json.loads(ln).get("epoch", -1) < start_epoch]
    if len(keep) != len(lines):
        with atomic_output(path) as tmp:
            tmp.write_text("".join(ln + "\n" for ln in keep))


def check_run_folder(out: Path, *, resume: bool, overwrite: bool) -> None:
    """Before any work: a stage folder holding an earlier run is continued (``resume``) or
    started again (``overwrite``), never silently replaced; MemoryTalkerError otherwise."""
    if resume and overwrite:
        raise MemoryTalkerError("--resume continues the run in the folder, --overwrite starts it "
                                "again: give one of them")
    earlier = [n for n in RUN_FILES if (out / n).exists()]
    if resume and not _state_path(out).is_file():
        raise MemoryTalkerError(f"--resume: no training state at {_state_path(out)}"
                                + (f" (the folder holds {', '.join(earlier)}: give --overwrite to start "
                                   "again)" if earlier else ": nothing to continue"))
    if earlier and not (resume or overwrite):
        raise MemoryTalkerError(f"{out} holds an earlier run ({', '.join(earlier)}): continue it "
                                "with --resume, start it again with --overwrite, or give another --out")


def _load_state(out: Path):
    import torch

    p = _state_path(out)
    if not p.exists():
        raise MemoryTalkerError(f"--resume: no training state at {p}")
    try:
        return torch.load(p, map_location="cpu", weights_only=True)   # tensors only: no code runs
    except Exception as err:  # noqa: BLE001 - a cut-off or foreign file
        raise MemoryTalkerError(f"--resume: {p} is not a readable training state "
                                f"({type(err).__name__}); start without --resume") from None


def train_stage(run: RunConfig, stage: int, *, init: str | Path | None = None, resume: bool = False,
                progress: bool = True, device: str | None = None, overwrite: bool = False) -> Path:
    """Train one stage; returns the path of the checkpoint it hands on (``stageN.select``:
    best on validation, or the last epoch's as the release uses), on rank 0.

    ``device``: "cpu" | "cuda" | None (a GPU when there is one). ``resume``: continue from
    ``state.pt`` (written after every epoch); ``overwrite``: remove an earlier run's files
    (:data:`RUN_FILES`) once the data and the model are ready, before the first epoch.
    """
    import torch

    from memorytalker.backbones import load_backbone
    from memorytalker.model import MemoryTalker
    from memorytalker.model.checkpoint import build_model, load_checkpoint, save_checkpoint
    from memorytalker.phonetics.phones import PHONES
    from memorytalker.training.report import EpochReport
    from memorytalker.utils.progress import terminal_progress

    dist_info = init_distributed(device)
    tc = run.stage1 if stage == 1 else run.stage2
    torch.set_num_threads(max(1, tc.num_threads))
    # vertex losses in metres make tiny gradients and Adam moments: denormal floats are
    # ~100x slower on CPUs, so flush them to zero (a negligible change at float32 precision)
    torch.set_flush_denormal(True)
    seed_everything(tc.seed + dist_info.rank)
    device = device_for(dist_info, device)
    out = Path(run.out) / f"stage{stage}"
    if dist_info.main:
        out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    train_ds, val_ds = _open_split(run, "train"), _open_split(run, "val")
    if tc.max_train_utterances:
        keep = set(range(min(tc.max_train_utterances, len(train_ds))))
        train_ds = _Subset(train_ds, sorted(keep))

    # -- model ---------------------------------------------------------------------------
    if stage == 1:
        mcfg = with_dataset_timing(run.model, train_ds.kind)
        bb_cfg = backbone_config_from_dict(mcfg.pop("backbone", {}), "model.backbone")
        release = mcfg.get("variant", "compact") == "release"
        if bb_cfg.finetune and not release:
            raise MemoryTalkerError(
                "model.backbone.finetune needs the HuBERT inside the model (model.variant = 'release'); "
                "the compact variant reads the backbone's cached features")
        backbone = load_backbone(bb_cfg)
        if release:  # the HuBERT becomes part of the model; its config goes into the checkpoint
            from memorytalker.model.speech import clean_hubert_config

            if bb_cfg.name != "hubert":
                raise MemoryTalkerError("model.variant 'release' needs backbone.name = 'hubert'")
            hubert = cast("HubertBackbone", backbone)      # name "hubert": load_backbone made one
            bb_cfg.hubert = clean_hubert_config(hubert.encoder.config.to_dict())
        first = train_ds[0]
        head = mcfg.get("head", "phone")
        if head == "phone":
            if first.phone_labels is None:
                raise MemoryTalkerError(
                    f"{run.data_root}: head='phone' needs phone labels (the synthetic corpus has them); "
                    "use model.head='motion' for VOCASET/BIWI")
            mcfg.setdefault("n_slots", len(PHONES))
            mcfg.setdefault("slot_labels", list(PHONES))
        cfg = model_config_from_dict({**mcfg, "n_vertices": first.vertices.shape[1],
                                      "backbone": to_dict(bb_cfg)}, "model")
        model = MemoryTalker(cfg)
        if release:
            _load_pretrained_hubert(model, backbone)
            backbone = _model_frontend(model)
            model.set_identity_style()  # the release's stage 1 has no style: w_s = 1 exactly
        else:
            _init_style_near_identity(model)  # a stage-1 checkpoint then decodes with w_s ~= 1
        template, triangles = _asset_for(train_ds, first)
    else:
        if init is None:
            init = Path(run.out) / "stage1" / f"{run.stage1.select}.safetensors"
        ckpt = load_checkpoint(init)
        if ckpt.config.n_vertices != train_ds.n_vertices:   # before the (slow) features
            raise MemoryTalkerError(
                f"{init}: the checkpoint animates {ckpt.config.n_vertices} vertices, but the "
                f"{train_ds.kind} dataset at {run.data_root} has {train_ds.n_vertices}: stage 2 "
                "starts from a stage-1 checkpoint of the same mesh")
        model = build_model(ckpt).train()
        cfg = ckpt.config
        backbone = _model_frontend(model) if model.hubert is not None else load_backbone(cfg.backbone)
        template, triangles = ckpt.template, ckpt.triangles
    k = cfg.frames_per_content
    from memorytalker.training.features import default_cache_dir

    cache = Path(run.cache_dir) if run.cache_dir else default_cache_dir(run.data_root)
    if dist_info.main:
        train_clips = load_clips(train_ds, backbone, cache, cfg, progress)
        val_clips = load_clips(val_ds, backbone, cache, cfg, progress)
    dist_info.barrier()
    if not dist_info.main:
        train_clips = load_clips(train_ds, backbone, cache, cfg, False)
        val_clips = load_clips(val_ds, backbone, cache, cfg, False)
    model.to(device)  # after the features: the release variant's come from the model's own CNN
    space = _motion_space(train_ds, cfg, tc, device)

    from memorytalker.training.objectives import PhoneHeadObjective, Stage1Objective, Stage2Objective

    info: dict[str, Any] = {"stage": stage, "data": str(run.data_root), "seed": tc.seed,
                            "train_config": to_dict(tc), "backbone": backbone.describe(),
                            "world_size": dist_info.world}

    # -- step 0: phone head (stage 1, head="phone") ----------------------------------------
    if stage == 1 and cfg.head == "phone" and not resume:
        t0 = time.perf_counter()
        for p in model.parameters():
            p.requires_grad_(False)
        model.content_head.requires_grad_(True)
        obj = _wrap(PhoneHeadObjective(model), dist_info)
        opt = torch.optim.Adam(model.content_head.parameters(), lr=run.head_lr)
        rng = random.Random(tc.seed)
        with terminal_progress(progress and dist_info.main, unit="epoch") as bar:
            bar.start(run.head_epochs, "phone head")
            for _epoch in range(run.head_epochs):
                for idx in batches(len(train_clips), max(tc.batch_size, 16), rng, dist_info):
                    loss, parts = obj(collate([train_clips[i] for i in idx], k, device))
                    opt.zero_grad()
                    loss.backward()
                    opt.step()
                bar.advance()
                bar.note(f"ce={parts['phone_ce']:.3f}, acc={parts['phone_acc']:.3f}")
        info["phone_head"] = {"epochs": run.head_epochs, "seconds": time.perf_counter() - t0,
                              "train_frame_accuracy": phone_accuracy(model, train_clips, k, device),
                              "val_frame_accuracy": phone_accuracy(model, val_clips, k, device)}
        log.info("phone head: %s", info["phone_head"])

    # -- trainable parameters --------------------------------------------------------------
    for p in model.parameters():
        p.requires_grad_(False)
    if stage == 1:
        trainable = [model.text_proj, model.memory, model.motion_encoder, model.fuse, model.decoder]
        if model.memory_skip is not None:
            trainable.append(model.memory_skip)
        if cfg.head == "motion":
            trainable.append(model.content_head)
        if model.hubert is not None and cfg.backbone.finetune:
            trainable.append(model.hubert)  # the transformer; the CNN is frozen below
        objective: Stage1Objective | Stage2Objective = Stage1Objective(model, tc, space)
    else:
        trainable = [model.style_encoder, model.scale_head, model.style_projection]
        if not resume:
            if cfg.variant == "release":
                model.reset_style()  # the release trains its style encoder from scratch
            else:
                _init_style_near_identity(model)
        objective = Stage2Objective(model, tc, space)
    for mod in trainable:
        mod.requires_grad_(True)
    if model.hubert is not None:
        model.hubert.feature_extractor.requires_grad_(False)
    objective = _wrap(objective, dist_info)
    optimizer = _make_optimizer(model.parameters(), tc)
    if tc.lr_schedule == "constant":  # the release: Adam at one learning rate throughout
        lr_at = lambda e: tc.lr  # noqa: E731
    else:  # cosine decay to 5% of the learning rate over the stage's epochs (set per epoch)
        lr_at = lambda e: tc.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * e / max(tc.epochs, 1))))  # noqa: E731
    start_epoch, best = 0, math.inf
    state = None
    if resume:
        state = _load_state(out)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        start_epoch, best = int(state["epoch"]) + 1, float(state["best"])
        log.info("resuming stage %d at epoch %d (best %.3g)", stage, start_epoch, best)
    elif overwrite and dist_info.main:
        for name in RUN_FILES:
            if (out / name).exists():
                log.info("--overwrite: removing the earlier run's %s", out / name)
                (out / name).unlink()

    from memorytalker.data.samplers import TripletSampler

    sampler = TripletSampler(_ClipIndex(train_clips), seed=tc.seed, rank=dist_info.rank,
                             world_size=dist_info.world) if stage == 2 else None
    rng = random.Random(tc.seed + 1000 * start_epoch)
    log_path = out / "log.jsonl"
    if state is not None:
        _restore_rng(state, rng)
        if dist_info.main:
            _trim_log(log_path, start_epoch)
    lengths = [c.n_frames for c in train_clips]
    bar = terminal_progress(progress and dist_info.main, unit="epoch")
    bar.start(tc.epochs - start_epoch, f"stage {stage}")
    report = EpochReport(stage, tc.epochs, first_epoch=start_epoch, progress=bar)
    for epoch in range(start_epoch, tc.epochs):
        t_epoch = time.perf_counter()
        for group in optimizer.param_groups:
            group["lr"] = lr_at(epoch)
        sums: dict[str, float] = {}
        steps = 0
        if stage == 1:
            plan = [[train_clips[i] for i in idx] for idx in batches(len(train_clips), tc.batch_size, rng, dist_info,
                                                                      lengths=lengths)]
        else:
            assert sampler is not None   # made for stage 2
            triplets = list(sampler.epoch(epoch))
            per = max(1, tc.batch_size // 3)
            n_steps = len(triplets) // per
            plan = []
            for s in range(n_steps):
                chunk = triplets[s * per:(s + 1) * per]
                plan.append([train_clips[t[j]] for j in range(3) for t in chunk])
        for group in plan:
            batch = collate(group, k, device)
            loss, parts = objective(batch) if stage == 1 else objective(batch, len(group) // 3)
            if steps == 0 and dist_info.main:  # once per epoch: each term's share of the gradient
                terms = getattr(objective, "module", objective).last_terms
                shares = gradient_shares(terms, [p for p in model.parameters() if p.requires_grad])
            optimizer.zero_grad()
            loss.backward()
            if tc.grad_clip:
                torch.nn.utils.clip_grad_norm_([p for p in model.parameters() if p.requires_grad], tc.grad_clip)
            optimizer.step()
            for kk, vv in parts.items():
                sums[kk] = sums.get(kk, 0.0) + float(vv)
            steps += 1
        record: dict[str, Any] = {"epoch": epoch, **{kk: dist_info.mean(vv / max(steps, 1)) for kk, vv in sums.items()},
                  "seconds": time.perf_counter() - t_epoch}
        if dist_info.main and steps:
            record["grad_share"] = shares
        if dist_info.main:
            record.update(validate(model, val_clips, stage, k, device, space))
            improved = record["val_mse"] < best
            if improved:
                best = record["val_mse"]
            info_now = {**info, "epoch": epoch, "best_val_mse": best, "val": record,
                        "train_seconds": time.perf_counter() - t_start}
            if improved and stage == 1 and cfg.head == "motion":
                labels = label_slots(model, val_clips, k, device)
                if labels:
                    cfg.slot_labels = labels
            if improved:
                save_checkpoint(out / "best.safetensors", model, template, triangles, info_now)
            if (epoch + 1) % tc.checkpoint_every == 0 or epoch + 1 == tc.epochs:
                save_checkpoint(out / "last.safetensors", model, template, triangles, info_now)
            with open(log_path, "a") as f:
                f.write(json.dumps(record) + "\n")
            _save_state(out, optimizer, epoch, best, model, rng)   # every epoch: resumable
            report.epoch(epoch, record, improved=improved)
            log.debug("stage %d epoch %d: %s", stage, epoch, record)
        dist_info.barrier()
        bar.advance()
    bar.close()
    chosen = out / f"{tc.select}.safetensors"
    if dist_info.main:
        log.info("stage %d done in %.1f s; best val_mse %.3g; hands on %s", stage,
                 time.perf_counter() - t_start, best, chosen)
    return chosen


def _motion_space(dataset, cfg: ModelConfig, tc: TrainConfig, device):
    """The vertex terms' space: the synthetic corpus's blendshape basis (exact, no (B, T, V, 3)
    tensors) and its face's lip-gap pairs, or dense for VOCASET/BIWI."""
    from memorytalker.training.motion_space import MotionSpace

    gap_pairs = dataset.lip_gap_pairs
    for key in ("weight_closure", "weight_gap"):
        if getattr(tc, key) and gap_pairs is None:
            raise MemoryTalkerError(f"stage{tc.stage}.{key} needs the lip-gap vertex pairs of the "
                                    f"bundled face (the synthetic corpus), not a {dataset.kind} dataset")
    return MotionSpace(cfg.n_vertices, dataset.require_lip_indices(), basis=dataset.motion_basis,
                       gap_pairs=gap_pairs, unit=tc.loss_unit, device=device,
                       sealed_weight=tc.gap_sealed_weight)


class _Subset:
    """The first utterances of a dataset (for quick runs); same interface as the dataset."""

    def __init__(self, ds, indices):
        self.ds, self.indices, self.split = ds, list(indices), ds.split

    def __len__(self):
        return len(self.indices)

    def __getitem__(self, i):
        return self.ds[self.indices[i]]

    def info(self, i):
        return self.ds.info(self.indices[i])

    def motion_coefficients(self, i):
        return self.ds.motion_coefficients(self.indices[i])

    def phone_labels(self, i):
        return self.ds.phone_labels(self.indices[i])

    def style_of(self, i):
        return self.ds.style_of(self.indices[i])

    def __getattr__(self, name):
        return getattr(self.ds, name)


class _ClipIndex:
    """Adapter giving TripletSampler the speaker of each in-memory clip."""

    def __init__(self, clips: list[Clip]):
        self.clips = clips

    def __len__(self):
        return len(self.clips)

    def subject_of(self, i: int) -> str:
        return self.clips[i].subject

    def indices_by_subject(self) -> dict[str, list[int]]:
        out: dict[str, list[int]] = {}
        for i, c in enumerate(self.clips):
            out.setdefault(c.subject, []).append(i)
        return out


def _wrap(module, dist_info: Dist):
    if dist_info.world <= 1:
        return module
    from torch.nn.parallel import DistributedDataParallel

    return DistributedDataParallel(module, find_unused_parameters=True)


def _init_style_near_identity(model) -> None:
    """Start stage 2 at w_s ~= 1 (the stage-1 memory), so it learns deviations from there."""
    import torch

    n = model.cfg.n_slots
    with torch.no_grad():
        model.style_encoder.to_slots.weight.mul_(0.1)
        model.style_encoder.to_slots.bias.fill_(2.0)
        s2 = float(torch.sigmoid(torch.tensor(2.0)))  # w = sigmoid(2) * scale: scale ~ 1 / sigmoid(2)
        if model.cfg.scale_gain == "log":  # scale = exp(~scale_head(f_s)), f_s ~ 2 per slot
            model.scale_head.weight.fill_(math.log(1.0 / s2) / (n * 2.0))
        else:
            model.scale_head.weight.fill_(1.0 / (n * 2.0 * s2))


def _load_pretrained_hubert(model, backbone) -> None:
    """Copy the pretrained HuBERT (a loaded HubertBackbone) into a release-variant model; its
    CTC head too when it has one of the model's slot count (``hubert-base-ls960`` has none:
    the head then starts random, as in the release)."""
    import torch

    model.hubert.load_state_dict(backbone.encoder.state_dict())
    head = getattr(backbone.module, "lm_head", None)
    if head is not None and tuple(head.weight.shape) == tuple(model.content_head.weight.shape):
        with torch.no_grad():
            model.content_head.load_state_dict(head.state_dict())


def _model_frontend(model):
    from memorytalker.model.speech import HubertFrontEnd

    return HubertFrontEnd(model.hubert)


def _asset_for(dataset, first):
    """Template + triangles to store in the checkpoint (the face asset's for the synthetic corpus)."""
    tri = getattr(dataset, "triangles", None)
    if tri is None and dataset.kind == "synthetic":
        from memorytalker.media.face import load_face_asset

        tri = load_face_asset().triangles
    template = getattr(dataset, "default_template", None)
    if template is None:
        from memorytalker.media.face import load_face_asset

        if dataset.kind == "synthetic":
            template = load_face_asset().neutral
        else:
            template = first.template
    return np.asarray(template, dtype=np.float32), tri


# ----------------------------------------------------------------------------------------
def add_train_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--stage", type=int, choices=(1, 2), required=True)
    p.add_argument("--config", type=Path, help="run config JSON (see configs/default.json)")
    p.add_argument("--resume", action="store_true", help="continue from out/stageN/state.pt")
    p.add_argument("--overwrite", action="store_true",
                   help="start again in a stage folder that holds an earlier run (its checkpoints, "
                        "state and log are removed when training begins)")
    p.add_argument("--init", type=Path, help="stage 2: the stage-1 checkpoint (default out/stage1/<stage1.select>)")
    p.add_argument("--data", help="override data.root")
    p.add_argument("--out", help="override the output folder")
    p.add_argument("--epochs", type=int, help="override stageN.epochs")
    p.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                   help='override any config key, e.g. --set model.no_memory=true')
    p.add_argument("--no-progress", action="store_true")
    add_device_argument(p)


def _json_or_text(text: str) -> Any:
    """A ``--set`` value: JSON when it parses (``3``, ``true``, ``"x"``), else the text itself."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def run_train(args) -> int:
    options: dict[str, tuple[str, Any]] = {}     # config key: (the option that sets it, value)
    if args.data:
        options["data.root"] = (f"--data {args.data}", args.data)
    if args.out:
        options["out"] = (f"--out {args.out}", args.out)
    if args.epochs is not None:
        options[f"stage{args.stage}.epochs"] = (f"--epochs {args.epochs}", args.epochs)
    overrides = {k: v for k, (_, v) in options.items()}
    overrides.update(parse_assignments(args.set, "--set", "KEY=JSON, e.g. --set model.no_memory=true",
                                       key=str.strip, value=_json_or_text,
                                       given={k: opt for k, (opt, _) in options.items()}))
    run = load_run_config(args.config, overrides)
    resolve_device(args.device)  # a clear error before any data is read
    out = check_output_path(Path(run.out) / f"stage{args.stage}", is_dir=True, create=True)
    check_run_folder(out, resume=args.resume, overwrite=args.overwrite)
    with removing_new_empty_dirs(out):   # a failed run leaves no empty stageN/
        try:
            best = train_stage(run, args.stage, init=args.init, resume=args.resume,
                               progress=not args.no_progress, device=args.device,
                               overwrite=args.overwrite)
        except KeyboardInterrupt:
            kept = [n for n in RUN_FILES if (out / n).exists()]
            if kept and init_distributed(args.device).main:
                log.warning("%s keeps the finished epochs (%s): continue with --resume", out,
                            ", ".join(kept))
            raise
    if init_distributed(args.device).main and not Path(best).is_file():
        raise MemoryTalkerError(f"stage {args.stage} ended without writing {best}: no epoch had a "
                                "finite validation loss (check the data and the learning rate)")
    if init_distributed(args.device).main:
        print(best)
    return 0
