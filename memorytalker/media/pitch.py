"""Fundamental frequency by YIN, in numpy (no JIT, no on-disk compiled cache).

The corpus measures each synthetic voice's median f0 with it. ``librosa.yin`` computes the
same thing, but through numba functions compiled into a cache inside the installed package;
processes that compiled them at the same time once left a cache that crashed every later call
(a segfault in a worker, a pool that waited for ever). This module has the same algorithm and
defaults as ``librosa.yin`` (de Cheveigné & Kawahara 2002: cumulative mean normalised
difference, absolute threshold, parabolic refinement) and agrees with it to float rounding.
"""

from __future__ import annotations

import numpy as np


def _frames(y: np.ndarray, frame_length: int, hop_length: int) -> np.ndarray:
    """(frame_length, n_frames) view of ``y`` (N,), frames ``hop_length`` apart."""
    n = 1 + (y.shape[0] - frame_length) // hop_length
    return np.lib.stride_tricks.as_strided(
        y, shape=(frame_length, n), strides=(y.strides[0], hop_length * y.strides[0]), writeable=False)


def _autocorrelation(frames: np.ndarray, max_size: int) -> np.ndarray:
    """(max_size, n_frames) autocorrelation of each column, by FFT."""
    n = frames.shape[0]
    n_fft = 1 << int(np.ceil(np.log2(2 * n - 1)))
    spec = np.fft.rfft(frames, n=n_fft, axis=0)
    return np.fft.irfft(spec.real ** 2 + spec.imag ** 2, n=n_fft, axis=0)[:max_size]


def cmnd(frames: np.ndarray, min_period: int, max_period: int) -> np.ndarray:
    """Cumulative mean normalised difference d'(tau), tau = min_period..max_period.

    ``frames`` (L, F) float64; returns (max_period - min_period + 1, F)."""
    acf = _autocorrelation(frames, max_period + 1)
    energy = np.cumsum(frames ** 2, axis=0)
    diff = np.zeros((max_period + 1, frames.shape[1]))
    # d(tau) = 2 (r(0) - r(tau)) - sum_{m < tau} y(m)^2 (the frame's energy past its end cancels)
    diff[1:] = 2.0 * (acf[:1] - acf[1:max_period + 1]) - energy[:max_period]
    taus = np.arange(1, max_period + 1)[:, None]
    mean = np.cumsum(diff[1:], axis=0) / taus
    den = mean[min_period - 1:max_period]
    return diff[min_period:max_period + 1] / (den + np.finfo(np.float64).tiny)


def _parabolic_shifts(x: np.ndarray) -> np.ndarray:
    """Offset of the parabola through each point and its neighbours along axis 0 (0 at the
    ends, and where the optimum lies more than one bin away)."""
    shifts = np.zeros_like(x)
    prev, mid, nxt = x[:-2], x[1:-1], x[2:]
    a = nxt + prev - 2.0 * mid
    b = (nxt - prev) / 2.0
    ok = np.abs(b) < np.abs(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        shifts[1:-1] = np.where(ok, -b / np.where(ok, a, 1.0), 0.0)
    return shifts


def yin(y: np.ndarray, *, fmin: float, fmax: float, sr: float, frame_length: int = 2048,
        hop_length: int | None = None, trough_threshold: float = 0.1) -> np.ndarray:
    """f0 in Hz per frame, (1 + N // hop_length,) float64, of ``y`` (N,) at ``sr`` Hz.

    Frames are centred (zero padding of ``frame_length // 2`` on both sides), ``hop_length``
    defaults to ``frame_length // 4``: the frames of ``librosa.yin``.
    """
    y = np.ascontiguousarray(y, dtype=np.float64)
    if y.ndim != 1:
        raise ValueError(f"yin: a mono signal (N,) is needed, not shape {y.shape}")
    if not 0 < fmin < fmax <= sr / 2:
        raise ValueError(f"yin: need 0 < fmin < fmax <= sr / 2 (fmin {fmin}, fmax {fmax}, sr {sr})")
    hop = frame_length // 4 if hop_length is None else int(hop_length)
    min_period = int(np.floor(sr / fmax))
    max_period = min(int(np.ceil(sr / fmin)), frame_length - 1)
    if min_period < 1 or max_period <= min_period:
        raise ValueError(f"yin: frame_length {frame_length} is too short for fmin {fmin} Hz at {sr} Hz")
    padded = np.pad(y, frame_length // 2)
    d = cmnd(_frames(padded, frame_length, hop), min_period, max_period)     # (P, F)
    shifts = _parabolic_shifts(d)
    prev = np.concatenate([d[:1], d[:-1]])
    nxt = np.concatenate([d[1:], d[-1:]])
    trough = (d < prev) & (d <= nxt)
    trough[0] = d[0] < d[1]
    below = trough & (d < trough_threshold)
    period = np.where(below.any(axis=0), np.argmax(below, axis=0), np.argmin(d, axis=0))
    refined = min_period + period + shifts[period, np.arange(d.shape[1])]
    return sr / refined
