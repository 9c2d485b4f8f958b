"""Bilabial closure: seal the lips where the model hears /m b p/.

The decoder under-shoots short, sharp targets: trained with an L2 vertex loss on a corpus
whose ground truth seals every bilabial, it still leaves half of them open by a few mm
(regression to the mean over 1-3 frame events). This step closes them after the decoder, in
the one decode path of offline and live inference
(:meth:`memorytalker.model.inference.Engine.decode`,
:class:`memorytalker.model.streaming.StreamingEngine`):

1. **where** (:meth:`Closure.weights`): a per-frame closure weight ``w(t)`` in [0, 1] from
   the checkpoint's closure detector (``MemoryTalker.closure_head``: the probability that the
   lips are sealed at frame t, trained on the corpus's seal timing, see
   :func:`seal_targets`), mapped by a smoothstep from ``PROB_LOW`` (0) to ``PROB_HIGH`` (1);
2. **how** (:class:`LipRig`): the frame's offsets are projected on the face's ARKit
   blendshapes and sealed as a face seals: ``mouthClose`` rises to ``w * jawOpen`` (the lips
   meet whatever the jaw does), the lip-parting shapes (``PARTING_CHANNELS``: funnel,
   lower-lip down, upper-lip up, upper-lip shrug) are scaled by ``1 - w`` and the lips press
   (``mouthPress += SEAL_PRESS * w``); the change of those coefficients is added to the
   decoder's offsets (everything else, the jaw included, is kept). A frame with ``w = 0`` is
   untouched.

The rig is the bundled face asset's (``assets/face/head.npz``), so the step applies to
checkpoints on that mesh that have a closure detector; switched by
:class:`~memorytalker.model.inference.Overrides` ``closure`` ("auto": where it applies,
"off": the decoder's output as it is) and recorded with the overrides in run.json.
"""

from __future__ import annotations

import numpy as np

CLOSURE_MODES = ("auto", "off")
PROB_LOW = 0.3
PROB_HIGH = 0.7
"""The detector's seal probability maps to the closure weight by a smoothstep from
``PROB_LOW`` (weight 0) to ``PROB_HIGH`` (weight 1)."""

__all__ = ["CLOSURE_MODES", "PROB_LOW", "PROB_HIGH", "closure_weights", "LipRig", "Closure",
           "seal_targets"]


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def closure_weights(prob: np.ndarray, low: float = PROB_LOW, high: float = PROB_HIGH) -> np.ndarray:
    """(T,) float32 closure weights in [0, 1] of seal probabilities ``prob`` (T,)."""
    p = np.asarray(prob, np.float64).reshape(-1)
    return _smoothstep((p - low) / max(high - low, 1e-6)).astype(np.float32)


def seal_targets(phones, n_frames: int, fps: float = 30.0, lead_s: float = 0.0) -> np.ndarray:
    """(T,) float32 0/1 training target of the closure detector: the frames where the
    synthetic corpus's ground truth seals the lips (:func:`memorytalker.data.visemes.seal_mask`
    of the clip's phones and its speaker's ``lead_s``)."""
    from memorytalker.data.visemes import seal_mask

    return seal_mask(phones, n_frames, fps, lead_s).astype(np.float32)


class LipRig:
    """The seal of :mod:`memorytalker.model.closure` (step 2) on the ARKit blendshapes of a face.

    ``basis`` (K, V, 3) metres per unit coefficient, ``names`` its K ARKit names."""

    def __init__(self, basis: np.ndarray, names) -> None:
        from memorytalker.data.visemes import PARTING_CHANNELS

        b = np.asarray(basis, np.float64)
        self.n_vertices = int(b.shape[1])
        flat = b.reshape(len(b), -1)
        self.basis = flat.astype(np.float32)                         # (K, 3V)
        self.project = np.linalg.pinv(flat.T).astype(np.float32)     # (K, 3V): offsets -> coefficients
        ix = {n: i for i, n in enumerate(names)}
        self.jaw, self.close = ix["jawOpen"], ix["mouthClose"]
        self.parting = [ix[n] for n in PARTING_CHANNELS]
        self.press = [ix[n] for n in ("mouthPressLeft", "mouthPressRight")]

    @classmethod
    def of_face(cls, face) -> "LipRig":
        return cls(face.blendshapes, face.blendshape_names)

    def seal(self, offsets: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """``offsets`` (F, V, 3) float32 metres with frame f sealed by ``weights[f]`` in [0, 1]
        (a new array; the input itself when every weight is 0)."""
        from memorytalker.data.visemes import SEAL_PRESS

        w = np.asarray(weights, np.float32).reshape(-1)
        live = np.flatnonzero(w > 0)
        if live.size == 0:
            return offsets
        off = np.asarray(offsets, np.float32)
        flat = off[live].reshape(live.size, -1)
        c = flat @ self.project.T                                    # (n, K)
        wl = w[live]
        dc = np.zeros_like(c)
        for k in self.parting:
            dc[:, k] = -wl * np.maximum(c[:, k], 0.0)
        for k in self.press:
            dc[:, k] = SEAL_PRESS * wl
        close = c[:, self.close]
        dc[:, self.close] = np.maximum(wl * np.maximum(c[:, self.jaw], 0.0) - close, 0.0)
        out = off.copy()
        out[live] += (dc @ self.basis).reshape(live.size, self.n_vertices, 3)
        return out


class Closure:
    """The closure step of one engine and template (None from :meth:`for_engine` where it
    does not apply): ``weights(hidden)`` per mesh frame, ``apply(offsets, weights)``."""

    def __init__(self, engine, rig: LipRig) -> None:
        self.engine = engine
        self.rig = rig

    @classmethod
    def for_engine(cls, engine, mode: str) -> "Closure | None":
        """The closure of ``engine`` for ``mode`` ("auto" | "off"): None when off, when the
        checkpoint has no closure detector or when the bundled face (whose blendshapes are the
        rig) does not fit its mesh."""
        from memorytalker.media.face import bundled_face_for

        if mode == "off" or getattr(engine.model, "closure_head", None) is None:
            return None
        face = bundled_face_for(engine.config.n_vertices)
        if face is None:
            return None
        rig = getattr(engine, "_lip_rig", None)
        if rig is None:
            rig = engine._lip_rig = LipRig.of_face(face)
        return cls(engine, rig)

    def weights(self, hidden) -> np.ndarray:
        """(T,) float32 closure weights of backbone features ``hidden`` (T*k, d) (torch)."""
        prob = self.engine.seal_probability(hidden)
        return closure_weights(prob)

    def apply(self, offsets: np.ndarray, weights: np.ndarray) -> np.ndarray:
        return self.rig.seal(offsets, weights)
