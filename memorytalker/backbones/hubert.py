"""HuBERT content backbone: transformers ``HubertModel`` / ``HubertForCTC`` from a local folder.

The folder must hold ``config.json`` (``model_type: "hubert"``) and the weights
(``model.safetensors`` or ``pytorch_model.bin``, possibly sharded); nothing is downloaded
(``local_files_only=True``). If ``config.architectures`` names ``HubertForCTC`` the CTC head is
loaded too: ``ctc_logits(wav)`` gives (T50, V) and ``ctc_vocab`` the V tokens (from
``vocab.json`` when present). ``preprocessor_config.json``'s ``do_normalize`` (zero mean,
unit variance over the whole clip) is honoured.

The CNN feature encoder is always frozen; the transformer is frozen unless ``finetune``.
Long clips run in overlapping windows aligned to the CNN's stride, cross-faded by
:func:`memorytalker.backbones.base.run_chunked`; window k's frame j is exactly global frame
``start_k + j`` as far as the CNN is concerned (same samples), only the transformer's context
differs.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor, nn

from memorytalker.backbones.base import ContentBackbone, as_waveform, run_chunked
from memorytalker.errors import BackboneError
from memorytalker.media.audio import SAMPLE_RATE, normalise_waveform
from memorytalker.utils.files import sha256_file

if TYPE_CHECKING:  # pragma: no cover
    from transformers import HubertModel

# transformers is imported in HubertBackbone.__init__ only: memorytalker.model.speech imports
# this module for the CNN's frame rules, and a whisper-backbone model never loads transformers.

log = logging.getLogger(__name__)

WEIGHT_FILES = ("model.safetensors", "pytorch_model.bin")
INDEX_FILES = ("model.safetensors.index.json", "pytorch_model.bin.index.json")


def _weights_sha256(folder: Path) -> str:
    """sha256 of the single weights file, or of the sorted shards' hashes joined by newlines."""
    for name in WEIGHT_FILES:
        if (folder / name).is_file():
            return sha256_file(folder / name)
    for name in INDEX_FILES:
        idx = folder / name
        if idx.is_file():
            try:
                shards = sorted(set(json.loads(idx.read_text())["weight_map"].values()))
            except (ValueError, KeyError) as err:
                raise BackboneError(f"{idx}: unreadable weights index ({err})") from None

            h = hashlib.sha256()
            for s in shards:
                if not (folder / s).is_file():
                    raise BackboneError(f"{folder}: weights shard {s} listed in {name} is missing")
                h.update((sha256_file(folder / s) + "\n").encode())
            return h.hexdigest()
    raise BackboneError(
        f"{folder}: no HuBERT weights found (expected one of {', '.join(WEIGHT_FILES + INDEX_FILES)})"
    )


def cnn_receptive_field(kernels, strides) -> int:
    """Samples one frame of a (kernels, strides) conv stack sees (400 for HuBERT's 50 Hz CNN)."""
    return 1 + sum((int(k) - 1) * int(np.prod([int(s) for s in strides[:i]])) for i, k in enumerate(kernels))


def cnn_frames(kernels, strides, num_samples: int) -> int:
    """Output frames of the conv stack for ``num_samples`` samples: ``n -> (n - k) // s + 1`` per layer."""
    n = int(num_samples)
    for k, s in zip(kernels, strides, strict=False):
        n = (n - int(k)) // int(s) + 1
    return n


def group_norm_stats(conv: Any, norm: Any, x: torch.Tensor, block: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Whole-clip mean and variance (C,) of ``norm`` (a GroupNorm) over the output of ``conv``
    (the CNN's first layer) on the waveform ``x`` (N,), in float64.

    The conv runs ``block`` output frames at a time (its output frames are exact for blocks
    aligned to its stride), so memory stays bounded for 10-minute clips.
    """
    k, st = conv.kernel_size[0], conv.stride[0]
    n_out = (x.shape[0] - k) // st + 1
    c = conv.out_channels
    s1 = torch.zeros(c, dtype=torch.float64)
    s2 = torch.zeros(c, dtype=torch.float64)
    for a in range(0, n_out, block):
        b = min(a + block, n_out)
        y = conv(x[None, None, a * st : (b - 1) * st + k])[0].to(torch.float64)  # (C, b - a)
        s1 += y.sum(dim=1)
        s2 += (y * y).sum(dim=1)
    g = norm.num_groups
    s1 = s1.view(g, -1).sum(dim=1)
    s2 = s2.view(g, -1).sum(dim=1)
    count = n_out * (c // g)
    mean = s1 / count
    var = (s2 / count - mean * mean).clamp_(min=0.0)
    rep = c // g
    return mean.repeat_interleave(rep).float(), var.repeat_interleave(rep).float()


def _fixed_group_norm(norm: Any, mean: torch.Tensor, var: torch.Tensor) -> Any:
    """A stand-in for ``norm`` (nn.GroupNorm over (B, C, T)) using given per-channel stats."""
    class FixedGroupNorm(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.inner = norm
            self.mean = mean.view(1, -1, 1)
            self.std = (var + norm.eps).sqrt().view(1, -1, 1)

        def forward(self, h):
            y = (h - self.mean) / self.std
            if norm.affine:
                y = y * norm.weight.view(1, -1, 1) + norm.bias.view(1, -1, 1)
            return y

    return FixedGroupNorm()


class HubertBackbone(ContentBackbone):
    """HuBERT hidden states (T50, hidden_size) from a local transformers checkpoint folder.

    ``layer``: index into transformers' ``hidden_states`` (0 = input of the first transformer
    layer, ``num_hidden_layers`` = last); None = ``last_hidden_state``.
    """

    name = "hubert"

    def __init__(
        self,
        path: str | Path,
        sha256: str | None = None,
        *,
        layer: int | None = None,
        finetune: bool = False,
        chunk_seconds: float = 20.0,
        overlap_seconds: float = 4.0,
    ) -> None:
        folder = Path(path).expanduser()
        if not folder.is_dir():
            raise BackboneError(f"HuBERT backbone folder not found: {folder}")
        cfg_file = folder / "config.json"
        if not cfg_file.is_file():
            raise BackboneError(f"{folder}: no config.json (a transformers HuBERT checkpoint folder is needed)")
        try:
            raw = json.loads(cfg_file.read_text())
        except ValueError as err:
            raise BackboneError(f"{cfg_file}: not valid JSON ({err})") from None
        if raw.get("model_type") != "hubert":
            raise BackboneError(f"{cfg_file}: model_type is {raw.get('model_type')!r}, expected 'hubert'")
        measured = _weights_sha256(folder)
        if sha256 is not None and measured.lower() != sha256.lower():
            raise BackboneError(
                f"{folder}: sha256 mismatch for the HuBERT weights: expected {sha256}, found {measured}"
            )
        from transformers import HubertConfig, HubertForCTC, HubertModel

        try:
            config = HubertConfig.from_pretrained(str(folder), local_files_only=True)
        except Exception as err:  # noqa: BLE001 - transformers raises many types
            raise BackboneError(f"{cfg_file}: not a usable HuBERT config ({err})") from None
        self.has_ctc = any("ForCTC" in a for a in (config.architectures or []))
        cls = HubertForCTC if self.has_ctc else HubertModel
        try:
            model = cls.from_pretrained(str(folder), config=config, local_files_only=True)
        except Exception as err:  # noqa: BLE001
            raise BackboneError(f"{folder}: cannot load {cls.__name__} weights ({err})") from None
        self.module = model
        self.encoder: HubertModel = model.hubert if isinstance(model, HubertForCTC) else model
        self.path = folder
        self.sha256 = measured
        self.hidden_dim = int(config.hidden_size)
        self.finetune = bool(finetune)
        n_layers = int(config.num_hidden_layers)
        if layer is not None:
            if not -n_layers - 1 <= layer <= n_layers:
                raise BackboneError(f"backbone.layer={layer} out of range for this HuBERT (0..{n_layers})")
            layer = layer % (n_layers + 1)
        self.layer = layer

        kernels = [int(k) for k in config.conv_kernel]
        strides = [int(s) for s in config.conv_stride]
        self.kernels, self.strides = kernels, strides
        self.stride = int(np.prod(strides))
        self.receptive = cnn_receptive_field(kernels, strides)
        self.rate = SAMPLE_RATE / self.stride
        if abs(self.rate - 50.0) > 1e-6:
            log.warning("HuBERT at %s runs at %.2f Hz, not 50 Hz", folder, self.rate)
        self.chunk_frames = max(8, int(round(chunk_seconds * self.rate)))
        self.overlap_frames = int(round(overlap_seconds * self.rate))

        self.do_normalize = False
        pre = folder / "preprocessor_config.json"
        if pre.is_file():
            try:
                self.do_normalize = bool(json.loads(pre.read_text()).get("do_normalize", False))
            except ValueError:
                log.warning("%s: unreadable, assuming do_normalize=False", pre)
        self.ctc_vocab: list[str] | None = None
        if self.has_ctc:
            vocab_file = folder / "vocab.json"
            if vocab_file.is_file():
                vocab = json.loads(vocab_file.read_text())
                self.ctc_vocab = [t for t, _ in sorted(vocab.items(), key=lambda kv: kv[1])]
            else:
                self.ctc_vocab = [f"<{i}>" for i in range(int(config.vocab_size))]

        self.module.requires_grad_(self.finetune)
        for p in self.encoder.feature_extractor.parameters():  # CNN front end: always frozen
            p.requires_grad_(False)
        self.module.train(False)
        self._torch = torch
        log.info("HuBERT %s from %s (%d params, ctc=%s)", cls.__name__, folder, self.num_parameters(), self.has_ctc)

    # ------------------------------------------------------------------ helpers
    def num_frames(self, num_samples: int) -> int:
        """Frames the CNN makes from ``num_samples`` samples (input padded to its receptive field)."""
        return cnn_frames(self.kernels, self.strides, max(int(num_samples), self.receptive))

    def _prepare(self, wav: np.ndarray) -> np.ndarray:
        if self.do_normalize:
            wav = normalise_waveform(wav)
        if wav.shape[0] < self.receptive:
            wav = np.pad(wav, (0, self.receptive - wav.shape[0]))
        return wav.astype(np.float32, copy=False)

    def _run(self, x: torch.Tensor, layer: int | None, logits: bool) -> torch.Tensor:
        """(B, n) -> (B, T, d) hidden states (or (B, T, V) CTC logits)."""
        want_all = layer is not None and not logits
        out = self.encoder(x, output_hidden_states=want_all, return_dict=True)
        h = out.hidden_states[layer] if want_all else out.last_hidden_state
        if logits:
            h = self.module.lm_head(self.module.dropout(h))
        return h

    def _chunked(self, wav: np.ndarray, *, logits: bool) -> torch.Tensor:
        torch = self._torch
        wav = self._prepare(wav)
        x = torch.from_numpy(wav)
        total = self.num_frames(wav.shape[0])

        def encode(s: int, e: int) -> Tensor:
            a = s * self.stride
            # the last window takes every remaining sample, so a single window is exactly
            # one plain transformers call
            b = x.shape[0] if e == total else min((e - 1) * self.stride + self.receptive, x.shape[0])
            return self._run(x[None, a:b], self.layer, logits)[0, : e - s]

        if total <= self.chunk_frames:
            return encode(0, total)
        layer0 = self.encoder.feature_extractor.conv_layers[0]
        norm = getattr(layer0, "layer_norm", None)
        if not isinstance(norm, torch.nn.GroupNorm):
            return run_chunked(total, self.chunk_frames, self.overlap_frames, encode)
        # HuBERT-base style: the first conv's GroupNorm normalises over the whole input in
        # time; give every window the whole clip's statistics so its CNN features equal the
        # single pass's exactly (only the transformer's context then differs).
        mean, var = group_norm_stats(layer0.conv, norm, x, block=32_000)  # 10 s of audio per block
        layer0.layer_norm = _fixed_group_norm(norm, mean, var)
        try:
            return run_chunked(total, self.chunk_frames, self.overlap_frames, encode)
        finally:
            layer0.layer_norm = norm

    # ------------------------------------------------------------------ API
    def _hidden_states(self, wav: np.ndarray) -> torch.Tensor:
        return self._chunked(wav, logits=False)

    def ctc_logits(self, wav: np.ndarray) -> torch.Tensor:
        """CTC logits (T50, V) over ``ctc_vocab`` (only for a folder with a CTC head)."""
        if not self.has_ctc:
            raise BackboneError(f"{self.path}: this HuBERT has no CTC head (config.architectures)")
        arr = as_waveform(wav)
        if self.finetune:
            return self._chunked(arr, logits=True)
        with torch.inference_mode():
            return self._chunked(arr, logits=True)

    def forward_train(self, wav_batch: torch.Tensor, attention_mask: torch.Tensor | None = None) -> torch.Tensor:
        """Batched, differentiable pass for fine-tuning: (B, N) float32 16 kHz -> (B, T50, d).

        Items are zero-padded to N by the caller; ``attention_mask`` (B, N) is passed on only
        for configs with ``feat_extract_norm == "layer"`` (transformers' advice for HuBERT).
        The caller sets ``module.train()``/``eval()``; the CNN stays frozen either way.
        """
        torch = self._torch
        x = torch.as_tensor(wav_batch, dtype=torch.float32)
        if self.do_normalize:
            x = (x - x.mean(dim=-1, keepdim=True)) / torch.sqrt(x.var(dim=-1, keepdim=True, unbiased=False) + 1e-7)
        if x.shape[-1] < self.receptive:
            x = torch.nn.functional.pad(x, (0, self.receptive - x.shape[-1]))
        kwargs: dict[str, Any] = {}
        if attention_mask is not None and getattr(self.encoder.config, "feat_extract_norm", "group") == "layer":
            kwargs["attention_mask"] = attention_mask
        want_all = self.layer is not None
        out = self.encoder(x, output_hidden_states=want_all, return_dict=True, **kwargs)
        return out.hidden_states[self.layer] if want_all else out.last_hidden_state

    def describe(self) -> dict[str, Any]:
        d = super().describe()
        d.update(path=str(self.path), ctc=self.has_ctc, vocab_size=len(self.ctc_vocab) if self.ctc_vocab else None)
        return d
