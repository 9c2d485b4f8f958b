"""Configuration dataclasses, serialised as JSON into every checkpoint.

``ModelConfig`` fixes every shape of the network; ``TrainConfig`` the optimisation of one
stage. Both round-trip through :func:`to_dict` / ``from_dict`` (unknown keys are an error so a
typo in a config file does not pass silently).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from memorytalker.errors import MemoryTalkerError



@dataclass
class BackboneConfig:
    """Which content backbone makes the hidden states (T50, d) the content head reads."""

    name: str = "whisper-tiny"       # "whisper-tiny" | "hubert"
    path: str | None = None          # hubert: local dir; whisper: None = packaged model.bin
    sha256: str | None = None        # expected hash of the weights file (checked at load)
    hidden_dim: int = 384            # d
    finetune: bool = False           # train the transformer (CNN front end always frozen);
                                     # needs the HuBERT inside the model (variant "release")
    layer: int | None = None         # hidden layer to return; None = last
    hubert: dict | None = None       # variant "release": the transformers HubertConfig (as a
                                     # dict) of the HuBERT that lives inside the model; filled
                                     # from ``path`` (or the imported weights) when built


@dataclass
class StyleEncoderConfig:
    """AdaIN-VC-like speaker encoder on the log-mel spectrogram (sized for CPU by default)."""

    n_mels: int = 80
    bank_size: int = 8               # conv bank kernels 1..bank_size
    bank_channels: int = 32
    channels: int = 128              # residual conv blocks
    n_conv_blocks: int = 6           # stride 2 on alternate blocks
    n_dense_blocks: int = 6
    embedding: int = 256             # Linear -> 256, then f_s = Linear(256 -> n)
    dropout: float = 0.0
    kernel: int = 3                  # residual conv blocks' kernel (the release: 5)
    projection: int = 64             # style_projection width (triplet loss only; release: n)
    statistics: bool = False         # compact: loudness-normalised mel + explicit level, effort tilt
                                     # and phone rate added to f_s (see model.encoders.StyleEncoder)


#: Model variants. "compact" (this project's default: any content backbone read as cached
#: features, phone or motion head, the compact style encoder on a slaney log-mel) and "release"
#: (what the authors' release code computes, operation by operation: transformers' HuBERT
#: inside the model with the release's order of operations, its CTC lm_head as the content
#: head, the AdaIN-VC speaker encoder on the release's HTK mel of the normalised waveform).
#: Checkpoints written before the field existed are "compact".
VARIANTS = ("compact", "release")

#: Timing per dataset kind: mesh fps, PPE period (frames) and content frames per mesh frame.
DATASET_TIMING: dict[str, dict[str, float | int]] = {
    "vocaset": {"fps": 30.0, "period": 30, "frames_per_content": 1},
    "biwi": {"fps": 25.0, "period": 25, "frames_per_content": 2},
    "synthetic": {"fps": 30.0, "period": 30, "frames_per_content": 1},
}


def timing_for(kind: str) -> dict[str, float | int]:
    """``{"fps", "period", "frames_per_content"}`` of a dataset kind; MemoryTalkerError if unknown."""
    try:
        return dict(DATASET_TIMING[kind])
    except KeyError:
        raise MemoryTalkerError(
            f"data.kind {kind!r} has no known frame rate; use one of {', '.join(DATASET_TIMING)}") from None


def with_dataset_timing(model: dict, kind: str, where: str = "model") -> dict:
    """``model`` (a config dict) with fps, period and frames_per_content from the dataset kind.

    A value the config sets itself must agree with the kind: a BIWI run cannot silently use
    VOCASET's period (MemoryTalkerError naming the field).
    """
    out = dict(model)
    for key, value in timing_for(kind).items():
        if key in out and float(out[key]) != float(value):
            raise MemoryTalkerError(
                f"{where}.{key} = {out[key]} contradicts data.kind {kind!r} ({key} {value:g}); "
                "leave it out: it follows from the dataset")
        out[key] = value
    return out


@dataclass
class ModelConfig:
    """Every shape of the MemoryTalker network."""

    n_vertices: int
    variant: str = "compact"         # see VARIANTS
    n_slots: int = 32                # n (= content head vocabulary)
    channels: int = 96               # c
    kappa: float = 16.0              # address sharpness
    key_kappa: float | None = None   # key-address sharpness; None = kappa
    heads: int = 4
    layers: int = 1
    ffn: int = 192
    dropout: float = 0.1
    fps: float = 30.0
    period: int = 30                 # periodic positional encoding period (frames)
    max_frames: int = 600            # PPE table length; longer clips wrap around (periodic)
    frames_per_content: int = 1      # alignment mask: content frames per mesh frame (BIWI: 2)
    teacher_forcing: bool = True     # stage-1 second decoder pass with E_m(gt)
    head: str = "phone"              # "phone" (trained as phone recogniser) | "motion" (release)
    no_memory: bool = False          # ablation: decoder on text features only
    text_dropout: float = 0.0        # stage-1 training: drop f_txt from the decoder for this
                                     # share of clips, so that motion must come from the memory
    ppe_dropout: float = 0.0         # dropout after adding the PPE (the release: 0.1)
    motion_bias: bool = False        # E_m with a bias (the release's); see encoders.MotionEncoder
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    style: StyleEncoderConfig = field(default_factory=StyleEncoderConfig)
    slot_labels: list[str] | None = None

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise MemoryTalkerError(f"model.variant {self.variant!r} is not one of {', '.join(VARIANTS)}")
        if self.variant == "release" and self.backbone.name != "hubert":
            raise MemoryTalkerError(
                f"model.variant 'release' runs HuBERT inside the model: backbone.name must be 'hubert', "
                f"not {self.backbone.name!r}")
        if self.frames_per_content not in (1, 2) and self.variant == "release":
            raise MemoryTalkerError("model.variant 'release' knows frames_per_content 1 (VOCASET) and 2 (BIWI)")


@dataclass
class TrainConfig:
    """Optimisation of one stage (defaults sized for 2 CPU cores)."""

    stage: int = 1
    lr: float = 1e-3
    epochs: int = 30
    batch_size: int = 8
    seed: int = 0
    weight_mse: float = 1.0
    weight_vel: float = 1.0
    weight_mem: float = 0.01
    weight_align: float = 0.01
    weight_lip: float = 0.01
    weight_style: float = 0.01
    weight_phone: float = 1.0        # content-head phone cross-entropy (head="phone")
    triplet_margin: float = 1.0
    grad_clip: float = 1.0           # 0 = none (the release)
    checkpoint_every: int = 5        # epochs
    num_threads: int = 2
    max_train_utterances: int | None = None
    lr_schedule: str = "cosine"      # "cosine" (to 5 % over the epochs) | "constant" (the release)
    align: str = "auto"              # L_align: "auto" (this project's, see training.objectives) |
                                     # "release" (KL(K_txt.detach() || V_m), summed over frames)
    select: str = "best"             # checkpoint a stage hands on: "best" on validation | "last" (the release)
    loss_unit: str = "m"             # vertex terms in "m" (m^2, the paper's) | "mm" (mm^2: 1e6 x, on the
                                     # scale of the memory / alignment / style terms)
    weight_closure: float = 0.0      # lips kept together where the ground truth's are (see
                                     # training.motion_space: bilabial seals and closed pauses)
    scale_augment: float = 0.0       # stage 1: scale memory recall and target by exp(U(-x, x)) per
                                     # clip, so the memory's scale controls the amplitude (0 = off)

    def __post_init__(self) -> None:
        for name, allowed in (("lr_schedule", ("cosine", "constant")), ("align", ("auto", "release")),
                              ("select", ("best", "last")), ("loss_unit", ("m", "mm"))):
            if getattr(self, name) not in allowed:
                raise MemoryTalkerError(f"stage{self.stage}.{name} {getattr(self, name)!r} is not one of "
                                        f"{', '.join(allowed)}")


def to_dict(cfg: Any) -> dict:
    return dataclasses.asdict(cfg)


def _from_dict(cls, data: dict, where: str):
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(names)
    if unknown:
        raise MemoryTalkerError(f"{where}: unknown {cls.__name__} field(s) {sorted(unknown)}")
    kwargs = {}
    for key, value in data.items():
        sub = {"backbone": BackboneConfig, "style": StyleEncoderConfig}.get(key)
        if cls is ModelConfig and sub is not None and isinstance(value, dict):
            value = _from_dict(sub, value, f"{where}.{key}")
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except TypeError as err:
        raise MemoryTalkerError(f"{where}: {err}") from err


def model_config_from_dict(data: dict, where: str = "model config") -> ModelConfig:
    return _from_dict(ModelConfig, data, where)


def train_config_from_dict(data: dict, where: str = "train config") -> TrainConfig:
    return _from_dict(TrainConfig, data, where)


def load_json(path: str | Path) -> dict:
    p = Path(path)
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise MemoryTalkerError(f"{p}: no such config file") from None
    except json.JSONDecodeError as err:
        raise MemoryTalkerError(f"{p}: not valid JSON ({err})") from err
