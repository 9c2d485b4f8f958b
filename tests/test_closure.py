"""The bilabial closure step (memorytalker.model.closure) and its place in the decode path."""

import numpy as np
import pytest
import torch

from memorytalker.errors import OverrideError
from memorytalker.media.face import load_face_asset
from memorytalker.model.closure import LipRig, closure_weights, seal_targets
from memorytalker.model.inference import Engine, Overrides
from memorytalker.testing import tiny_checkpoint


@pytest.fixture(scope="module")
def face():
    return load_face_asset()


@pytest.fixture(scope="module")
def rig(face):
    return LipRig.of_face(face)


def _weights(face, **shapes):
    w = np.zeros(face.n_blendshapes, np.float32)
    for name, value in shapes.items():
        w[face.blendshape_index(name)] = value
    return w


def test_seal_closes_an_open_mouth_and_keeps_the_rest(face, rig):
    """An open mouth (jaw, lower lip down, funnel) sealed with weight 1 has its lips together;
    weight 0 leaves the frame as it was; the upper face and the jaw do not move."""
    w = np.stack([_weights(face, jawOpen=0.5, mouthLowerDownLeft=0.4, mouthLowerDownRight=0.4, mouthFunnel=0.3),
                  _weights(face, jawOpen=0.3, mouthUpperUpLeft=0.5, mouthUpperUpRight=0.5),
                  _weights(face, jawOpen=0.5)])
    offsets = face.blend(w) - face.neutral[None]
    gap_open = 1e3 * face.lip_gap(face.neutral[None] + offsets)
    assert gap_open.min() > 5.0
    sealed = rig.seal(offsets, np.array([1.0, 1.0, 0.0], np.float32))
    gap = 1e3 * face.lip_gap(face.neutral[None] + sealed)
    assert np.all(gap[:2] < 0.5)                         # lips together (pressed: a little below 0)
    np.testing.assert_array_equal(sealed[2], offsets[2])  # weight 0: untouched
    lip_line = face.neutral[face.lip_gap_pairs.ravel(), 1].mean()
    upper = face.neutral[:, 1] > lip_line + 0.06          # eyes, brows, forehead
    # (the asset's mouth shapes move the upper face by at most a few tenths of a mm)
    assert np.abs(sealed[:, upper] - offsets[:, upper]).max() < 5e-4
    jaw = np.linalg.norm(face.blendshapes[face.blendshape_index("jawOpen")], axis=1)
    close = np.linalg.norm(face.blendshapes[face.blendshape_index("mouthClose")], axis=1)
    chin = int(np.argmax(np.where(close < 1e-4, jaw, 0.0)))       # moved by the jaw, not by the seal
    assert jaw[chin] > 0.01
    np.testing.assert_allclose(sealed[:2, chin], offsets[:2, chin], atol=5e-4)   # the jaw stays open
    assert rig.seal(offsets, np.zeros(3, np.float32)) is offsets


def test_partial_weight_closes_part_way(face, rig):
    offsets = face.blend(_weights(face, jawOpen=0.6)) - face.neutral[None]
    gaps = [float(1e3 * face.lip_gap(face.neutral[None] + rig.seal(offsets, np.array([w], np.float32)))[0])
            for w in (0.0, 0.25, 0.5, 1.0)]
    assert gaps[0] > gaps[1] > gaps[2] > gaps[3]


def test_closure_weights_and_targets():
    w = closure_weights(np.array([0.0, 0.3, 0.5, 0.7, 1.0]))
    assert w[0] == 0 and w[1] == 0 and w[3] == 1 and w[4] == 1 and 0.4 < w[2] < 0.6
    phones = [("sil", 0.0, 0.2), ("m", 0.2, 0.3), ("aa", 0.3, 0.5)]
    t = seal_targets(phones, 15)
    assert t.dtype == np.float32 and set(np.unique(t)) == {0.0, 1.0}
    assert t[7] == 1 and t[12] == 0             # frame 7 (0.25 s) inside the /m/, 12 in the vowel


def test_overrides_closure_mode():
    assert Overrides().closure == "auto" and Overrides().to_dict()["closure"] == "auto"
    ov = Overrides(closure="off").with_slot(1, 0.5)
    assert ov.closure == "off" and ov.fitted(1)[0].closure == "off"
    with pytest.raises(OverrideError, match="closure 'sometimes'"):
        Overrides(closure="sometimes")


def test_decode_argv_round_trip():
    import argparse

    from memorytalker.model.decode_options import (DecodeOptions, add_decode_arguments, decode_argv,
                                                   decode_options)

    parser = add_decode_arguments(argparse.ArgumentParser(), device=False)
    opts = DecodeOptions(overrides=Overrides(style_scale=1.5, closure="off"))
    assert decode_options(parser.parse_args(decode_argv(opts))).overrides == opts.overrides
    assert decode_argv(DecodeOptions()) == []
    assert decode_options(parser.parse_args([])).overrides.closure == "auto"


@pytest.fixture(scope="module")
def engine(tmp_path_factory):
    path = tiny_checkpoint(tmp_path_factory.mktemp("closure"), output_scale=0.02,
                           model_options={"closure_head": 8})
    return Engine.from_checkpoint(path)


@pytest.fixture(scope="module")
def speech():
    rng = np.random.default_rng(1)
    t = np.arange(32000) / 16000
    env = 0.5 * (1 + np.sin(2 * np.pi * 3 * t))
    return (0.3 * env * np.sin(2 * np.pi * 180 * t) + 0.01 * rng.standard_normal(t.size)).astype(np.float32)


def _detector_says(engine, sealed: bool):
    """Make the tiny model's closure detector certain (weights 0, bias +-20)."""
    with torch.no_grad():
        engine.model.closure_head.out.weight.zero_()
        engine.model.closure_head.out.bias.fill_(20.0 if sealed else -20.0)


def _mouth_open(engine, face):
    """Make every frame of the tiny model an open mouth of the face's rig (jawOpen 0.5)."""
    with torch.no_grad():
        head = engine.model.decoder.head
        head.weight.zero_()
        head.bias.copy_(torch.from_numpy((face.blend(_weights(face, jawOpen=0.5))[0] - face.neutral).reshape(-1)))


def test_engine_decode_applies_the_closure(engine, speech, face):
    _mouth_open(engine, face)
    clip = engine.encode(speech)
    _detector_says(engine, True)
    off = engine.decode(clip, Overrides(closure="off"))
    on = engine.decode(clip)
    assert off.closure is None
    assert on.closure.shape == (clip.n_frames,) and np.all(on.closure == 1.0)
    open_frames = 1e3 * face.lip_gap(np.asarray(off.vertices)) > 1.0
    assert open_frames.any()
    assert np.all(1e3 * face.lip_gap(np.asarray(on.vertices)) < 1.0)
    expected = engine.closure("auto").apply(np.asarray(off.vertices) - engine.template[None], on.closure)
    np.testing.assert_allclose(np.asarray(on.vertices) - engine.template[None], expected, atol=1e-6)
    _detector_says(engine, False)
    none = engine.decode(clip)
    assert np.all(none.closure == 0.0)
    np.testing.assert_array_equal(np.asarray(none.vertices), np.asarray(off.vertices))


def test_no_closure_without_a_detector_or_the_bundled_face(tmp_path, speech):
    plain = Engine.from_checkpoint(tiny_checkpoint(tmp_path / "plain"))
    assert plain.closure("auto") is None and plain.infer(speech).closure is None
    sphere = np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32) * 0.05
    other = Engine.from_checkpoint(tiny_checkpoint(tmp_path / "other", template=sphere,
                                                   model_options={"closure_head": 4}))
    assert other.closure("auto") is None
    assert Engine.from_checkpoint(tiny_checkpoint(tmp_path / "on", model_options={"closure_head": 4})
                                  ).closure("off") is None


def test_live_frames_are_sealed_like_offline(engine, speech, face):
    from memorytalker.model.streaming import result_from_frames, stream_wav

    _mouth_open(engine, face)
    _detector_says(engine, True)
    clip = engine.encode(speech)
    live = result_from_frames(stream_wav(engine, speech, style=clip.style), engine)
    assert live.closure is not None and np.all(live.closure == 1.0)
    assert np.all(1e3 * face.lip_gap(np.asarray(live.vertices)) < 1.0)
    off = result_from_frames(stream_wav(engine, speech, style=clip.style,
                                        overrides=Overrides(closure="off")), engine)
    assert off.closure is None and (1e3 * face.lip_gap(np.asarray(off.vertices)) > 1.0).any()


def test_closure_detector_weights_survive_the_checkpoint(engine, tmp_path, speech):
    from memorytalker.model.checkpoint import save_checkpoint

    with torch.no_grad():
        engine.model.closure_head.out.weight.normal_(0.0, 1.0)
        engine.model.closure_head.out.bias.zero_()
    path = save_checkpoint(tmp_path / "c.safetensors", engine.model, engine.template, engine.triangles)
    again = Engine.from_checkpoint(path)
    clip = engine.encode(speech)
    np.testing.assert_allclose(again.seal_probability(clip.hidden), engine.seal_probability(clip.hidden),
                               atol=1e-6)
