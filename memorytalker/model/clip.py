"""What a clip of face motion is, for everything that shows, compares or writes one.

:class:`MotionClip` is the one clip type of the renderer (:mod:`memorytalker.media.render`),
the exporters (:mod:`memorytalker.media.video`, ``writers``, ``arkit``, ``gltf``) and the comparison
(:mod:`memorytalker.studio.compare`): a structural :class:`typing.Protocol`, so the classes
that are clips need not inherit anything. They are
:class:`~memorytalker.model.inference.InferenceResult` (a decode, with its internals),
:class:`~memorytalker.studio.compare.GroundTruthClip` (a capture shown like a result),
:class:`~memorytalker.studio.compare.ComparisonSource` (a comparison pane's prediction or
ground truth) and :class:`~memorytalker.data.datasets.Sequence` (a dataset utterance).

This module imports nothing at run time (numpy and the vertex track only for the type
checker), so the lowest layers can name the type.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np

    from memorytalker.model.vertex_track import VertexTrack

__all__ = ["MotionClip"]


class MotionClip(Protocol):
    """A clip of face motion: ``vertices`` (T, V, 3) in metres at ``fps`` frames per second.

    ``vertices`` is array-like: a numpy array, or a lazy
    :class:`~memorytalker.model.vertex_track.VertexTrack` (index it by frame; ``np.asarray``
    makes the whole array; :func:`~memorytalker.model.vertex_track.vertex_frames` takes
    either). ``template`` is the (V, 3) neutral face the motion is relative to (the camera's
    framing and the displacement origin), or None when the clip does not know it (a bare
    ground truth). ``n_frames`` is T.

    Members are read-only (properties here): a frozen dataclass field satisfies them.
    """

    @property
    def vertices(self) -> np.ndarray | VertexTrack: ...

    @property
    def template(self) -> np.ndarray | None: ...

    @property
    def fps(self) -> float: ...

    @property
    def n_frames(self) -> int: ...
