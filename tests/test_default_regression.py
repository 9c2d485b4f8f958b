"""The bundled default checkpoint keeps giving the output it gave before the release variant.

``tests/data/default_regression.npz`` holds ``Engine.from_checkpoint(None).infer(sample.wav[:32000])``
with 2 threads (``vertices``: every 50th vertex). It was first written from the code as it was
before the model gained ``variant`` (commit 86910c4) and rewritten, the same way and with the
same vertex indices, whenever a retrained default was bundled (checkpoint sha256 ea51bc3b...,
then bdd1d2f1... with ``model.memory_skip``, then 3a7bff67... with the stage-2 lip-gap term).
The compact variant must reproduce it to float32 round-off (the tolerances are ~4x what 1 vs 2
threads moves), so any change to the default's arithmetic shows up here. The fixture is the
decoder's output: it is compared with the bilabial closure step off (the step came later); with
it on, only the frames the step weights move.
"""

from pathlib import Path

import numpy as np
import pytest

from memorytalker.media.audio import load_audio
from memorytalker.model.inference import Engine, Overrides
from memorytalker.paths import sample_audio

pytestmark = pytest.mark.numerics   # against the default's outputs stored in tests/data

REF = Path(__file__).parent / "data" / "default_regression.npz"


def test_default_checkpoint_output_unchanged():
    ref = np.load(REF)
    engine = Engine.from_checkpoint(None)
    assert engine.config.variant == "compact"
    wav = load_audio(sample_audio())[:32000]
    r = engine.infer(wav, Overrides(closure="off"))
    np.testing.assert_allclose(r.vertices[:, ref["vertex_index"]], ref["vertices"], rtol=0, atol=1e-6)
    sealed = engine.infer(wav)
    w = np.asarray(sealed.closure)
    assert 0 < (w > 0).sum() < len(w)
    moved = np.abs(np.asarray(sealed.vertices) - np.asarray(r.vertices)).max(axis=(1, 2))
    assert moved[w == 0].max() == 0.0 and (moved[w > 0] > 0).mean() > 0.5   # (sealed lips stay)
    np.testing.assert_allclose(r.content_logits, ref["content_logits"], rtol=0, atol=5e-5)
    np.testing.assert_allclose(r.key_address, ref["key_address"], rtol=0, atol=1e-5)
    np.testing.assert_allclose(r.style_weights, ref["style_weights"], rtol=0, atol=1e-5)
    np.testing.assert_allclose(r.retrieved, ref["retrieved"], rtol=0, atol=3e-5)
