"""What the model reads from a clip: content features at the mesh rate and the style encoder's mel.

One function per variant's rules, used by the inference engine and by the training feature
cache, so that training and inference always see the same inputs:

* compact: backbone hidden states (T50, d) resampled to ``T * k`` frames
  (:func:`memorytalker.backbones.to_frames`), ``T = round(N / 16000 * fps)``; the slaney
  log-mel of the waveform as it is (:func:`memorytalker.media.audio.log_mel`).
* release: the waveform normalised over the whole clip
  (:func:`memorytalker.media.audio.normalise_waveform`); the model's own HuBERT CNN features
  (T50, C) under the release's frame rule (:func:`memorytalker.model.speech.frame_rule`),
  ``T = int(T50 / 50 * fps)``; the release's HTK log-mel of the *normalised* waveform
  (:func:`memorytalker.media.audio.release_log_mel`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from memorytalker.backbones.base import ContentBackbone, frames_ready, to_frames
from memorytalker.config import ModelConfig
from memorytalker.errors import AudioError, MemoryTalkerError
from memorytalker.media.audio import SAMPLE_RATE, log_mel, n_frames_for, normalise_waveform, release_log_mel

if TYPE_CHECKING:  # pragma: no cover
    import torch

# torch and memorytalker.model.speech (torch, HuBERT) are imported in the functions that use
# them: memorytalker.model.inference imports this module at its top and stays torch-free.


@dataclass(frozen=True)
class ClipInputs:
    hidden: Any        # (T*k, d) torch float32: content features at k x the mesh fps
    mel: Any           # (F, 80) torch float32 dB at 100 Hz: the style encoder's input
    n_frames: int      # T mesh frames
    total_frames: int | None = None   # the whole clip's T, when these are its first frames
    mel_complete: bool = True         # False: ``mel`` is that of the first frames' audio


def clip_inputs(cfg: ModelConfig, backbone: ContentBackbone, wav: np.ndarray, n_frames: int | None = None,
                precision: str = "float32") -> ClipInputs:
    """Content features and mel of one checked 16 kHz waveform (N,) float32 for model ``cfg``.

    ``n_frames`` forces the mesh frame count (a ground-truth sequence's length); by default
    it follows the variant's rule. Runs the backbone under ``torch.inference_mode``;
    ``precision="bfloat16"`` runs the release variant's HuBERT CNN under bfloat16 autocast
    (the mel and the returned features stay float32).
    Raises AudioError for a clip too short to give one frame.
    """
    import torch

    k = cfg.frames_per_content
    if cfg.variant == "release":
        from memorytalker.model.speech import frame_rule, release_frame_count

        x = normalise_waveform(wav)
        with torch.inference_mode(), autocast(backbone_device(backbone), precision):
            cnn = backbone.hidden_states(x).float()
        if n_frames is None:
            n_frames = release_frame_count(cnn.shape[0], cfg.fps)
        if n_frames < 1:
            raise AudioError(f"audio of {wav.size / 16000:.3f} s gives no mesh frame at {cfg.fps:g} fps "
                             "under the release's frame rule")
        with torch.inference_mode():
            hidden = frame_rule(cnn[None], n_frames, k)[0]
            mel = release_log_mel(torch.from_numpy(x))
        return ClipInputs(hidden, mel, int(n_frames))

    if n_frames is None:
        n_frames = n_frames_for(wav.size, cfg.fps)
    with torch.inference_mode():
        hidden = to_frames(backbone.hidden_states(wav), n_frames * k)
    return ClipInputs(hidden, torch.from_numpy(log_mel(wav)), int(n_frames))


def backbone_device(backbone: ContentBackbone) -> str:
    """"cpu" or "cuda": where a backbone's module runs."""
    try:
        return next(backbone.module.parameters()).device.type
    except (AttributeError, StopIteration):
        return "cpu"


def autocast(device_type: str, precision: str) -> contextlib.AbstractContextManager[object]:
    """``torch.autocast`` to bfloat16 for ``precision="bfloat16"``, else a no-op context."""
    import torch

    if precision == "float32":
        return contextlib.nullcontext()
    if precision != "bfloat16":
        raise MemoryTalkerError(f"precision {precision!r}: choose float32 or bfloat16")
    return torch.autocast(device_type, dtype=torch.bfloat16)


def require_compact(cfg: ModelConfig, what: str) -> None:
    """MemoryTalkerError unless ``cfg`` is a compact-variant model."""
    if cfg.variant == "release":
        raise MemoryTalkerError(f"{what} needs a compact-variant checkpoint; this one is the "
                                "release variant (its waveform is normalised over the whole clip)")


def stream_window_hidden(cfg: ModelConfig, backbone: ContentBackbone, wav: np.ndarray,
                         state: dict[str, Any]) -> torch.Tensor:
    """Backbone states (T50, d) of one look-back window of a live stream (compact variant:
    :meth:`ContentBackbone.stream_window`; ``state`` is one dict per stream)."""
    require_compact(cfg, "live streaming")
    return backbone.stream_window(wav, state)


def style_mel(cfg: ModelConfig, wav: np.ndarray) -> torch.Tensor:
    """The style encoder's input (F, 80) torch float32 for a stretch of a live stream."""
    import torch

    require_compact(cfg, "live streaming")
    return torch.from_numpy(log_mel(wav))


def clip_inputs_progressive(cfg: ModelConfig, backbone: ContentBackbone, wav: np.ndarray, n_frames: int | None = None,
                            precision: str = "float32") -> Iterator[ClipInputs]:
    """:func:`clip_inputs` in steps, so that a long clip's first frames are there early.

    Yields the inputs of the first frames of the clip (``total_frames`` = the whole clip's T,
    ``hidden`` exactly the first rows of the whole clip's), growing one backbone window at a
    time; the first step's ``mel`` is that of the audio so far (``mel_complete`` False, a
    preview of the style), later ones the whole clip's. The last yield is :func:`clip_inputs`
    itself. The release variant (and a backbone that encodes in one step) yields only that.
    """
    import torch

    if cfg.variant == "release" or n_frames is not None:
        yield clip_inputs(cfg, backbone, wav, n_frames, precision)
        return

    k = cfg.frames_per_content
    n = n_frames_for(wav.size, cfg.fps)
    mel = None
    for ready, total, hidden in backbone.hidden_states_progressive(wav):
        if ready >= total:
            with torch.inference_mode():
                full = to_frames(hidden, n * k)
            yield ClipInputs(full, torch.from_numpy(log_mel(wav)) if mel is None else mel, int(n))
            return
        m = frames_ready(ready, total, n * k) // k
        if m < 1:
            continue
        with torch.inference_mode():
            part = to_frames(hidden, n * k, t_in=total, limit=m * k)
        if mel is None:
            samples = min(wav.size, int(round(m / cfg.fps * SAMPLE_RATE)))
            yield ClipInputs(part, torch.from_numpy(log_mel(wav[:samples])), m, n, mel_complete=False)
            mel = torch.from_numpy(log_mel(wav))
        else:
            yield ClipInputs(part, mel, m, n)
