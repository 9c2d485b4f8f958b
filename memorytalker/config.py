"""Configuration dataclasses, serialised as JSON into every checkpoint.

``ModelConfig`` fixes every shape of the network; ``TrainConfig`` the optimisation of one
stage. Both round-trip through :func:`to_dict` / ``from_dict``, which validate everything
before anything is built: unknown keys (a typo), values of the wrong JSON type and numbers out
of range are a :class:`~memorytalker.errors.MemoryTalkerError` naming the key. ``RunConfig`` is
a whole training run (data, model section, both stages, output folder), read and checked the
same way by :func:`load_run_config` from one JSON file.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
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

    def __post_init__(self) -> None:
        _check_ranges(self, "model.backbone", {"hidden_dim": ">=1", "layer": ">=0"})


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

    def __post_init__(self) -> None:
        _check_ranges(self, "model.style", {
            "n_mels": ">=1", "bank_size": ">=1", "bank_channels": ">=1", "channels": ">=1",
            "n_conv_blocks": ">=1", "n_dense_blocks": ">=0", "embedding": ">=1",
            "dropout": "[0,1)", "kernel": ">=1", "projection": ">=1"})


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
    memory_skip: bool = False        # compact only: the vertex head also reads the recalled
                                     # (stylised) memory itself (projected, added to the states),
                                     # past the decoder's LayerNorms, so that part of the offsets
                                     # is linear in w_s (MemoryTalker.head_input)
    scale_gain: str = "linear"       # scale(f_s): "linear" (the paper's Linear(n -> 1)) | "log"
                                     # (exp of a log-gain bounded to +-log 4: centred on 1, cannot
                                     # run away; MemoryTalker.scale_of)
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
        _check_ranges(self, "model", {
            "n_vertices": ">=1", "n_slots": ">=1", "channels": ">=1", "kappa": ">0",
            "key_kappa": ">0", "heads": ">=1", "layers": ">=1", "ffn": ">=1", "dropout": "[0,1)",
            "fps": ">0", "period": ">=1", "max_frames": ">=1", "frames_per_content": ">=1",
            "text_dropout": "[0,1)", "ppe_dropout": "[0,1)"})
        if self.channels % self.heads:
            raise MemoryTalkerError(f"model.channels = {self.channels} must be a multiple of "
                                    f"model.heads = {self.heads}")
        if self.head not in ("phone", "motion"):
            raise MemoryTalkerError(f"model.head {self.head!r} is not one of phone, motion")
        if self.scale_gain not in ("linear", "log"):
            raise MemoryTalkerError(f"model.scale_gain {self.scale_gain!r} is not one of linear, log")
        if self.variant == "release" and (self.memory_skip or self.scale_gain != "linear"):
            raise MemoryTalkerError("model.memory_skip and model.scale_gain 'log' are compact-variant "
                                    "options; the release variant keeps the authors' decoder and scale")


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
    weight_gap: float = 0.0          # squared lip-gap error, prediction vs ground truth, over all
                                     # frames (two-sided: defends opening as well as closure)
    gap_sealed_weight: float = 1.0   # frame weight of the sealed frames in that term (others: 1)
    scale_augment: float = 0.0       # stage 1: scale memory recall and target by exp(U(-x, x)) per
                                     # clip, so the memory's scale controls the amplitude (0 = off)

    def __post_init__(self) -> None:
        if self.stage not in (1, 2):
            raise MemoryTalkerError(f"stage {self.stage!r} is not 1 or 2")
        _check_ranges(self, f"stage{self.stage}", {
            "lr": ">0", "epochs": ">=1", "batch_size": ">=1", "weight_mse": ">=0",
            "weight_vel": ">=0", "weight_mem": ">=0", "weight_align": ">=0", "weight_lip": ">=0",
            "weight_style": ">=0", "weight_phone": ">=0", "triplet_margin": ">=0",
            "weight_closure": ">=0", "weight_gap": ">=0", "gap_sealed_weight": ">0",
            "grad_clip": ">=0", "checkpoint_every": ">=1", "num_threads": ">=1",
            "max_train_utterances": ">=1"})
        for name, allowed in (("lr_schedule", ("cosine", "constant")), ("align", ("auto", "release")),
                              ("select", ("best", "last")), ("loss_unit", ("m", "mm"))):
            if getattr(self, name) not in allowed:
                raise MemoryTalkerError(f"stage{self.stage}.{name} {getattr(self, name)!r} is not one of "
                                        f"{', '.join(allowed)}")


def to_dict(cfg: Any) -> dict:
    return dataclasses.asdict(cfg)


_RULES = {">=1": (lambda v: v >= 1, ">= 1"), ">=0": (lambda v: v >= 0, ">= 0"),
          ">0": (lambda v: v > 0, "> 0"), "[0,1)": (lambda v: 0 <= v < 1, "in [0, 1)")}


def _check_ranges(cfg: Any, where: str, rules: dict[str, str]) -> None:
    """MemoryTalkerError naming ``where.key`` for a number outside its rule (None passes:
    an optional field left unset); NaN and infinity never pass."""
    for key, rule in rules.items():
        value = getattr(cfg, key)
        if value is None:
            continue
        ok, text = _RULES[rule]
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or not ok(value):
            raise MemoryTalkerError(f"{where}.{key} = {value!r}: must be {text}")


def _type_name(tp: Any) -> str:
    if tp is type(None):
        return "null"
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if typing.get_origin(tp) is list:
        item = typing.get_args(tp)[0]
        return "a list of " + {int: "integers", float: "numbers", str: "strings"}.get(item, str(item))
    return {int: "an integer", float: "a number", str: "a string", bool: "true/false",
            dict: "a JSON object"}.get(tp, getattr(tp, "__name__", str(tp)))


def _type_ok(value: Any, tp: Any) -> bool:
    """Does a JSON value fit the field type ``tp`` (int, float, str, bool, dict, X | None,
    list[X])? A bool is not a number here, an integer is a valid float."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return any(_type_ok(value, a) for a in typing.get_args(tp))
    if tp is type(None):
        return value is None
    if typing.get_origin(tp) is list:
        return isinstance(value, list) and all(_type_ok(v, typing.get_args(tp)[0]) for v in value)
    if tp is bool:
        return isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if isinstance(tp, type):
        return isinstance(value, tp)
    return True


def check_type(value: Any, tp: Any, where: str) -> Any:
    """``value`` if it fits the type ``tp`` (see :func:`_type_ok`), else MemoryTalkerError
    "``where`` = value: expected ..."."""
    if not _type_ok(value, tp):
        raise MemoryTalkerError(f"{where} = {json.dumps(value, default=str)}: expected {_type_name(tp)}")
    return value


_NESTED = {"backbone": "BackboneConfig", "style": "StyleEncoderConfig"}


def _from_dict(cls, data: Any, where: str):
    """``cls(**data)`` after checking that ``data`` is a JSON object whose keys are fields of
    ``cls`` with values of the field's type (nested configs too); every problem is a
    MemoryTalkerError naming ``where.key``."""
    if not isinstance(data, dict):
        raise MemoryTalkerError(f"{where}: expected a JSON object, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise MemoryTalkerError(f"{where}: unknown {cls.__name__} field(s) {sorted(map(str, unknown))}; "
                                f"known: {sorted(names)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for key, value in data.items():
        if cls is ModelConfig and key in _NESTED:
            if isinstance(value, (BackboneConfig, StyleEncoderConfig)):
                kwargs[key] = value
                continue
            value = _from_dict(globals()[_NESTED[key]], value, f"{where}.{key}")
        else:
            check_type(value, hints[key], f"{where}.{key}")
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except TypeError as err:
        raise MemoryTalkerError(f"{where}: {err}") from err
    except MemoryTalkerError as err:     # a range check: name the file the value came from
        source = where.rpartition(": ")[0]
        raise MemoryTalkerError(f"{source}: {err}" if source else str(err)) from err


def backbone_config_from_dict(data: Any, where: str = "backbone config") -> BackboneConfig:
    return _from_dict(BackboneConfig, data, where)


def model_config_from_dict(data: Any, where: str = "model config") -> ModelConfig:
    return _from_dict(ModelConfig, data, where)


def train_config_from_dict(data: Any, where: str = "train config") -> TrainConfig:
    return _from_dict(TrainConfig, data, where)


def load_json(path: str | Path) -> dict:
    from memorytalker.utils.files import check_input_file

    p = check_input_file(path, MemoryTalkerError, "config")
    if p.is_dir():
        raise MemoryTalkerError(f"{p}: is a folder; give the config's .json file")
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise MemoryTalkerError(f"{p}: no such config file") from None
    except json.JSONDecodeError as err:
        raise MemoryTalkerError(f"{p}: not valid JSON ({err})") from err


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


def parse_assignments(items: typing.Iterable[str], option: str, example: str, *,
                      what: str = "key", key: typing.Callable[[str], Any] = str,
                      value: typing.Callable[[str], Any] = str,
                      given: typing.Mapping[Any, str] | None = None) -> dict[Any, Any]:
    """The ``KEY=VALUE`` items of a repeatable command-line option (``--slot 3=0.5``,
    ``--set stage1.lr=1e-3``) as ``{key(KEY): value(VALUE)}`` in the order given: the one
    parser of such options.

    ``key`` / ``value`` convert the two halves (a ``ValueError`` from either, a missing
    ``=`` or an empty key is a MemoryTalkerError naming the item and showing ``example``).
    A key given twice (after conversion: ``--slot 3=1 --slot 03=2``) is refused, as is a
    key already set by another option (``given``: ``{key: "--epochs 5"}``): the last one
    would otherwise win without a word. ``what`` names a key in the messages ("slot").
    """
    out: dict[Any, Any] = {}
    first: dict[Any, str] = {}
    for item in items:
        text = str(item)
        k, sep, v = text.partition("=")
        try:
            if not sep or not k.strip():
                raise ValueError(text)
            parsed_key, parsed_value = key(k), value(v)
        except ValueError:
            raise MemoryTalkerError(f"{option} {text!r}: expected {example}") from None
        earlier = first.get(parsed_key) or (given or {}).get(parsed_key)
        if earlier is not None:
            raise MemoryTalkerError(f"{option} {text!r}: {what} {k} is already given ({earlier}); "
                                    f"give each {what} once")
        first[parsed_key] = f"{option} {text}"
        out[parsed_key] = parsed_value
    return out
