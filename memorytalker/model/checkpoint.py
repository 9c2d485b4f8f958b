"""Checkpoints: one safetensors file (weights + template) with the JSON config in its header.

Layout of ``NAME.safetensors``:
  tensors   ``model.*`` (the MemoryTalker state dict), ``asset.template`` (V, 3) float32,
            optionally ``asset.triangles`` (F, 3) int32
  metadata  ``format`` = "memorytalker-checkpoint", ``format_version``, ``model_config``
            (JSON), ``info`` (JSON: stage, training figures, slot labels provenance...)

Nothing executes code on load: safetensors holds only tensors and strings.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from safetensors import safe_open

from memorytalker.config import ModelConfig, model_config_from_dict, to_dict
from memorytalker.errors import CheckpointError, MemoryTalkerError
from memorytalker.utils.files import atomic_output, check_input_file, sha256_file

if TYPE_CHECKING:  # pragma: no cover
    from memorytalker.model.memorytalker import MemoryTalker

# torch, safetensors.torch and the MemoryTalker module are imported in the functions that use
# them: this module's reader and constants sit on torch-free paths (the engine's data types in
# memorytalker.model.inference, hence the CLI parser; the GUI's file dialogs).

CHECKPOINT_SUFFIX = ".safetensors"

log = logging.getLogger(__name__)

FORMAT = "memorytalker-checkpoint"
FORMAT_VERSION = 1


@dataclass
class Checkpoint:
    """A loaded checkpoint (weights not yet put into a module)."""

    config: ModelConfig
    state_dict: dict[str, Any]          # name -> torch.Tensor
    template: np.ndarray                # (V, 3) float32
    triangles: np.ndarray | None        # (F, 3) int32
    info: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None
    sha256: str | None = None


def save_checkpoint(path: str | Path, model: MemoryTalker, template: np.ndarray,
                    triangles: np.ndarray | None = None, info: dict[str, Any] | None = None) -> Path:
    """Write ``model`` (a MemoryTalker) with its config and template; atomic replace."""
    import torch
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {f"model.{k}": v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    tensors["asset.template"] = torch.tensor(np.asarray(template, dtype=np.float32))
    if triangles is not None:
        tensors["asset.triangles"] = torch.tensor(np.asarray(triangles, dtype=np.int32))
    meta = {
        "format": FORMAT,
        "format_version": str(FORMAT_VERSION),
        "model_config": json.dumps(to_dict(model.cfg)),
        "info": json.dumps(info or {}),
    }
    with atomic_output(path) as tmp:
        save_file(tensors, str(tmp), metadata=meta)
    return path


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Read a checkpoint; raise CheckpointError naming what is wrong."""
    path = check_input_file(path, CheckpointError, "checkpoint")   # a FIFO would block for ever
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint file")
    if path.is_dir():
        raise CheckpointError(f"{path}: is a folder; give the checkpoint's .safetensors file")
    if not os.access(path, os.R_OK):
        raise CheckpointError(f"{path}: cannot read the checkpoint (permission denied)")
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as err:
        raise CheckpointError(f"{path}: not a safetensors checkpoint ({err})") from err
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a MemoryTalker checkpoint (format={meta.get('format')!r})")
    version = meta.get("format_version")
    if version != str(FORMAT_VERSION):
        raise CheckpointError(
            f"{path}: checkpoint format version {version} is not supported (this build reads {FORMAT_VERSION})")
    try:
        cfg = model_config_from_dict(json.loads(meta["model_config"]), where="model_config")
    except KeyError:
        raise CheckpointError(f"{path}: the checkpoint has no model_config metadata") from None
    except (json.JSONDecodeError, MemoryTalkerError) as err:
        raise CheckpointError(f"{path}: broken model config ({err})") from err
    try:
        info = json.loads(meta.get("info", "{}"))
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{path}: broken info metadata ({err})") from err
    if not isinstance(info, dict):
        raise CheckpointError(f"{path}: broken info metadata (a JSON {type(info).__name__}, "
                              "expected an object)")
    if "asset.template" not in tensors:
        raise CheckpointError(f"{path}: the checkpoint has no neutral template (asset.template)")
    template = tensors.pop("asset.template").numpy().astype(np.float32)
    tri = tensors.pop("asset.triangles", None)
    if template.shape != (cfg.n_vertices, 3):
        raise CheckpointError(
            f"{path}: template has shape {template.shape} but the model expects ({cfg.n_vertices}, 3)")
    if not np.all(np.isfinite(template)):
        raise CheckpointError(f"{path}: the neutral template (asset.template) has "
                              f"{int(np.count_nonzero(~np.isfinite(template)))} NaN/inf coordinates")
    if tri is not None:
        tri = tri.numpy()
        if tri.ndim != 2 or tri.shape[1] != 3 or (tri.size and (tri.min() < 0 or tri.max() >= cfg.n_vertices)):
            raise CheckpointError(f"{path}: asset.triangles {tuple(tri.shape)} are not (F, 3) "
                                  f"indices into {cfg.n_vertices} vertices")
    state = {k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}
    return Checkpoint(cfg, state, template, None if tri is None else tri.astype(np.int32),
                      info, path, sha256_file(path))


def checked_weights(state: dict[str, Any], expected: dict[str, Any], path: Any,
                    names: dict[str, str] | None = None) -> dict[str, Any]:
    """``state`` (name -> tensor) in the dtypes of ``expected`` (the model's own state dict,
    meta tensors will do): float16, bfloat16 and float64 weights are converted to the model's
    float32 (one log line names how many); integer or boolean tensors where the model has
    floating-point weights, and NaN/inf weights, are a CheckpointError naming them (``names``:
    how to call each key in messages, e.g. the release's names). Keys ``expected`` lacks are
    passed on as they are."""
    import torch

    names = names or {}
    out, wrong, broken = {}, [], []
    converted: dict[str, list[str]] = {}   # dtype -> the keys converted from it
    for k, v in state.items():
        want = getattr(expected.get(k), "dtype", None)
        shown = names.get(k, k)
        if want is not None and want.is_floating_point and v.dtype != want:
            if not (v.is_floating_point() or v.is_complex()) or v.is_complex():
                wrong.append(f"{shown} ({str(v.dtype).replace('torch.', '')})")
                continue
            converted.setdefault(str(v.dtype).replace("torch.", ""), []).append(shown)
            v = v.to(want)
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            broken.append(f"{shown} ({int((~v.isfinite()).sum())} of {v.numel()})")
        out[k] = v
    if wrong:
        raise CheckpointError(f"{path}: integer weights where the model has real numbers: "
                              f"{', '.join(wrong[:3])}{' ...' if len(wrong) > 3 else ''} "
                              f"({len(wrong)} tensors): not a checkpoint of this model")
    if broken:
        raise CheckpointError(f"{path}: NaN/inf weights in {', '.join(broken[:3])}"
                              f"{' ...' if len(broken) > 3 else ''}: the checkpoint is broken")
    for dtype, keys in converted.items():
        log.info("%s: %d %s weight tensors converted to float32 (e.g. %s)", path, len(keys), dtype, keys[0])
    return out


def build_model(ckpt: Checkpoint) -> MemoryTalker:
    """A MemoryTalker in eval mode with the checkpoint's weights; shape mismatches named.

    The module is built on the meta device and takes the checkpoint's tensors as its
    parameters (``load_state_dict(assign=True)``): no random initialisation to throw away and
    no second copy of the weights (a hubert-base release model: ~2 s and ~380 MB saved).
    """
    import torch

    from memorytalker.model import MemoryTalker

    with torch.device("meta"):
        model = MemoryTalker(ckpt.config)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(ckpt.state_dict))
    unexpected = sorted(set(ckpt.state_dict) - set(expected))
    wrong = [f"{k}: checkpoint {tuple(ckpt.state_dict[k].shape)} vs model {tuple(v.shape)}"
             for k, v in expected.items() if k in ckpt.state_dict and ckpt.state_dict[k].shape != v.shape]
    problems = []
    if missing:
        problems.append(f"missing weights {missing[:5]}{' ...' if len(missing) > 5 else ''}")
    if unexpected:
        problems.append(f"unexpected weights {unexpected[:5]}{' ...' if len(unexpected) > 5 else ''}")
    if wrong:
        problems.append("shape mismatch " + "; ".join(wrong[:5]))
    if problems:
        raise CheckpointError(f"{ckpt.path}: checkpoint does not fit its config: " + "; ".join(problems))
    state = checked_weights(ckpt.state_dict, expected, ckpt.path)
    model.load_state_dict(state, assign=True)
    left = [name for name, t in [*model.named_parameters(), *model.named_buffers()] if t.is_meta]
    if left:  # a tensor that neither the checkpoint nor the constructor's CPU buffers provide
        raise CheckpointError(f"{ckpt.path}: the checkpoint does not provide {left[:5]}")
    return model.eval()


def checkpoint_facts(ckpt: Checkpoint) -> list[tuple[str, str]]:
    """``[(fact, value)]`` rows about a checkpoint for people (the studio's checkpoint info
    dialog): file, variant, shapes, stage, epochs, validation LVE, training data. Facts the
    checkpoint does not record read "not recorded"."""
    cfg, info = ckpt.config, dict(ckpt.info or {})
    missing = "not recorded"
    val: dict[str, Any] = info["val"] if isinstance(info.get("val"), dict) else {}
    tc: dict[str, Any] = info["train_config"] if isinstance(info.get("train_config"), dict) else {}
    stage = info.get("stage")
    stages: dict[object, str] = {1: "1 (memorizing: motion memory + decoder)", 2: "2 (animating: style encoder)"}
    stage_text = stages.get(stage, missing if stage is None else str(stage))
    epoch, epochs = info.get("epoch"), tc.get("epochs")
    if epoch is not None:
        epoch_text = f"saved after epoch {int(epoch) + 1}" + (f" of {int(epochs)}" if epochs else "")
    else:
        epoch_text = missing
    lve = val.get("val_lve")
    mse = val.get("val_mse", info.get("best_val_mse"))
    bb = cfg.backbone
    rows = [
        ("file", str(ckpt.path) if ckpt.path else missing),
        ("sha256", ckpt.sha256 or missing),
        ("variant", f"{cfg.variant} (content head: {cfg.head})"),
        ("content backbone", f"{bb.name}" + (" (fine-tuned)" if getattr(bb, "finetune", False) else "")),
        ("memory", f"{cfg.n_slots} slots x {cfg.channels} channels"),
        ("mesh", f"{cfg.n_vertices} vertices" + ("" if ckpt.triangles is None
                                                   else f", {len(ckpt.triangles)} triangles")),
        ("frame rate", f"{cfg.fps:g} fps"),
        ("stage", stage_text),
        ("epochs", epoch_text),
        ("validation LVE", missing if lve is None else f"{float(lve):.3e} m^2 (max lip error^2, mean over frames)"),
        ("validation vertex MSE", missing if mse is None else f"{float(mse):.3e} m^2"),
        ("training data", str(info["data"]) if info.get("data") else missing),
        ("training time", missing if info.get("train_seconds") is None
         else f"{float(info['train_seconds']) / 60.0:.1f} min on {int(info.get('world_size', 1))} process(es)"),
    ]
    if info.get("note"):
        rows.append(("note", str(info["note"])))
    return rows
