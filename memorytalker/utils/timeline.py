"""One clock for clips of frames (numpy only): which frame shows at a time, and the length
policy of clips shown side by side.

Frame ``k`` of a clip at ``fps`` covers ``[k / fps, (k + 1) / fps)``. Clips of different
length on one clock run for the *longest*; a shorter clip holds its last frame after it ends,
so no pane goes blank and nothing is cut short. The session, the comparison model and the
side-by-side renderer all use these three functions.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

__all__ = ["frame_at_time", "common_length", "held_frame", "follow_window", "frame_text"]

_EPS = 1e-6   # a time computed as k / fps lands on frame k, not k - 1


def frame_at_time(time_s: float, fps: float, n_frames: int | None = None) -> int:
    """The frame shown at ``time_s`` seconds: ``floor(time_s * fps)``, clamped to
    ``[0, n_frames - 1]`` when ``n_frames`` is given (unclamped, possibly negative, otherwise)."""
    frame = int(math.floor(float(time_s) * float(fps) + _EPS))
    return frame if n_frames is None else held_frame(frame, n_frames)


def common_length(lengths: Iterable[int]) -> int:
    """Frames of clips on one clock: the longest clip's (ValueError when there is none)."""
    lengths = [int(n) for n in lengths]
    if not lengths:
        raise ValueError("no clips on the clock")
    return max(1, max(lengths))


def held_frame(frame: int, n_frames: int) -> int:
    """The frame a clip of ``n_frames`` shows at clock frame ``frame``: clamped to
    ``[0, n_frames - 1]`` (past its end it holds its last frame)."""
    return min(max(0, int(frame)), max(0, int(n_frames) - 1))


def follow_window(lo: float, hi: float, t: float, duration: float, margin: float = 0.1
                  ) -> tuple[float, float]:
    """The visible time range ``(lo, hi)`` of a time panel that follows a playhead at ``t``.

    Unchanged while ``t`` is inside the range, ``margin`` (a fraction of its width) away from
    both ends. Near an end (playing or stepping on) the range turns a page: same width, ``t``
    at ``margin`` from the end it came in by (the left going forward, the right going back).
    A jump outside the range (a seek) centres ``t`` (e.g. +-5 s of a 10 s range). Kept inside
    ``[0, duration]``; a range as wide as the clip shows all of it. Paging (rather than
    scrolling every frame) keeps the panels' content still between pages.
    """
    width = max(0.0, float(hi) - float(lo))
    duration = max(0.0, float(duration))
    if width >= duration or width <= 0.0:
        return 0.0, duration
    t = min(max(float(t), 0.0), duration)
    if lo + margin * width <= t <= hi - margin * width:
        return float(lo), float(hi)
    if t < lo or t > hi:
        start = t - width / 2.0                     # a jump: the playhead in the middle
    elif t > hi - margin * width:
        start = t - margin * width                  # forward: the next page
    else:
        start = t - (1.0 - margin) * width          # back: the previous page
    start = min(max(start, 0.0), duration - width)
    return start, start + width


def frame_text(frame: int, n_frames: int) -> str:
    """The one way the studio writes a frame position: ``"frame 40 / 165"``.

    ``frame`` is the 0-based index (``0 .. n_frames - 1``) and the number after the slash is
    always the clip's frame *count*, so the transport, the panes and the inspector agree."""
    return f"frame {int(frame)} / {int(n_frames)}"
