"""Periodic positional encoding, the alignment mask, the one-pass transformer decoder and the
window plan of long clips (:func:`window_plan`, :func:`window_weights`)."""

from __future__ import annotations

import math
from functools import lru_cache

import torch
from torch import nn


class PeriodicPositionalEncoding(nn.Module):
    """Sinusoidal encoding that repeats every ``period`` frames (FaceFormer's PPE).

    Because the code is periodic it is computed for any length on the fly: no table to
    overflow, so long clips never crash (the release's table of ``period * (600 // period + 1)``
    rows does beyond it).
    """

    pe: torch.Tensor  # (period, channels), a buffer

    def __init__(self, channels: int, period: int, dropout: float = 0.0) -> None:
        super().__init__()
        cpu = torch.device("cpu")  # computed, never loaded: real values even when the module is built on "meta"
        pos = torch.arange(period, dtype=torch.float32, device=cpu)[:, None]
        div = torch.exp(torch.arange(0, channels, 2, dtype=torch.float32, device=cpu) * (-math.log(10000.0) / channels))
        pe = torch.zeros(period, channels, device=cpu)
        pe[:, 0::2] = torch.sin(pos * div)
        pe[:, 1::2] = torch.cos(pos * div)[:, : channels // 2]
        self.register_buffer("pe", pe, persistent=False)
        self.period = period
        self.dropout = nn.Dropout(dropout) if dropout > 0 else None  # the release: 0.1

    def forward(self, x: torch.Tensor, first_frame: int = 0) -> torch.Tensor:
        """x (B, T, c) -> x + PPE[t mod period], t = first_frame .. first_frame + T - 1 (then
        dropout, in training, when configured)."""
        t = x.shape[1]
        idx = (torch.arange(t, device=x.device) + int(first_frame)) % self.period
        y = x + self.pe[idx].unsqueeze(0)
        return y if self.dropout is None else self.dropout(y)

    def table(self, rows: int) -> torch.Tensor:
        """The code of frames 0..rows-1, (rows, c): the release stores this as ``PPE.pe``."""
        return self.pe[torch.arange(rows) % self.period]


def alignment_mask(n_frames: int, n_content: int, frames_per_content: int = 1,
                   device: torch.device | None = None) -> torch.Tensor:
    """(T, S) bool mask, True = blocked: decoder frame t sees only its own content frame(s).

    With ``frames_per_content = k`` frame t sees content frames k*t .. k*t+k-1 (BIWI at
    25 fps over a 50 Hz stream uses k = 2). Cached per shape: an override re-decodes the
    same clip many times.
    """
    return _alignment_mask(int(n_frames), int(n_content), int(frames_per_content),
                           torch.device("cpu") if device is None else torch.device(device))


@lru_cache(maxsize=8)
def _alignment_mask(n_frames: int, n_content: int, frames_per_content: int, device: torch.device) -> torch.Tensor:
    t = torch.arange(n_frames, device=device)[:, None]
    s = torch.arange(n_content, device=device)[None, :]
    allowed = (s >= t * frames_per_content) & (s < (t + 1) * frames_per_content)
    return ~allowed


def window_plan(n_frames: int, window: int, period: int) -> tuple[list[tuple[int, int]], int]:
    """Decoder windows ``[(start, end), ...]`` of a clip of ``n_frames`` and their overlap.

    One window when ``n_frames <= window``. Longer clips: windows of ``window`` frames whose
    starts are multiples of the PPE ``period`` (every window sees the same positional code),
    ``step`` apart, overlapping by ``overlap = max(period, window // 5 rounded down to the
    period)`` frames; the last one ends at the clip's end. A frame lies in at most two windows.
    """
    t = int(n_frames)
    if t <= window:
        return [(0, t)], 0
    overlap = max(period, (window // 5) // period * period)
    step = max(period, (window - overlap) // period * period)
    plan, start = [], 0
    while True:
        end = min(start + window, t)
        plan.append((start, end))
        if end == t:
            return plan, overlap
        start += step


def window_weights(plan: list[tuple[int, int]], index: int, overlap: int, n_frames: int,
                   device: torch.device | None = None) -> torch.Tensor:
    """Cross-fade weights (end - start,) of window ``index`` of ``plan``: linear ramps over
    ``overlap`` frames at the ends it shares with a neighbour, 1 elsewhere. The decoder
    divides by the summed weights of the windows covering a frame."""
    start, end = plan[index]
    w = torch.ones(end - start, device=device)
    ramp = min(overlap, end - start)
    if start > 0:
        w[:ramp] = torch.linspace(0.0, 1.0, ramp + 2, device=device)[1:-1]
    if end < n_frames:
        w[-ramp:] = torch.minimum(w[-ramp:], torch.linspace(1.0, 0.0, ramp + 2, device=device)[1:-1])
    return w


class MotionDecoder(nn.Module):
    """Transformer decoder (no causal mask, one pass) + zero-initialised vertex head.

    ``states`` (B, T, c) -> ``head`` -> (B, T, 3V): the head is per frame, so a long clip's
    windows are cross-faded on the c-dim states and the head runs only for the frames wanted.
    """

    def __init__(self, channels: int, heads: int, ffn: int, layers: int, dropout: float,
                 n_vertices: int) -> None:
        super().__init__()
        layer = nn.TransformerDecoderLayer(channels, heads, ffn, dropout, batch_first=True)
        self.decoder = nn.TransformerDecoder(layer, layers)
        self.head = nn.Linear(channels, 3 * n_vertices)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def forward(self, tgt: torch.Tensor, memory: torch.Tensor, memory_mask: torch.Tensor,
                padding_mask: torch.Tensor | None = None, rows: slice | None = None) -> torch.Tensor:
        """tgt (B, T, c), memory (B, S, c), mask (T, S), padding (B, T) True=pad -> (B, T, 3V).

        ``rows`` keeps only those frames of the output (B, len(rows), 3V): a live stream
        attends over its whole window but needs the vertices of the newest frame only.
        """
        y = self.states(tgt, memory, memory_mask, padding_mask)
        return self.head(y if rows is None else y[:, rows])

    def states(self, tgt: torch.Tensor, memory: torch.Tensor, memory_mask: torch.Tensor,
               padding_mask: torch.Tensor | None = None) -> torch.Tensor:
        """The transformer part: (B, T, c) decoder states before the vertex head."""
        # No memory padding mask: the alignment mask already keeps every frame on its own
        # content frame, and a fully blocked row would turn into NaN.
        return self.decoder(tgt, memory, memory_mask=memory_mask, tgt_key_padding_mask=padding_mask)
