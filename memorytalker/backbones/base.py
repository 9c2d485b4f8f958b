"""Common interface of the content backbones, chunked long-audio inference, resampling in time.

A content backbone turns a 16 kHz mono waveform into hidden states at 50 Hz:

    wav (N,) float32  --hidden_states-->  (T50, d) torch.float32

Long audio is cut into overlapping chunks (each at most the backbone's window), every chunk
is encoded on its own and the results are blended with a linear cross-fade over the
overlaps, so there is no hard seam. :func:`to_frames` then resamples (T50, d) to the mesh
frame rate by linear interpolation (differentiable).
"""

from __future__ import annotations

import logging
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

import numpy as np

from memorytalker.errors import AudioError

if TYPE_CHECKING:  # pragma: no cover
    import torch

# torch is imported in the functions that use it: this module (chunk plans, frame rules) is
# imported by memorytalker.model.inference, which stays torch-free.

log = logging.getLogger(__name__)

HIDDEN_RATE = 50.0


def as_waveform(wav: Any) -> np.ndarray:
    """Check and convert an input waveform to a contiguous (N,) float32 array.

    Raises AudioError for a non-1-D, empty or non-finite input.
    """
    arr = np.asarray(wav.detach().cpu().numpy() if hasattr(wav, "detach") else wav)
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.ndim != 1:
        raise AudioError(f"backbone input must be a mono waveform (N,), got shape {arr.shape}")
    if arr.size == 0:
        raise AudioError("backbone input waveform has zero samples")
    arr = np.ascontiguousarray(arr, dtype=np.float32)
    if not np.isfinite(arr).all():
        raise AudioError("backbone input waveform contains NaN or infinite samples")
    return arr


def to_frames(hidden: torch.Tensor, n_frames: int, *, t_in: int | None = None,
              limit: int | None = None) -> torch.Tensor:
    """Resample hidden states in time by linear interpolation (differentiable).

    ``hidden`` (T50, d) or (B, T50, d) -> (n_frames, d) or (B, n_frames, d). The first and
    last output frames equal the first and last input frames (``align_corners=True``
    semantics: output frame j sits at input position ``j * (T50 - 1) / (n_frames - 1)``);
    with ``n_frames == 1`` the output is the first input frame; with ``T50 == 1`` the single
    frame is repeated.

    A clip still being encoded: ``hidden`` holds the first rows of ``t_in`` (the whole clip's
    T50) and ``limit`` output frames are wanted (:func:`frames_ready` says how many it allows);
    they are the same numbers as frames ``0..limit-1`` of the whole clip's resampling.
    """

    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    if hidden.ndim not in (2, 3):
        raise ValueError(f"hidden must be (T, d) or (B, T, d), got shape {tuple(hidden.shape)}")
    t_in = hidden.shape[hidden.ndim - 2] if t_in is None else int(t_in)
    if t_in < 1:
        raise ValueError("hidden has no frames")
    if t_in == n_frames:
        return hidden if limit is None else hidden.narrow(hidden.ndim - 2, 0, int(limit))
    pos = _positions(n_frames, t_in, hidden.device)
    return resample_at(hidden, pos if limit is None else pos[:int(limit)])


def resample_at(hidden: torch.Tensor, positions: torch.Tensor | np.ndarray) -> torch.Tensor:
    """Hidden states at fractional frame ``positions`` (m,) by linear interpolation.

    ``hidden`` (T, d) or (B, T, d) -> (m, d) or (B, m, d); positions outside [0, T - 1]
    take the edge frame. Differentiable in ``hidden``. :func:`to_frames` is this with the
    positions of an ``align_corners`` resampling; the live stream uses the natural time
    base (mesh frame j at ``j * rate / fps``).
    """
    import torch

    t_axis = hidden.ndim - 2
    t_in = hidden.shape[t_axis]
    pos = torch.as_tensor(positions, dtype=torch.float64, device=hidden.device).clamp(0.0, t_in - 1)
    dtype = hidden.dtype if hidden.is_floating_point() else torch.float32
    i0 = pos.floor().long().clamp_(0, t_in - 1)
    i1 = (i0 + 1).clamp_(max=t_in - 1)
    w = (pos - i0.to(torch.float64)).to(dtype).unsqueeze(-1)  # (m, 1)
    a = hidden.index_select(t_axis, i0)
    b = hidden.index_select(t_axis, i1)
    return a + (b - a) * w


def _positions(n_frames: int, t_in: int, device=None) -> torch.Tensor:
    """Input position (float64) of each of ``n_frames`` output frames of :func:`to_frames`."""
    import torch

    if n_frames == 1 or t_in == 1:
        return torch.zeros(n_frames, dtype=torch.float64, device=device)
    return torch.arange(n_frames, dtype=torch.float64, device=device) * ((t_in - 1) / (n_frames - 1))


def frames_ready(ready: int, t_in: int, n_frames: int) -> int:
    """How many leading output frames of :func:`to_frames` (``t_in`` -> ``n_frames``) read only
    the first ``ready`` input rows."""
    if ready >= t_in:
        return int(n_frames)
    pos = _positions(int(n_frames), int(t_in))
    needed = (pos.floor().long() + 1).clamp_(max=t_in - 1)
    return int((needed < ready).sum())


def chunk_plan(total: int, max_len: int, overlap: int) -> list[tuple[int, int]]:
    """Split ``total`` frames into overlapping windows ``[(start, end), ...]``.

    Every window is at most ``max_len`` frames; neighbours overlap by at least ``overlap``
    frames (when there is more than one window); windows are equal-sized up to rounding and
    spread evenly, so a 60 s clip with 30 s windows gets three ~23 s windows instead of two
    full ones plus a sliver. One window when ``total <= max_len``.
    """
    if total <= 0:
        return []
    if max_len <= 0:
        raise ValueError("max_len must be positive")
    if total <= max_len:
        return [(0, total)]
    overlap = int(min(max(overlap, 0), max_len // 2))
    n = math.ceil((total - overlap) / (max_len - overlap))
    length = min(max_len, math.ceil((total + (n - 1) * overlap) / n))
    starts = np.round(np.linspace(0, total - length, n)).astype(int)
    return [(int(s), int(s) + length) for s in starts]


def crossfade_weights(plan: list[tuple[int, int]], index: int) -> np.ndarray:
    """Blend weights (end-start,) of window ``index`` of ``plan``.

    Inside an overlap with the previous/next window the weight ramps linearly from ~0 at the
    window's edge to 1; elsewhere it is 1. Weights of all windows covering a frame are
    normalised to sum 1 by :func:`run_chunked`.
    """
    start, end = plan[index]
    w = np.ones(end - start, dtype=np.float64)
    if index > 0:
        prev_end = plan[index - 1][1]
        ov = prev_end - start
        if ov > 0:
            w[:ov] = np.minimum(w[:ov], (np.arange(ov) + 0.5) / ov)
    if index + 1 < len(plan):
        next_start = plan[index + 1][0]
        ov = end - next_start
        if ov > 0:
            w[end - start - ov :] = np.minimum(w[end - start - ov :], (np.arange(ov)[::-1] + 0.5) / ov)
    return w


def run_chunked(
    total: int,
    max_len: int,
    overlap: int,
    encode: Callable[[int, int], torch.Tensor],
) -> torch.Tensor:
    """Encode ``total`` output frames window by window and cross-fade the overlaps.

    ``encode(start, end)`` must return the (end - start, d) hidden states of output frames
    ``start..end-1`` computed from that window's input alone. Returns (total, d).
    """
    out: torch.Tensor | None = None
    for _, last in run_chunked_progressive(total, max_len, overlap, encode):
        out = last
    assert out is not None  # the generator yields at least once
    return out


def run_chunked_progressive(
    total: int,
    max_len: int,
    overlap: int,
    encode: Callable[[int, int], torch.Tensor],
) -> Iterator[tuple[int, torch.Tensor]]:
    """:func:`run_chunked` one window at a time: yields ``(ready, hidden)`` after each window,
    ``hidden`` (ready, d) the first ``ready`` frames, final (no later window reaches them);
    the last yield is ``(total, run_chunked(...))``. ``encode`` runs between the yields."""
    import torch

    plan = chunk_plan(total, max_len, overlap)
    if len(plan) == 1:
        yield total, encode(0, total)
        return
    out: torch.Tensor | None = None
    final: torch.Tensor | None = None
    norm = torch.zeros(total, 1, dtype=torch.float64)
    ready = 0
    for i, (s, e) in enumerate(plan):
        h = encode(s, e)
        if h.shape[0] != e - s:
            raise RuntimeError(f"chunk encoder returned {h.shape[0]} frames for window [{s}, {e})")
        w = torch.from_numpy(crossfade_weights(plan, i)).unsqueeze(1)
        if out is None or final is None:
            out = torch.zeros(total, h.shape[1], dtype=h.dtype, device=h.device)
            final = torch.empty_like(out)
        out[s:e] += h * w.to(h.dtype).to(h.device)
        norm[s:e] += w
        upto = plan[i + 1][0] if i + 1 < len(plan) else total
        final[ready:upto] = out[ready:upto] / norm[ready:upto].to(out.dtype).to(out.device)
        ready = upto
        yield ready, final[:ready]


class ContentBackbone(ABC):
    """A content encoder: 16 kHz waveform -> (T50, d) hidden states at ``rate`` Hz.

    Attributes: ``name`` ("whisper-tiny" | "hubert"), ``hidden_dim`` (d), ``rate`` (50.0),
    ``sha256`` (hash of the weights file), ``module`` (the torch ``nn.Module``),
    ``finetune`` (whether ``hidden_states`` keeps the graph), ``layer`` (hidden layer
    returned; None = last).
    """

    name: str
    hidden_dim: int
    rate: float = HIDDEN_RATE
    sha256: str | None = None
    finetune: bool = False
    layer: int | None = None
    module: Any

    @abstractmethod
    def _hidden_states(self, wav: np.ndarray) -> torch.Tensor:
        """(N,) float32 checked waveform -> (T50, d); runs with or without grad."""

    def hidden_states(self, wav: np.ndarray) -> torch.Tensor:
        """Hidden states (T50, d) float32 of a (N,) float32 16 kHz waveform of any length.

        Frozen backbones run under ``torch.inference_mode()`` (the result cannot be used in
        autograd); with ``finetune`` the graph is kept for training.
        """
        import torch

        arr = as_waveform(wav)
        if self.finetune:
            return self._hidden_states(arr)
        with torch.inference_mode():
            return self._hidden_states(arr)

    def hidden_states_progressive(self, wav: np.ndarray) -> Iterator[tuple[int, int, torch.Tensor]]:
        """:meth:`hidden_states` in steps, for a long clip's first frames early: yields
        ``(ready, total, hidden)`` with ``hidden`` (ready, d) the first rows of the whole
        clip's (total, d) hidden states, final; the last yield is the whole of
        :meth:`hidden_states`. Default: one step (a backbone that cannot do better)."""
        h = self.hidden_states(wav)
        yield int(h.shape[0]), int(h.shape[0]), h

    def stream_window(self, wav: np.ndarray, state: dict) -> torch.Tensor:
        """Hidden states (T50, d) of one look-back window of a live stream.

        ``wav`` (N,) float32 16 kHz is the window's audio, starting on a multiple of
        ``16000 / rate`` samples of the stream, so its frame i is stream frame
        ``start / (16000 / rate) + i``. ``state`` is one dict per stream, kept between calls,
        for statistics a backbone normalises with over the whole clip offline (whisper's
        log-mel ceiling). The default encodes the window as a clip of its own. Always
        without grad.
        """
        import torch

        with torch.inference_mode():
            return self._hidden_states(as_waveform(wav))

    def num_frames(self, num_samples: int) -> int:
        """T50 for a waveform of ``num_samples`` samples."""
        return max(1, int(num_samples) // 320)

    def num_parameters(self) -> int:
        """Parameters of ``module`` (all of them, trainable or not)."""
        return int(sum(p.numel() for p in self.module.parameters()))

    def describe(self) -> dict[str, Any]:
        """JSON-able summary for checkpoints and the status bar."""
        return {
            "name": self.name,
            "sha256": self.sha256,
            "hidden_dim": int(self.hidden_dim),
            "params": self.num_parameters(),
            "rate": float(self.rate),
            "layer": self.layer,
            "finetune": bool(self.finetune),
        }

    def __repr__(self) -> str:
        d = self.describe()
        return f"{type(self).__name__}(name={d['name']!r}, d={d['hidden_dim']}, params={d['params']})"
