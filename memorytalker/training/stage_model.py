"""The model a stage trains and what of it trains.

Stage 1 builds a new :class:`~memorytalker.model.MemoryTalker` from the run's model section
and the data (:func:`build_stage1_model`); stage 2 loads the stage-1 checkpoint
(:func:`load_stage2_model`). Either way a :class:`StageModel` comes back: the model, its
config, the backbone that makes the clips' features and the mesh the checkpoints store.
:func:`trainable_modules` names what each stage trains, :func:`set_trainable` freezes the
rest, :func:`start_style` sets stage 2's style encoder going.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import torch
from torch import nn

from memorytalker.backbones import ContentBackbone, load_backbone
from memorytalker.config import (
    ModelConfig,
    RunConfig,
    backbone_config_from_dict,
    model_config_from_dict,
    to_dict,
    with_dataset_timing,
)
from memorytalker.errors import MemoryTalkerError
from memorytalker.media.face import load_face_asset
from memorytalker.model import MemoryTalker
from memorytalker.model.checkpoint import build_model, load_checkpoint
from memorytalker.model.speech import HubertFrontEnd, clean_hubert_config
from memorytalker.phonetics.phones import PHONES

if TYPE_CHECKING:
    from transformers import HubertModel

    from memorytalker.backbones.hubert import HubertBackbone

__all__ = ["StageModel", "build_stage1_model", "load_stage2_model", "set_trainable", "start_style",
           "trainable_modules"]


@dataclass
class StageModel:
    """A stage's model (``config``: its ModelConfig), the ``backbone`` whose hidden states the
    clips' features are (the release variant: the model's own HuBERT CNN), and the mesh its
    checkpoints store: ``template`` (V, 3) float32 m, ``triangles`` (F, 3) int or None."""

    model: MemoryTalker
    config: ModelConfig
    backbone: ContentBackbone
    template: np.ndarray
    triangles: np.ndarray | None


def build_stage1_model(run: RunConfig, train_ds: Any) -> StageModel:
    """A new model for stage 1: the run's model section with the dataset's timing and vertex
    count; ``head = "phone"`` gives one slot per phone (needs phone labels). The release
    variant takes the pretrained HuBERT inside and starts with ``w_s = 1`` exactly; the compact
    one starts its style near identity (so a stage-1 checkpoint decodes with ``w_s ~= 1``)."""
    mcfg = with_dataset_timing(run.model, train_ds.kind)
    bb_cfg = backbone_config_from_dict(mcfg.pop("backbone", {}), "model.backbone")
    release = mcfg.get("variant", "compact") == "release"
    if bb_cfg.finetune and not release:
        raise MemoryTalkerError(
            "model.backbone.finetune needs the HuBERT inside the model (model.variant = 'release'); "
            "the compact variant reads the backbone's cached features")
    backbone = load_backbone(bb_cfg)
    if release:  # the HuBERT becomes part of the model; its config goes into the checkpoint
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
        backbone = HubertFrontEnd(_load_pretrained_hubert(model, hubert))
        model.set_identity_style()  # the release's stage 1 has no style: w_s = 1 exactly
    else:
        _init_style_near_identity(model)  # a stage-1 checkpoint then decodes with w_s ~= 1
    template, triangles = _asset_for(train_ds, first)
    return StageModel(model, cfg, backbone, template, triangles)


def load_stage2_model(run: RunConfig, init: str | Path | None, train_ds: Any) -> StageModel:
    """Stage 2's model: the stage-1 checkpoint ``init`` (default ``out/stage1/<stage1.select>``),
    in training mode; its mesh must be the dataset's (checked before the slow features)."""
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
    backbone = HubertFrontEnd(model.hubert) if model.hubert is not None else load_backbone(cfg.backbone)
    return StageModel(model, cfg, backbone, ckpt.template, ckpt.triangles)


def trainable_modules(model: MemoryTalker, stage: int) -> list[nn.Module]:
    """What ``stage`` trains. Stage 1: the text projection, the memory, the motion encoder, the
    fusion, the decoder (and the memory skip; the content head with ``head = "motion"``; the
    HuBERT transformer with ``backbone.finetune``). Stage 2: the style encoder and its scale
    and projection heads only."""
    if stage == 2:
        return [model.style_encoder, model.scale_head, model.style_projection]
    trainable: list[nn.Module] = [model.text_proj, model.memory, model.motion_encoder, model.fuse,
                                  model.decoder]
    if model.memory_skip is not None:
        trainable.append(model.memory_skip)
    if model.cfg.head == "motion":
        trainable.append(model.content_head)
    if model.hubert is not None and model.cfg.backbone.finetune:
        trainable.append(model.hubert)  # the transformer; the CNN stays frozen (set_trainable)
    return trainable


def set_trainable(model: MemoryTalker, modules: list[nn.Module]) -> None:
    """Only ``modules`` train; everything else, the HuBERT's CNN front end always, is frozen."""
    for p in model.parameters():
        p.requires_grad_(False)
    for mod in modules:
        mod.requires_grad_(True)
    if model.hubert is not None:
        model.hubert.feature_extractor.requires_grad_(False)


def start_style(model: MemoryTalker) -> None:
    """Stage 2's first epoch (not a resumed run): the release trains its style encoder from
    scratch; the compact variant starts it near the identity (``w_s ~= 1``)."""
    if model.cfg.variant == "release":
        model.reset_style()
    else:
        _init_style_near_identity(model)


def _init_style_near_identity(model: MemoryTalker) -> None:
    """Start stage 2 at w_s ~= 1 (the stage-1 memory), so it learns deviations from there."""
    n = model.cfg.n_slots
    with torch.no_grad():
        model.style_encoder.to_slots.weight.mul_(0.1)
        model.style_encoder.to_slots.bias.fill_(2.0)
        s2 = float(torch.sigmoid(torch.tensor(2.0)))  # w = sigmoid(2) * scale: scale ~ 1 / sigmoid(2)
        if model.cfg.scale_gain == "log":  # scale = exp(~scale_head(f_s)), f_s ~ 2 per slot
            model.scale_head.weight.fill_(math.log(1.0 / s2) / (n * 2.0))
        else:
            model.scale_head.weight.fill_(1.0 / (n * 2.0 * s2))


def _load_pretrained_hubert(model: MemoryTalker, backbone: HubertBackbone) -> HubertModel:
    """Copy the pretrained HuBERT (a loaded HubertBackbone) into a release-variant model; its
    CTC head too when it has one of the model's slot count (``hubert-base-ls960`` has none:
    the head then starts random, as in the release); returns the model's HuBERT."""
    assert model.hubert is not None   # the release variant holds one
    model.hubert.load_state_dict(backbone.encoder.state_dict())
    head = getattr(backbone.module, "lm_head", None)
    if head is not None and tuple(head.weight.shape) == tuple(model.content_head.weight.shape):
        with torch.no_grad():
            model.content_head.load_state_dict(head.state_dict())
    return model.hubert


def _asset_for(dataset: Any, first: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """Template + triangles to store in the checkpoint (the face asset's for the synthetic corpus)."""
    tri = getattr(dataset, "triangles", None)
    if tri is None and dataset.kind == "synthetic":
        tri = load_face_asset().triangles
    template = getattr(dataset, "default_template", None)
    if template is None:
        template = load_face_asset().neutral if dataset.kind == "synthetic" else first.template
    return np.asarray(template, dtype=np.float32), tri
