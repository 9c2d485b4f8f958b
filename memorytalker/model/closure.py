"""Bilabial closure: seal the lips where the model hears /m b p/.

The decoder under-shoots short, sharp targets: trained with an L2 vertex loss on a corpus
whose ground truth seals every bilabial, it still leaves some of them open by a few mm
(regression to the mean over 1-3 frame events), on synthetic and real speech alike. Yet the
content head recognises them (its argmax is /m b p/ within a frame of the aligned phone for
over 90% of the bilabials of real speech). This step closes them after the decoder, in the
one decode path of offline and live inference
(:meth:`memorytalker.model.inference.Engine.decode`,
:class:`memorytalker.model.streaming.StreamingEngine`):

1. **where** (:func:`closure_weights`): the content head's probability of /m b p/ at each
   mesh frame (softmax of its phone logits, the three summed); a smoothstep from
   ``PROB_LOW`` (weight 0) to ``PROB_HIGH`` (weight 1) makes the weight, for runs of frames
   whose probability reaches ``PROB_PEAK`` somewhere (hysteresis), the first and last frame
   of a longer run at ``EDGE`` of it. The thresholds are low because the head, trained on
   synthetic voices, is often unsure on real ones; the peak keeps the blips out. Measured
   on the synthetic validation voices (with ground truth): spreading the weight to the
   frames beside a run sealed more bilabials but raised the LVE by a third (the ground
   truth opens there); without the peak test the LVE rose by 3%, with it by 1%.
2. **how** (:meth:`LipRig.seal`): on the face's ARKit blendshapes, as a face seals: the
   lip-parting shapes (``PARTING_CHANNELS``: funnel, lower lip down, upper lip up, upper-lip
   shrug) are scaled by ``1 - w``; then ``mouthClose`` brings the lips together until the
   lip gap (the face asset's midline measure, linear in the vertices) is
   ``g - w * (g - SEAL_GAP_M)``: exactly the sealed lips' gap at ``w = 1``, part way in
   between, never more open than before. The jaw and
   everything else are kept; a frame with ``w = 0``, or whose lips are already together
   (gap <= ``SEAL_GAP_M``), is untouched.

The rig is the bundled face asset's (``assets/face/head.npz``), so the step applies to
phone-head checkpoints (``model.head = "phone"``, compact variant) on that mesh; switched by
:class:`~memorytalker.model.inference.Overrides` ``closure`` ("auto": where it applies,
"off": the decoder's output as it is) and recorded with the overrides in run.json.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from memorytalker.media.face import FaceAsset, bundled_face_for
from memorytalker.phonetics.phones import BILABIALS, PHONES
from memorytalker.phonetics.visemes import PARTING_CHANNELS
from memorytalker.utils.device import SMALL_OP_THREADS, torch_threads

if TYPE_CHECKING:
    from memorytalker.model.inference import Engine

# torch is imported in _product only: memorytalker.model.inference (Overrides, hence the CLI
# parser and the studio) imports this module at its top and must not load torch.

CLOSURE_MODES = ("auto", "off")
PROB_LOW = 0.05
PROB_HIGH = 0.25
"""The /m b p/ probability maps to the closure weight by a smoothstep from ``PROB_LOW``
(weight 0) to ``PROB_HIGH`` (weight 1)."""
PROB_PEAK = 0.2
"""A run of frames over ``PROB_LOW`` is sealed only when its probability reaches this
somewhere (a blip of a few percent on a vowel is not a bilabial)."""
EDGE = 0.7
"""The first and last frame of a run of 3 or more take this share of their weight (the
lips close and open over them)."""
SEAL_GAP_M = 1.2e-3
"""The lip gap of sealed lips (m): the bundled face at rest has 0.96 mm."""

__all__ = ["CLOSURE_MODES", "PROB_LOW", "PROB_HIGH", "PROB_PEAK", "EDGE", "SEAL_GAP_M", "bilabial_probability",
           "closure_weights", "LipRig", "Closure"]


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def bilabial_probability(logits: np.ndarray) -> np.ndarray:
    """(T,) float64 probability of /m b p/ per frame of phone-head ``logits`` (T, P) over
    :data:`memorytalker.phonetics.phones.PHONES`."""
    z = np.asarray(logits, np.float64)
    z = z - z.max(axis=1, keepdims=True)
    p = np.exp(z)
    p /= p.sum(axis=1, keepdims=True)
    return p[:, [PHONES.index(b) for b in sorted(BILABIALS)]].sum(axis=1)


def closure_weights(prob: np.ndarray, low: float = PROB_LOW, high: float = PROB_HIGH,
                    peak: float = PROB_PEAK, edge: float = EDGE) -> np.ndarray:
    """(T,) float32 closure weights in [0, 1] of per-frame /m b p/ probabilities ``prob`` (T,)
    (step 1 of the module docstring)."""
    p = np.asarray(prob, np.float64).reshape(-1)
    w = _smoothstep((p - low) / max(high - low, 1e-6))
    on = np.r_[False, w > 0, False]
    starts = np.flatnonzero(on[1:] & ~on[:-1])
    ends = np.flatnonzero(~on[1:] & on[:-1])            # runs [start, end) of weight > 0
    for a, b in zip(starts, ends, strict=True):
        if p[a:b].max() < peak:
            w[a:b] = 0.0
        elif b - a >= 3:
            w[a] *= edge
            w[b - 1] *= edge
    return w.astype(np.float32)


def _product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` (float32) on one thread (``SMALL_OP_THREADS``): numpy's OpenBLAS splits the
    seal's (n, 3V) x (3V, K) products over every core and on shared cores waits for the
    descheduled ones (measured on 2 cores at load 6, 16 frames of the bundled head: 580 ms,
    on one thread 1.8 ms; the studio's comparison panes seal each chunk at the playhead)."""
    import torch

    with torch_threads(SMALL_OP_THREADS):
        return (torch.from_numpy(np.ascontiguousarray(a)) @ torch.from_numpy(b)).numpy()


class LipRig:
    """The seal of :mod:`memorytalker.model.closure` (step 2) on the ARKit blendshapes of a face.

    ``basis`` (K, V, 3) metres per unit coefficient, ``names`` its K ARKit names,
    ``lip_pairs`` (L, 2) the (upper, lower) vertex pairs of the lip gap."""

    def __init__(self, basis: np.ndarray, names: Any, lip_pairs: np.ndarray) -> None:
        b = np.asarray(basis, np.float64)
        self.n_vertices = int(b.shape[1])
        flat = b.reshape(len(b), -1)
        self.basis = flat.astype(np.float32)                         # (K, 3V)
        self.project = np.linalg.pinv(flat.T).astype(np.float32)     # (K, 3V): offsets -> coefficients
        ix = {n: i for i, n in enumerate(names)}
        self.parting = [ix[n] for n in PARTING_CHANNELS]
        self.close_shape = b[ix["mouthClose"]].astype(np.float32)   # (V, 3)
        pairs = np.asarray(lip_pairs)
        self.upper, self.lower = pairs[:, 0], pairs[:, 1]
        self.close_gap = float(self.gap(self.close_shape[None])[0])   # m of gap per unit (< 0)
        if not self.close_gap < 0:
            raise ValueError("the face's mouthClose does not close its lips")

    @classmethod
    def of_face(cls, face: FaceAsset) -> LipRig:
        return cls(face.blendshapes, face.blendshape_names, face.lip_gap_pairs)

    def gap(self, points: np.ndarray) -> np.ndarray:
        """(F,) float64 lip gap (m) of ``points`` (F, V, 3) (vertices, or offsets: the gap of
        a sum is the sum of the gaps)."""
        y = np.asarray(points)[..., 1].astype(np.float64)
        return (y[:, self.upper] - y[:, self.lower]).mean(axis=1)

    def seal(self, offsets: np.ndarray, weights: np.ndarray, template: np.ndarray) -> np.ndarray:
        """``offsets`` (F, V, 3) float32 metres from ``template`` (V, 3) with frame f sealed
        by ``weights[f]`` in [0, 1] (a new array; the input itself when every weight is 0)."""
        w = np.asarray(weights, np.float32).reshape(-1)
        off = np.asarray(offsets, np.float32)
        rest = float(self.gap(np.asarray(template)[None])[0])
        live = np.flatnonzero(w > 0)
        live = live[self.gap(off[live]) + rest > SEAL_GAP_M]       # lips already together: kept
        if live.size == 0:
            return offsets
        wl = w[live]
        c = _product(off[live].reshape(live.size, -1), self.project.T)   # (n, K)
        dc = np.zeros_like(c)
        for k in self.parting:
            dc[:, k] = -wl * np.maximum(c[:, k], 0.0)
        moved = off[live] + _product(dc, self.basis).reshape(live.size, self.n_vertices, 3)
        g = self.gap(moved) + rest
        target = g - wl * np.maximum(g - SEAL_GAP_M, 0.0)
        alpha = np.maximum((target - g) / self.close_gap, 0.0).astype(np.float32)   # units of mouthClose
        out = off.copy()
        out[live] = moved + alpha[:, None, None] * self.close_shape[None]
        return out


class Closure:
    """The closure step of one engine (None from :meth:`for_engine` where it does not
    apply): ``weights(content)`` per mesh frame, ``apply(offsets, weights, template)``."""

    def __init__(self, engine: Engine, rig: LipRig) -> None:
        self.engine = engine
        self.rig = rig

    @classmethod
    def for_engine(cls, engine: Engine, mode: str) -> Closure | None:
        """The closure of ``engine`` for ``mode`` ("auto" | "off"): None when off, when the
        checkpoint's content head is not a phone recogniser (the release variant, a
        motion-trained head) or when the bundled face (whose blendshapes are the rig) does
        not fit its mesh."""
        cfg = engine.config
        if mode == "off" or cfg.variant != "compact" or cfg.head != "phone" or cfg.n_slots != len(PHONES):
            return None
        face = bundled_face_for(cfg.n_vertices)
        if face is None or face.blendshapes is None:
            return None
        rig = getattr(engine, "_lip_rig", None)
        if rig is None:
            rig = engine._lip_rig = LipRig.of_face(face)
        return cls(engine, rig)

    def weights(self, content: Any) -> np.ndarray:
        """(T,) float32 closure weights of a ContentOutput ``content`` ((1, T*k, P) logits;
        the mesh-rate frames of the model's own averaging)."""
        logits = self.engine.model.mesh_rate(content).logits[0]
        return closure_weights(bilabial_probability(logits.detach().float().cpu().numpy()))

    def apply(self, offsets: np.ndarray, weights: np.ndarray, template: np.ndarray) -> np.ndarray:
        return self.rig.seal(offsets, weights, template)
