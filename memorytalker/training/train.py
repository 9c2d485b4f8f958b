"""Two-stage training: stage 1 (memorizing) and stage 2 (animating, style encoder only).

    memorytalker train --stage 1 --config configs/default.json [--resume]
    memorytalker train --stage 2 --config configs/default.json [--init STAGE1.safetensors]

With ``head = "phone"`` stage 1 starts with step 0: the content head is trained as a
frame-level phone recogniser on the corpus's exact phone labels (cross-entropy), so slot k
stands for phone k; it is then frozen. With ``head = "motion"`` (the release's way) the head
is trained only through the motion losses.

:func:`train_stage` puts a stage together from its parts: the model, built or loaded, and
what of it trains (:mod:`~memorytalker.training.stage_model`), the clips in memory
(:func:`load_clips`), the phone head (:func:`train_phone_head`), the epoch plan
(:mod:`~memorytalker.training.plans`) and the objective
(:mod:`~memorytalker.training.objectives`), which :func:`memorytalker.training.fit.fit` runs.
:func:`run_train` is ``memorytalker train`` (its options: :mod:`memorytalker.commands.train`).

Runs unchanged under ``torchrun --nproc_per_node N`` (DistributedDataParallel; gloo on CPU,
NCCL on GPUs; :mod:`~memorytalker.training.distributed`): each rank takes a strided share of
every epoch's batches, rank 0 validates, logs and writes checkpoints.

Output folder layout (``out/stage{1,2}/``, :mod:`~memorytalker.training.run_folder`):
``best.safetensors`` (best on validation, never on test), ``last.safetensors``, ``state.pt``
(written after every epoch: weights, optimizer, epoch, best loss and random states for
--resume; plain tensors, read with ``weights_only=True``), ``log.jsonl`` (one line per
epoch). A stage folder that holds an earlier run is continued with ``--resume`` or started
again with ``--overwrite``, never silently replaced; interrupted (Ctrl-C, SIGTERM), the
finished epochs stay, resumable.
"""

from __future__ import annotations

import json
import logging
import math
import random
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from memorytalker.config import ModelConfig, RunConfig, TrainConfig, load_run_config, parse_assignments, to_dict
from memorytalker.data.datasets import open_dataset
from memorytalker.errors import MemoryTalkerError
from memorytalker.phonetics.phones import PHONES
from memorytalker.training.batch import Clip, collate
from memorytalker.training.distributed import Dist, device_for, init_distributed, wrap
from memorytalker.training.features import default_cache_dir, load_or_compute
from memorytalker.training.fit import fit
from memorytalker.training.motion_space import MotionSpace
from memorytalker.training.objectives import PhoneHeadObjective, Stage1Objective, Stage2Objective
from memorytalker.training.plans import EpochPlan, LengthBatches, TripletBatches, batches
from memorytalker.training.report import EpochReport
from memorytalker.training.run_folder import (
    RUN_FILES,
    StageFolder,
    check_run_folder,
    load_state,
    remove_run_files,
    restore_rng,
    trim_log,
)
from memorytalker.training.stage_model import (
    StageModel,
    build_stage1_model,
    load_stage2_model,
    set_trainable,
    start_style,
    trainable_modules,
)
from memorytalker.utils.device import resolve_device
from memorytalker.utils.files import check_output_path, removing_new_empty_dirs
from memorytalker.utils.progress import terminal_progress

log = logging.getLogger(__name__)

def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


# ----------------------------------------------------------------------------------------
# data in memory
def load_clips(dataset, backbone, cache_dir: Path, cfg: ModelConfig, progress: bool) -> list[Clip]:
    """Every sequence with its cached features; the motion as basis coefficients when the
    dataset has a motion basis (the synthetic corpus: (T, 52) instead of (T, V, 3) per clip)."""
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


def _open_split(run: RunConfig, split: str):
    return open_dataset(run.data_root, split, run.data_kind, lip_indices=run.lip_indices,
                        upper_face_indices=run.upper_face_indices)


def _load_splits(run: RunConfig, built: StageModel, train_ds, val_ds, dist_info: Dist,
                 progress: bool) -> tuple[list[Clip], list[Clip]]:
    """The train and val clips with their features: rank 0 computes (and caches) them first,
    the other ranks then read the cache."""
    cache = Path(run.cache_dir) if run.cache_dir else default_cache_dir(run.data_root)
    if dist_info.main:
        train_clips = load_clips(train_ds, built.backbone, cache, built.config, progress)
        val_clips = load_clips(val_ds, built.backbone, cache, built.config, progress)
    dist_info.barrier()
    if not dist_info.main:
        train_clips = load_clips(train_ds, built.backbone, cache, built.config, False)
        val_clips = load_clips(val_ds, built.backbone, cache, built.config, False)
    return train_clips, val_clips


def _motion_space(dataset, cfg: ModelConfig, tc: TrainConfig, device):
    """The vertex terms' space: the synthetic corpus's blendshape basis (exact, no (B, T, V, 3)
    tensors) and its face's lip-gap pairs, or dense for VOCASET/BIWI."""
    gap_pairs = dataset.lip_gap_pairs
    for key in ("weight_closure", "weight_gap"):
        if getattr(tc, key) and gap_pairs is None:
            raise MemoryTalkerError(f"stage{tc.stage}.{key} needs the lip-gap vertex pairs of the "
                                    f"bundled face (the synthetic corpus), not a {dataset.kind} dataset")
    return MotionSpace(cfg.n_vertices, dataset.require_lip_indices(), basis=dataset.motion_basis,
                       gap_pairs=gap_pairs, unit=tc.loss_unit, device=device,
                       sealed_weight=tc.gap_sealed_weight)


# ----------------------------------------------------------------------------------------
# evaluation used for model selection
def validate(model, clips: list[Clip], stage: int, k: int, device, space) -> dict[str, float]:
    """Validation figures: vertex MSE (m^2) and LVE (m^2) of the stage's inference path."""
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


def phone_accuracy(model, clips: list[Clip], k: int, device) -> float:
    """Frame accuracy of the content head's argmax against the phone labels."""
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
# the parts of a stage
def _start(tc: TrainConfig, device: str | None) -> tuple[Dist, torch.device]:
    """This process's rank and device, with its threads and seeds set for the stage."""
    dist_info = init_distributed(device)
    torch.set_num_threads(max(1, tc.num_threads))
    # vertex losses in metres make tiny gradients and Adam moments: denormal floats are
    # ~100x slower on CPUs, so flush them to zero (a negligible change at float32 precision)
    torch.set_flush_denormal(True)
    seed_everything(tc.seed + dist_info.rank)
    return dist_info, device_for(dist_info, device)


def train_phone_head(model, run: RunConfig, tc: TrainConfig, train_clips: list[Clip], val_clips: list[Clip],
                     device: torch.device, dist_info: Dist, progress: bool) -> dict[str, Any]:
    """Step 0 of stage 1 with ``head = "phone"``: the content head alone, ``run.head_epochs``
    of frame cross-entropy on the phone labels (Adam at ``run.head_lr``, batches of at least
    16); returns its facts for the checkpoints (epochs, seconds, frame accuracies)."""
    t0 = time.perf_counter()
    k = model.cfg.frames_per_content
    for p in model.parameters():
        p.requires_grad_(False)
    model.content_head.requires_grad_(True)
    obj = wrap(PhoneHeadObjective(model), dist_info)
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
    facts = {"epochs": run.head_epochs, "seconds": time.perf_counter() - t0,
             "train_frame_accuracy": phone_accuracy(model, train_clips, k, device),
             "val_frame_accuracy": phone_accuracy(model, val_clips, k, device)}
    log.info("phone head: %s", facts)
    return facts


def train_stage(run: RunConfig, stage: int, *, init: str | Path | None = None, resume: bool = False,
                progress: bool = True, device: str | None = None, overwrite: bool = False) -> Path:
    """Train one stage; returns the path of the checkpoint it hands on (``stageN.select``:
    best on validation, or the last epoch's as the release uses), on rank 0.

    ``device``: "cpu" | "cuda" | None (a GPU when there is one). ``resume``: continue from
    ``state.pt`` (written after every epoch); ``overwrite``: remove an earlier run's files
    (:data:`RUN_FILES`) once the data and the model are ready, before the first epoch.
    """
    tc = run.stage1 if stage == 1 else run.stage2
    dist_info, dev = _start(tc, device)
    out = Path(run.out) / f"stage{stage}"
    if dist_info.main:
        out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    train_ds, val_ds = _open_split(run, "train"), _open_split(run, "val")
    if tc.max_train_utterances:
        keep = set(range(min(tc.max_train_utterances, len(train_ds))))
        train_ds = _Subset(train_ds, sorted(keep))

    # -- the model and the data ------------------------------------------------------------
    built = build_stage1_model(run, train_ds) if stage == 1 else load_stage2_model(run, init, train_ds)
    model, cfg, k = built.model, built.config, built.config.frames_per_content
    train_clips, val_clips = _load_splits(run, built, train_ds, val_ds, dist_info, progress)
    model.to(dev)  # after the features: the release variant's come from the model's own CNN
    space = _motion_space(train_ds, cfg, tc, dev)
    info: dict[str, Any] = {"stage": stage, "data": str(run.data_root), "seed": tc.seed,
                            "train_config": to_dict(tc), "backbone": built.backbone.describe(),
                            "world_size": dist_info.world}
    if stage == 1 and cfg.head == "phone" and not resume:
        info["phone_head"] = train_phone_head(model, run, tc, train_clips, val_clips, dev, dist_info, progress)

    # -- what trains, and where it starts ----------------------------------------------------
    if stage == 2 and not resume:
        start_style(model)
    set_trainable(model, trainable_modules(model, stage))
    objective = wrap(Stage1Objective(model, tc, space) if stage == 1 else Stage2Objective(model, tc, space),
                     dist_info)
    params = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(params, lr=tc.lr)
    start_epoch, best = 0, math.inf
    state = None
    if resume:
        state = load_state(out)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        start_epoch, best = int(state["epoch"]) + 1, float(state["best"])
        log.info("resuming stage %d at epoch %d (best %.3g)", stage, start_epoch, best)
    elif overwrite and dist_info.main:
        remove_run_files(out)

    # -- the epoch plan and the loop ---------------------------------------------------------
    rng = random.Random(tc.seed + 1000 * start_epoch)
    plan: EpochPlan = (LengthBatches(train_clips, tc.batch_size, k, dev, dist_info, rng) if stage == 1 else
                       TripletBatches(train_clips, tc.batch_size, k, dev, dist_info, rng, seed=tc.seed))
    folder = StageFolder(out, model, built.template, built.triangles, info, t_start)
    if state is not None:
        restore_rng(state, rng)
        if dist_info.main:
            trim_log(folder.log_path, start_epoch)

    def name_slots() -> None:   # a motion-trained head: its slots named by the phones on data
        labels = label_slots(model, val_clips, k, dev)
        if labels:
            cfg.slot_labels = labels

    bar = terminal_progress(progress and dist_info.main, unit="epoch")
    bar.start(tc.epochs - start_epoch, f"stage {stage}")
    report = EpochReport(stage, tc.epochs, first_epoch=start_epoch, progress=bar)
    best = fit(objective, plan, optimizer, tc=tc, params=params, first_epoch=start_epoch, best=best,
               validate=lambda: validate(model, val_clips, stage, k, dev, space), folder=folder,
               dist_info=dist_info, report=report, progress=bar,
               on_improved=name_slots if stage == 1 and cfg.head == "motion" else None)
    bar.close()
    chosen = out / f"{tc.select}.safetensors"
    if dist_info.main:
        log.info("stage %d done in %.1f s; best val_mse %.3g; hands on %s", stage,
                 time.perf_counter() - t_start, best, chosen)
    return chosen


# ----------------------------------------------------------------------------------------
def _json_or_text(text: str) -> Any:
    """A ``--set`` value: JSON when it parses (``3``, ``true``, ``"x"``), else the text itself."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def run_train(args) -> int:
    """``memorytalker train`` (the options of :func:`memorytalker.commands.train.add_arguments`):
    the run config with the command line's overrides, checked before any data is read, then
    :func:`train_stage`; prints the checkpoint the stage hands on."""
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
