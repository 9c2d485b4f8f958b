"""Import a checkpoint written by the authors' release training scripts as a project checkpoint.

    memorytalker import-release CKPT.pth -o OUT.safetensors --dataset vocaset|biwi \\
        --template T.npy|templates.pkl:SUBJECT [--stage auto|1|2] [--hubert-config CONFIG.json]

The release saves ``torch.save(model.state_dict(), path)``: a bare state dict, no dataset
mode, no HuBERT config, no template. :func:`import_release` reads it with
``torch.load(weights_only=True)`` (a pickle that would run code is refused; nothing runs),
unwraps the usual wrappers, maps every key onto the release variant of
:class:`~memorytalker.model.memorytalker.MemoryTalker` (``RENAMES``; ``PPE.pe`` is checked
against the periodic code this build computes and not stored), infers the sizes from the
tensor shapes (HuBERT's too, unless a config is given), detects stage 1 vs 2 from the keys,
and writes an ordinary checkpoint (:func:`memorytalker.model.checkpoint.save_checkpoint`).
Anything that does not fit is a :class:`~memorytalker.errors.CheckpointError` naming the
missing / unexpected keys and the shapes.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import pickle
import re
from collections import OrderedDict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from memorytalker.config import BackboneConfig, ModelConfig, StyleEncoderConfig, timing_for
from memorytalker.errors import CheckpointError, MemoryTalkerError, TemplateError
from memorytalker.media.face import load_template_mesh
from memorytalker.model.checkpoint import checked_weights, save_checkpoint
from memorytalker.paths import imported_checkpoint
from memorytalker.utils.files import check_input_file, check_output_path, sha256_file, special_file_kind

if TYPE_CHECKING:  # pragma: no cover
    import torch

    from memorytalker.model.memorytalker import MemoryTalker

# torch, transformers and the torch modules (decoder, MemoryTalker, speech) are imported in the
# functions that convert: RELEASE_DATASETS and RELEASE_SUFFIX are read at the top by the CLI
# parser (memorytalker.commands.import_release) and the GUI's file dialogs.

log = logging.getLogger(__name__)

#: release key prefix -> project key prefix (first match wins).
RENAMES: tuple[tuple[str, str], ...] = (
    ("E_aud.hubert.", "hubert."),
    ("E_aud.lm_head.", "content_head."),
    ("txt_proj.", "text_proj."),
    ("E_m.", "motion_encoder.proj."),
    ("D_m.", "decoder.decoder."),
    ("fusion_layer.", "fuse."),
    ("output_proj.", "decoder.head."),
    ("memory_net.M_m", "memory.memory"),
    ("style_encoder.audio_encoder.", "style_encoder."),
    ("style_encoder.to_style_emb.", "style_encoder.to_slots."),
    ("style_encoder.to_scale.", "scale_head."),
    ("style_encoder.style_mlp.", "style_projection."),
)
#: release keys consumed by checks, not stored (the PPE table is recomputed, periodically).
CHECKED_ONLY = ("PPE.pe",)
#: torch < 2.1 weight-norm names -> the parametrization names transformers uses now.
_OLD_WEIGHT_NORM = {".weight_g": ".parametrizations.weight.original0",
                    ".weight_v": ".parametrizations.weight.original1"}
#: names of the release's compiled (older) stage-2 code.
OLD_LAYOUT_MARKERS = ("a2t_model", "motion2txt_map", "vertice_map_r")
#: what the release's training scripts fix in code (not in the checkpoint).
RELEASE_DECODER_HEADS = 4
RELEASE_KAPPA = 16.0
RELEASE_DATASETS = ("vocaset", "biwi")
RELEASE_SUFFIX = ".pth"       # what the release's training scripts write

_HUB = "E_aud.hubert."


@dataclass(frozen=True)
class ImportReport:
    """What an import found (printed by the CLI, stored in the checkpoint's info)."""

    path: Path
    stage: int
    dataset: str
    n_vertices: int
    hubert: str          # "inferred from shapes" | the config file given
    n_tensors: int
    n_values: int


def _fmt_keys(keys: Iterable[str], limit: int = 8) -> str:
    keys = sorted(keys)
    more = f" ... (+{len(keys) - limit} more)" if len(keys) > limit else ""
    return ", ".join(keys[:limit]) + more


def read_release_state_dict(path: str | Path, *, mmap: bool = False) -> dict[str, Any]:
    """The state dict of a release ``.pth`` (bare, or in a ``state_dict`` / ``model`` /
    ``model_state_dict`` wrapper, DataParallel's ``module.`` prefix removed), on the CPU.
    ``mmap``: map the tensors instead of reading them (shapes at once, for a check)."""
    import torch

    path = check_input_file(path, CheckpointError, "release checkpoint")
    if not path.is_file():
        raise CheckpointError(f"{path}: no such file")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except pickle.UnpicklingError as err:
        # torch words it "Unsupported global: GLOBAL x.y" or "unsupported GLOBAL x.y whose
        # module x is blocked", after advice to load the file unsafely: never passed on
        text = str(err)
        m = re.search(r"(?i)unsupported (?:global: )?GLOBAL (\S+)", text)
        if m:
            raise CheckpointError(
                f"{path}: refused: it refers to {m.group(1)}, which is neither a tensor nor a plain "
                "container, and loading it could run code (nothing was run)") from None
        detail = text.split("WeightsUnpickler error:", 1)[-1].strip().split("\n")[0].strip()
        if "weights_only" in detail:
            detail = "it holds objects other than tensors; nothing was run"
        raise CheckpointError(f"{path}: not a readable torch checkpoint ({detail[:200]})") from None
    except Exception as err:  # noqa: BLE001 - zip/format errors of every kind
        raise CheckpointError(f"{path}: not a readable torch checkpoint ({type(err).__name__}: {err})") from None
    for _ in range(3):
        if isinstance(obj, Mapping) and not any(isinstance(v, torch.Tensor) for v in obj.values()):
            inner = next((obj[k] for k in ("state_dict", "model", "model_state_dict", "net")
                          if isinstance(obj.get(k), Mapping)), None)
            if inner is None:
                break
            obj = inner
    if not isinstance(obj, Mapping) or not obj:
        raise CheckpointError(f"{path}: holds a {type(obj).__name__}, not a state dict of tensors")
    state = {}
    for k, v in obj.items():
        if not isinstance(v, torch.Tensor):
            raise CheckpointError(f"{path}: entry {k!r} is a {type(v).__name__}, not a tensor")
        state[k[len("module."):] if k.startswith("module.") else k] = v
    return state


def release_vertex_count(path: str | Path) -> int | None:
    """Vertices the release checkpoint ``path`` animates (``output_proj.weight`` rows / 3),
    read from the mapped file without loading the weights; None when it cannot tell (the
    conversion then says why)."""
    try:
        state = read_release_state_dict(path, mmap=True)
    except (CheckpointError, RuntimeError) as err:   # e.g. the legacy format cannot be mapped
        log.debug("%s: no early vertex count (%s)", path, err)
        return None
    w = state.get("output_proj.weight")
    return None if w is None or w.ndim != 2 or w.shape[0] % 3 else int(w.shape[0]) // 3


def _count(state: Mapping[str, Any], pattern: str) -> int:
    rx = re.compile(pattern)
    idx = {int(m.group(1)) for k in state if (m := rx.match(k))}
    if idx != set(range(len(idx))):
        raise CheckpointError(f"layer indices of {pattern!r} are not 0..{len(idx) - 1}: {sorted(idx)}")
    return len(idx)


def infer_hubert_config(state: Mapping[str, Any]) -> dict[str, Any]:
    """A transformers HubertConfig dict for the ``E_aud.hubert.*`` tensors of ``state``.

    Read from the shapes: CNN channels and kernels, conv bias, GroupNorm (first layer only:
    hubert-base) or LayerNorm (every layer: the large models, which also use the stable
    pre-LN encoder), hidden size, FFN size, layers, positional-conv kernel and groups, CTC
    vocabulary, whether the SpecAugment embedding exists. Fixed by convention: 64-wide
    attention heads (hubert-base 768 -> 12, large 1024 -> 16) and the 50 Hz strides
    (5,2,2,2,2,2,2) for the 7-layer CNN; anything else needs ``--hubert-config``.
    Dropouts and SpecAugment probabilities are transformers' defaults (hubert-base's).
    """
    from transformers import HubertConfig

    def shape(key: str) -> tuple[int, ...]:
        if key not in state:
            raise CheckpointError(f"cannot infer the HuBERT size: key {key} is missing")
        return tuple(state[key].shape)

    n_conv = _count(state, re.escape(_HUB) + r"feature_extractor\.conv_layers\.(\d+)\.conv\.weight$")
    convs = [shape(f"{_HUB}feature_extractor.conv_layers.{i}.conv.weight") for i in range(n_conv)]
    kernels = [c[2] for c in convs]
    if n_conv != 7 or kernels != [10, 3, 3, 3, 3, 2, 2]:
        raise CheckpointError(
            f"cannot infer the CNN strides of a {n_conv}-layer CNN with kernels {kernels} "
            "(only HuBERT's 50 Hz CNN, kernels 10,3,3,3,3,2,2, is known): give its HuBERT config (config.json)")
    norms = [f"{_HUB}feature_extractor.conv_layers.{i}.layer_norm.weight" in state for i in range(n_conv)]
    if norms == [True] + [False] * (n_conv - 1):
        norm = "group"
    elif all(norms):
        norm = "layer"
    else:
        raise CheckpointError(f"CNN normalisation layers on layers {[i for i, x in enumerate(norms) if x]}: "
                              "neither HuBERT's group nor its layer layout; give its HuBERT config (config.json)")
    hidden, conv_out = shape(f"{_HUB}feature_projection.projection.weight")
    if conv_out != convs[-1][0]:
        raise CheckpointError(f"feature projection reads {conv_out} channels but the CNN gives {convs[-1][0]}")
    if hidden % 64:
        raise CheckpointError(
            f"cannot infer the number of attention heads of a {hidden}-wide HuBERT (not a multiple of "
            "64, the width of hubert-base's and -large's heads): give its HuBERT config (config.json)")
    layers = _count(state, re.escape(_HUB) + r"encoder\.layers\.(\d+)\.attention\.q_proj\.weight$")
    ffn = shape(f"{_HUB}encoder.layers.0.feed_forward.intermediate_dense.weight")[0]
    pos_v = _HUB + "encoder.pos_conv_embed.conv.parametrizations.weight.original1"
    pos = shape(pos_v)
    vocab = shape("E_aud.lm_head.weight")[0]
    cfg = HubertConfig(
        hidden_size=hidden, num_hidden_layers=layers, num_attention_heads=hidden // 64, intermediate_size=ffn,
        conv_dim=[c[0] for c in convs], conv_kernel=kernels, conv_stride=[5, 2, 2, 2, 2, 2, 2],
        conv_bias=f"{_HUB}feature_extractor.conv_layers.0.conv.bias" in state,
        feat_extract_norm=norm, do_stable_layer_norm=norm == "layer",
        feat_proj_layer_norm=f"{_HUB}feature_projection.layer_norm.weight" in state,
        num_conv_pos_embeddings=pos[2], num_conv_pos_embedding_groups=hidden // pos[1],
        vocab_size=vocab)
    if f"{_HUB}masked_spec_embed" not in state:
        cfg.mask_time_prob = 0.0
    return cfg.to_dict()


def _rename(key: str) -> str | None:
    for old, new in _OLD_WEIGHT_NORM.items():
        if key.startswith(_HUB + "encoder.pos_conv_embed.conv") and key.endswith(old):
            key = key[: -len(old)] + new
    for old, new in RENAMES:
        if key.startswith(old):
            return new + key[len(old):]
    return None


def _period_of(pe: torch.Tensor, channels: int, expected: int, path: Path) -> int:
    """Check ``PPE.pe`` (1, rows, c) against this build's periodic code; returns the period."""
    import torch

    from memorytalker.model.decoder import PeriodicPositionalEncoding

    table = pe.reshape(-1, pe.shape[-1]).float()
    if table.shape[1] != channels:
        raise CheckpointError(f"{path}: PPE.pe has {table.shape[1]} channels, the decoder {channels}")
    code = PeriodicPositionalEncoding(channels, expected).table(table.shape[0])
    err = float((table - code).abs().max())
    if err > 1e-5:
        for period in range(1, table.shape[0]):  # name the period the table has, if any
            if torch.allclose(table, PeriodicPositionalEncoding(channels, period).table(table.shape[0]), atol=1e-5):
                raise CheckpointError(
                    f"{path}: PPE.pe has period {period}, but this dataset uses {expected} "
                    f"(a checkpoint of the other dataset? check the dataset it was trained on)")
        raise CheckpointError(f"{path}: PPE.pe is not the periodic sinusoidal code (max deviation {err:.3g})")
    return expected


def release_model(state: Mapping[str, Any], dataset: str, *, stage: str | int = "auto",
                  hubert_config: dict[str, Any] | None = None, path: Path | None = None) -> tuple[MemoryTalker, int]:
    """``(model, stage)``: a MemoryTalker of variant "release" holding the weights of a release
    state dict (built on the meta device and assigned the tensors: no random initialisation)."""
    import torch

    from memorytalker.model import MemoryTalker
    from memorytalker.model.speech import clean_hubert_config

    path = Path(path or "checkpoint")
    if dataset not in RELEASE_DATASETS:
        raise MemoryTalkerError(f"the dataset must be one of {', '.join(RELEASE_DATASETS)}, got {dataset!r}")
    old = sorted(k for k in state if any(m in k for m in OLD_LAYOUT_MARKERS))
    if old:
        raise CheckpointError(
            f"{path}: this checkpoint uses the older naming of the release's compiled stage-2 code "
            f"({_fmt_keys(old, 3)}): that layout is not supported; use a checkpoint written by the "
            "public source (models/MemoryTalker_1stage.py / _2stage.py, commit d51faf3)")
    if not any(k.startswith(_HUB) for k in state):
        raise CheckpointError(f"{path}: no E_aud.hubert.* keys: not a MemoryTalker release checkpoint "
                              f"(keys: {_fmt_keys(state, 5)})")
    has_style = any(k.startswith("style_encoder.") for k in state)
    found = 2 if has_style else 1
    if stage not in ("auto", 1, 2, "1", "2"):
        raise MemoryTalkerError(f"the stage must be auto, 1 or 2, got {stage!r}")
    want = found if stage == "auto" else int(stage)
    if want != found:
        what = ("has style_encoder.* keys (a stage-2 model)" if has_style
                else "has no style_encoder.* keys (a stage-1 model)")
        raise CheckpointError(f"{path}: stage {want} given, but the checkpoint {what}")

    def shape(key: str) -> tuple[int, ...]:
        if key not in state:
            raise CheckpointError(f"{path}: missing key {key}")
        return tuple(state[key].shape)

    out_dim, channels = shape("output_proj.weight")
    if out_dim % 3:
        raise CheckpointError(f"{path}: output_proj.weight has {out_dim} rows, not 3 x vertices")
    n_slots = shape("memory_net.M_m")[0]
    hub = clean_hubert_config(hubert_config if hubert_config is not None else infer_hubert_config(state))
    timing = timing_for(dataset)
    if has_style:
        a = "style_encoder.audio_encoder."
        bank = _count(state, re.escape(a) + r"conv_bank\.(\d+)\.weight$")
        c_bank, n_mels, _ = shape(a + "conv_bank.0.weight")
        style = StyleEncoderConfig(
            n_mels=n_mels, bank_size=bank, bank_channels=c_bank, channels=shape(a + "in_conv_layer.weight")[0],
            n_conv_blocks=_count(state, re.escape(a) + r"first_conv_layers\.(\d+)\.weight$"),
            n_dense_blocks=_count(state, re.escape(a) + r"first_dense_layers\.(\d+)\.weight$"),
            embedding=shape(a + "output_layer.weight")[0], kernel=shape(a + "first_conv_layers.0.weight")[2],
            projection=shape("style_encoder.style_mlp.0.weight")[0])
    else:  # the release's SpeakerEncoder sizes (weights made an exact identity below)
        style = StyleEncoderConfig(bank_channels=128, channels=128, kernel=5, embedding=256, projection=n_slots)
    cfg = ModelConfig(
        n_vertices=out_dim // 3, variant="release", n_slots=n_slots, channels=channels,
        kappa=RELEASE_KAPPA, key_kappa=None, heads=RELEASE_DECODER_HEADS,
        layers=_count(state, r"D_m\.layers\.(\d+)\.linear1\.weight$"), ffn=shape("D_m.layers.0.linear1.weight")[0],
        dropout=0.1, fps=float(timing["fps"]), period=int(timing["period"]),
        frames_per_content=int(timing["frames_per_content"]), teacher_forcing=True, head="motion",
        ppe_dropout=0.1, motion_bias="E_m.bias" in state,
        backbone=BackboneConfig(name="hubert", hidden_dim=int(hub["hidden_size"]), hubert=hub),
        style=style)
    try:
        with torch.device("meta"):
            model = MemoryTalker(cfg)
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as err:
        raise CheckpointError(f"{path}: the HuBERT config does not build "
                              f"({type(err).__name__}: {' '.join(str(err).split())[:200]})") from None
    shape("PPE.pe")
    _period_of(state["PPE.pe"], channels, cfg.period, path)

    mapped: dict[str, Any] = {}
    unknown = []
    for k, v in state.items():
        if k in CHECKED_ONLY:
            continue
        new = _rename(k)
        if new is None:
            unknown.append(k)
        else:
            mapped[new] = v
    expected = model.state_dict()
    if not has_style:  # no style encoder in a stage-1 release model: zeros, then the identity below
        for k, v in expected.items():
            if k.startswith(("style_encoder.", "scale_head.", "style_projection.")):
                mapped[k] = torch.zeros(v.shape, dtype=v.dtype)
    back = {new: k for k in state if (new := _rename(k)) is not None}
    missing = sorted(k for k in expected if k not in mapped)
    unexpected = sorted(unknown + [back[k] for k in mapped if k not in expected])
    wrong = [f"{back.get(k, k)}: checkpoint {tuple(mapped[k].shape)} vs model {tuple(v.shape)}"
             for k, v in expected.items() if k in mapped and tuple(mapped[k].shape) != tuple(v.shape)]
    problems = []
    if missing:
        problems.append("missing " + _fmt_keys(_release_names(missing)))
    if unexpected:
        problems.append("unexpected " + _fmt_keys(unexpected))
    if wrong:
        problems.append("shape mismatch " + "; ".join(wrong[:6]))
    if problems:
        raise CheckpointError(f"{path}: does not fit a release {dataset} stage-{found} model: " + "; ".join(problems))

    mapped = checked_weights(mapped, expected, path, names=back)   # NaN, integer weights refused
    with torch.no_grad():
        model.load_state_dict(mapped, strict=True, assign=True)
    if not has_style:
        model.set_identity_style()
    return model.eval(), found


def release_state_dict(model: MemoryTalker) -> dict[str, Any]:
    """The state dict of a release-variant model under the release's names (the inverse of
    the import, ``PPE.pe`` included), as ``torch.save(model.state_dict())`` of the release
    would hold it. Used by the benchmark to make a full-size release checkpoint."""
    if model.cfg.variant != "release":
        raise MemoryTalkerError("release_state_dict: the model is not of variant 'release'")
    rows = model.cfg.period * (600 // model.cfg.period + 1)
    out = OrderedDict()
    for k, v in zip(_release_names(list(model.state_dict())), model.state_dict().values(), strict=True):
        out[k] = v.detach().clone()
    out["PPE.pe"] = model.ppe.table(rows)[None].clone()
    return out


def _release_names(keys: list[str]) -> list[str]:
    """Project keys -> the release's names (for messages about missing keys)."""
    out = []
    longest_first = sorted(RENAMES, key=lambda r: -len(r[1]))  # "style_encoder.to_slots." before "style_encoder."
    for k in keys:
        for old, new in longest_first:
            if k.startswith(new):
                k = old + k[len(new):]
                break
        out.append(k)
    return out


def _checked_hubert_config(cfg: dict[str, Any], name: str) -> dict[str, Any]:
    """``cfg`` completed with transformers' defaults (``HubertConfig(**cfg).to_dict()``);
    CheckpointError naming ``name`` for a value of the wrong type or out of range."""
    from transformers import HubertConfig

    try:
        full = HubertConfig(**cfg).to_dict()
        for key in ("hidden_size", "num_hidden_layers", "num_attention_heads", "intermediate_size",
                    "num_conv_pos_embeddings", "num_conv_pos_embedding_groups", "vocab_size"):
            value = full.get(key)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{key} = {value!r}: expected an integer >= 1")
        convs = [list(full.get(k) or []) for k in ("conv_dim", "conv_kernel", "conv_stride")]
        if not all(isinstance(x, int) and not isinstance(x, bool) and x >= 1 for c in convs for x in c) \
                or len({len(c) for c in convs}) != 1 or not convs[0]:
            raise ValueError("conv_dim, conv_kernel and conv_stride must be lists of integers >= 1 "
                             "of one length")
    except Exception as err:  # noqa: BLE001 - transformers raises TypeError/ValueError/KeyError...
        raise CheckpointError(f"HuBERT config {name}: not a usable HuBERT config "
                              f"({type(err).__name__}: {' '.join(str(err).split())[:200]})") from None
    return full


def import_release(src: str | Path, out: str | Path, *, dataset: str, template: np.ndarray,
                   triangles: np.ndarray | None = None, stage: str | int = "auto",
                   hubert_config: str | Path | dict[str, Any] | None = None,
                   template_name: str = "template") -> ImportReport:
    """Convert the release checkpoint ``src`` into the project checkpoint ``out``.

    Args:
        template: (V, 3) float32 neutral face of the subject (metres), V must match the model.
        triangles: optional (F, 3) int32 faces for rendering.
        hubert_config: a transformers HubertConfig (dict or JSON file); None: inferred.
    Returns:
        an :class:`ImportReport`. ``out`` is written atomically; nothing is written on error.
    """
    src = Path(src)
    hub_cfg, hub_label = None, "inferred from shapes"
    if isinstance(hubert_config, (str, Path)):
        p = check_input_file(hubert_config, CheckpointError, "HuBERT config")
        if p.is_dir():
            raise CheckpointError(f"HuBERT config {p}: is a folder; give its config.json")
        try:
            hub_cfg = json.loads(p.read_text())
        except FileNotFoundError:
            raise CheckpointError(f"HuBERT config {p}: no such file") from None
        except (OSError, ValueError) as err:
            raise CheckpointError(f"HuBERT config {p}: not a JSON HuBERT config ({err})") from None
        if not isinstance(hub_cfg, dict) or hub_cfg.get("model_type", "hubert") != "hubert":
            raise CheckpointError(f"HuBERT config {p}: not a HuBERT config (model_type must be 'hubert')")
        hub_label = str(p)
    elif isinstance(hubert_config, dict):
        hub_cfg, hub_label = hubert_config, "given"
    if hub_cfg is not None:
        hub_cfg = _checked_hubert_config(hub_cfg, hub_label)
    state = read_release_state_dict(src)
    model, stage_found = release_model(state, dataset, stage=stage, hubert_config=hub_cfg, path=src)
    tpl = np.asarray(template, dtype=np.float32)
    if tpl.shape != (model.cfg.n_vertices, 3):
        raise TemplateError(f"{template_name}: template has shape {tpl.shape}, but the checkpoint animates "
                            f"({model.cfg.n_vertices}, 3) vertices")
    if not np.all(np.isfinite(tpl)):
        raise TemplateError(f"{template_name}: template has NaN or infinite coordinates")
    report = ImportReport(Path(out), stage_found, dataset, model.cfg.n_vertices, hub_label, len(state),
                          int(sum(v.numel() for v in state.values())))
    info = {"stage": stage_found, "note": "imported from the authors' release code",
            "source": {"format": "memorytalker-release", "file": src.name, "sha256": sha256_file(src),
                       "dataset": dataset, "hubert_config": hub_label, "template": template_name,
                       "tensors": report.n_tensors, "values": report.n_values,
                       "style": "release style encoder" if stage_found == 2 else
                                "none in the release (stage 1): identity style weights (w_s = 1)"}}
    save_checkpoint(out, model, tpl, triangles, info)
    return report


def import_release_cached(src: str | Path, *, dataset: str, template: str | Path, stage: str | int = "auto",
                          hubert_config: str | Path | None = None) -> Path:
    """:func:`import_release` into the user cache (:func:`memorytalker.paths.imported_checkpoint`),
    keyed by the bytes of ``src``, the dataset, the template file's vertices and faces, the
    stage and the HuBERT config; an earlier conversion with the same key is reused.
    ``template`` is a template file spec (``T.npy``, ``templates.pkl:SUBJECT``, ``.obj``/``.ply``).
    Returns the checkpoint path."""
    src = check_input_file(src, CheckpointError, "release checkpoint")
    if not src.is_file():
        raise CheckpointError(f"{src}: no such file")
    vertices, triangles = load_template_mesh(template)
    n_v = release_vertex_count(src)          # before any slow step: a template that cannot fit
    if n_v is not None and vertices.shape[0] != n_v:
        raise TemplateError(f"{template}: template has {vertices.shape[0]} vertices, but {src.name} "
                            f"animates {n_v}; give the template of the mesh it was trained on")
    h = hashlib.sha256()
    h.update(sha256_file(src).encode())
    h.update(f"|{dataset}|{stage}|".encode())
    h.update(vertices.tobytes())
    if triangles is not None:
        h.update(triangles.tobytes())
    if hubert_config is not None:
        h.update(Path(hubert_config).read_bytes() if Path(hubert_config).is_file() else str(hubert_config).encode())
    out = imported_checkpoint(src.stem, h.hexdigest())
    if out.is_file():
        log.info("%s: using the earlier conversion %s", src, out)
        return out
    import_release(src, out, dataset=dataset, template=vertices, triangles=triangles, stage=stage,
                   hubert_config=hubert_config, template_name=str(template))
    return out


def guess_dataset(src: str | Path) -> str | None:
    """"vocaset" / "biwi" from the rows of ``PPE.pe`` (630 / 625), None when it cannot tell.

    Memory-maps the file (``weights_only``), so only that buffer is read."""
    import torch

    if special_file_kind(src) is not None:
        return None
    try:
        state = torch.load(src, map_location="cpu", weights_only=True, mmap=True)
    except Exception:  # noqa: BLE001 - an unreadable file: the import will say why
        return None
    if isinstance(state, Mapping) and "PPE.pe" not in state:
        state = next((state[k] for k in ("state_dict", "model", "model_state_dict")
                      if isinstance(state.get(k), Mapping)), state)
    pe = state.get("PPE.pe") if isinstance(state, Mapping) else None
    if pe is None:
        return None
    rows = int(pe.reshape(-1, pe.shape[-1]).shape[0])
    for dataset in RELEASE_DATASETS:
        period = int(timing_for(dataset)["period"])
        if rows == period * (600 // period + 1):
            return dataset
    return None


def run_import(args: argparse.Namespace) -> int:
    if not str(args.output).endswith(".safetensors"):
        raise MemoryTalkerError(f"-o {args.output}: the output must be a .safetensors checkpoint")
    check_output_path(args.output)       # before the conversion: a bad path fails at once
    vertices, triangles = load_template_mesh(args.template)
    rep = import_release(args.checkpoint, args.output, dataset=args.dataset, template=vertices,
                         triangles=triangles, stage=args.stage, hubert_config=args.hubert_config,
                         template_name=str(args.template))
    print(f"{args.checkpoint}: release stage-{rep.stage} {rep.dataset} model, {rep.n_vertices} vertices, "
          f"{rep.n_tensors} tensors ({rep.n_values:,} values), HuBERT {rep.hubert}"
          f"{'' if triangles is not None else '; no faces in the template (mesh renders need an .obj/.ply template)'}"
          f" -> {rep.path}")
    return 0
