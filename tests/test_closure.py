"""The bilabial closure step (memorytalker.model.closure) and its place in the decode path."""

import numpy as np
import pytest
import torch

from memorytalker.errors import OverrideError
from memorytalker.media.face import load_face_asset
from memorytalker.model.closure import SEAL_GAP_M, LipRig, bilabial_probability, closure_weights
from memorytalker.model.inference import Engine, Overrides
from memorytalker.phonetics.phones import PHONES
from memorytalker.testing import tiny_checkpoint
from tests.helpers import tone


@pytest.fixture(scope="module")
def rig(face):
    return LipRig.of_face(face)


def _weights(face, **shapes):
    w = np.zeros(face.n_blendshapes, np.float32)
    for name, value in shapes.items():
        w[face.blendshape_index(name)] = value
    return w


def test_seal_closes_an_open_mouth_and_keeps_the_rest(face, rig):
    """An open mouth (jaw, lower lip down, funnel) sealed with weight 1 has the sealed lips'
    gap; weight 0 leaves the frame as it was; a frame already closer stays so; the upper
    face and the jaw do not move."""
    w = np.stack([_weights(face, jawOpen=0.5, mouthLowerDownLeft=0.4, mouthLowerDownRight=0.4, mouthFunnel=0.3),
                  _weights(face, jawOpen=0.3, mouthUpperUpLeft=0.5, mouthUpperUpRight=0.5),
                  _weights(face, jawOpen=0.5),
                  _weights(face, mouthPressLeft=0.5, mouthPressRight=0.5)])
    offsets = face.blend(w) - face.neutral[None]
    gap_open = 1e3 * face.lip_gap(face.neutral[None] + offsets)
    assert gap_open[:3].min() > 5.0 and gap_open[3] < 1e3 * SEAL_GAP_M
    sealed = rig.seal(offsets, np.array([1.0, 1.0, 0.0, 1.0], np.float32), face.neutral)
    gap = 1e3 * face.lip_gap(face.neutral[None] + sealed)
    np.testing.assert_allclose(gap[:2], 1e3 * SEAL_GAP_M, atol=1e-3)   # the sealed lips' gap
    np.testing.assert_array_equal(sealed[2], offsets[2])                # weight 0: untouched
    assert gap[3] == pytest.approx(gap_open[3], abs=1e-4)             # never opened
    lip_line = face.neutral[face.lip_gap_pairs.ravel(), 1].mean()
    upper = face.neutral[:, 1] > lip_line + 0.06          # eyes, brows, forehead
    # (the asset's mouth shapes move the upper face by at most a few tenths of a mm)
    assert np.abs(sealed[:, upper] - offsets[:, upper]).max() < 5e-4
    jaw = np.linalg.norm(face.blendshapes[face.blendshape_index("jawOpen")], axis=1)
    close = np.linalg.norm(face.blendshapes[face.blendshape_index("mouthClose")], axis=1)
    chin = int(np.argmax(np.where(close < 1e-4, jaw, 0.0)))       # moved by the jaw, not by the seal
    assert jaw[chin] > 0.01
    np.testing.assert_allclose(sealed[:2, chin], offsets[:2, chin], atol=5e-4)   # the jaw stays open
    assert rig.seal(offsets, np.zeros(4, np.float32), face.neutral) is offsets


def test_partial_weight_closes_part_way(face, rig):
    offsets = face.blend(_weights(face, jawOpen=0.6)) - face.neutral[None]
    g0 = float(face.lip_gap(face.neutral[None] + offsets)[0])
    for w in (0.0, 0.25, 0.5, 1.0):
        g = float(face.lip_gap(face.neutral[None] + rig.seal(offsets, np.array([w], np.float32), face.neutral))[0])
        assert g == pytest.approx(g0 - w * (g0 - SEAL_GAP_M), abs=1e-6)


def test_closure_weights_from_the_phone_posterior():
    w = closure_weights(np.array([0.0, 0.05, 0.15, 0.25, 1.0]), edge=1.0)
    assert w[0] == 0 and w[1] == 0 and w[3] == 1 and w[4] == 1 and 0.4 < w[2] < 0.6
    blip = closure_weights(np.array([0.0, 0.12, 0.15, 0.0, 0.1, 0.6, 0.9, 0.6, 0.0]))
    np.testing.assert_allclose(blip, [0, 0, 0, 0, 0.15625 * 0.7, 1.0, 1.0, 0.7, 0], atol=1e-6)  # peak < 0.2: not sealed
    assert list(closure_weights(np.array([0.0, 0.9, 0.9, 0.0]))) == [0.0, 1.0, 1.0, 0.0]  # no edges in 2 frames
    logits = np.full((3, len(PHONES)), -10.0)
    logits[0, PHONES.index("m")] = 10.0
    logits[1, PHONES.index("aa")] = 10.0
    logits[2, [PHONES.index("b"), PHONES.index("aa")]] = 10.0
    np.testing.assert_allclose(bilabial_probability(logits), [1.0, 0.0, 0.5], atol=1e-6)


def test_overrides_closure_mode():
    assert Overrides().closure == "auto" and Overrides().to_dict()["closure"] == "auto"
    ov = Overrides(closure="off").with_slot(1, 0.5)
    assert ov.closure == "off" and ov.fitted(1)[0].closure == "off"
    with pytest.raises(OverrideError, match="closure 'sometimes'"):
        Overrides(closure="sometimes")


def test_decode_argv_round_trip():
    import argparse

    from memorytalker.model.decode_options import DecodeOptions, add_decode_arguments, decode_argv, decode_options

    parser = add_decode_arguments(argparse.ArgumentParser(), device=False)
    opts = DecodeOptions(overrides=Overrides(style_scale=1.5, closure="off"))
    assert decode_options(parser.parse_args(decode_argv(opts))).overrides == opts.overrides
    assert decode_argv(DecodeOptions()) == []
    assert decode_options(parser.parse_args([])).overrides.closure == "auto"


@pytest.fixture(scope="module")
def engine(tmp_path_factory):
    path = tiny_checkpoint(tmp_path_factory.mktemp("closure"), output_scale=0.02, n_slots=len(PHONES))
    return Engine.from_checkpoint(path)


@pytest.fixture(scope="module")
def speech():
    return tone(2.0, 180.0, noise=0.01, seed=1)


def _content_head_hears(engine, phone: str):
    """Make the tiny model's content head certain of one phone on every frame."""
    with torch.no_grad():
        engine.model.content_head.weight.zero_()
        bias = torch.full_like(engine.model.content_head.bias, -20.0)
        bias[PHONES.index(phone)] = 20.0
        engine.model.content_head.bias.copy_(bias)


def _mouth_open(engine, face):
    """Make every frame of the tiny model an open mouth of the face's rig (jawOpen 0.5)."""
    with torch.no_grad():
        head = engine.model.decoder.head
        head.weight.zero_()
        head.bias.copy_(torch.from_numpy((face.blend(_weights(face, jawOpen=0.5))[0] - face.neutral).reshape(-1)))


def test_engine_decode_applies_the_closure(engine, speech, face):
    """Where the content head hears /m/ every frame is sealed (offline as the step computes
    it); where it hears /aa/ nothing changes; closure off is the decoder's output."""
    _mouth_open(engine, face)
    _content_head_hears(engine, "m")
    clip = engine.encode(speech)
    off = engine.decode(clip, Overrides(closure="off"))
    on = engine.decode(clip)
    assert off.closure is None
    assert on.closure.shape == (clip.n_frames,) and np.all(on.closure[1:-1] == 1.0)
    np.testing.assert_allclose(on.closure[[0, -1]], 0.7)      # one run: its ends close and open
    assert np.all(1e3 * face.lip_gap(np.asarray(off.vertices)) > 5.0)
    np.testing.assert_allclose(1e3 * face.lip_gap(np.asarray(on.vertices))[1:-1], 1e3 * SEAL_GAP_M, atol=1e-3)
    expected = engine.closure("auto").apply(np.asarray(off.vertices) - engine.template[None], on.closure,
                                            engine.template)
    np.testing.assert_allclose(np.asarray(on.vertices) - engine.template[None], expected, atol=1e-6)
    _content_head_hears(engine, "aa")
    clip = engine.encode(speech)
    none = engine.decode(clip)
    assert np.all(none.closure == 0.0)
    off = engine.decode(clip, Overrides(closure="off"))
    np.testing.assert_array_equal(np.asarray(none.vertices), np.asarray(off.vertices))


def test_no_closure_without_a_phone_head_or_the_bundled_face(tmp_path, speech):
    """The step needs a phone-recognising content head (one logit per phone) and the bundled
    face's rig; 'off' is always off."""
    other_slots = Engine.from_checkpoint(tiny_checkpoint(tmp_path / "slots"))             # 8 slots
    assert other_slots.closure("auto") is None and other_slots.infer(speech).closure is None
    motion = Engine.from_checkpoint(tiny_checkpoint(tmp_path / "motion", n_slots=len(PHONES),
                                                    model_options={"head": "motion"}))
    assert motion.closure("auto") is None
    sphere = np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32) * 0.05
    other = Engine.from_checkpoint(tiny_checkpoint(tmp_path / "other", template=sphere, n_slots=len(PHONES)))
    assert other.closure("auto") is None
    on = Engine.from_checkpoint(tiny_checkpoint(tmp_path / "on", n_slots=len(PHONES)))
    assert on.closure("auto") is not None and on.closure("off") is None


def test_live_frames_are_sealed_like_offline(engine, speech, face):
    from memorytalker.model.streaming import result_from_frames, stream_wav

    _mouth_open(engine, face)
    _content_head_hears(engine, "p")
    clip = engine.encode(speech)
    live = result_from_frames(stream_wav(engine, speech, style=clip.style), engine)
    assert live.closure is not None and np.all(live.closure[1:-1] == 1.0)
    np.testing.assert_allclose(1e3 * face.lip_gap(np.asarray(live.vertices))[1:-1], 1e3 * SEAL_GAP_M, atol=1e-3)
    off = result_from_frames(stream_wav(engine, speech, style=clip.style,
                                        overrides=Overrides(closure="off")), engine)
    assert off.closure is None and (1e3 * face.lip_gap(np.asarray(off.vertices)) > 5.0).all()


def test_the_default_closes_the_bundled_samples_bilabials():
    """The bundled default on the bundled sample (its alignment beside it): closure on seals
    every bilabial (tightest frame <= 2.5 mm), off leaves the decoder's output."""
    from memorytalker.data.alignment import alignment_beside, read_alignment
    from memorytalker.evaluation.speech_proxies import bilabial_tightest
    from memorytalker.media.audio import load_audio
    from memorytalker.paths import default_checkpoint, sample_audio

    engine = Engine.from_checkpoint(default_checkpoint())
    wav = load_audio(sample_audio())
    phones = read_alignment(alignment_beside(sample_audio()))
    clip = engine.encode(wav)
    face = load_face_asset()
    gaps = {mode: bilabial_tightest(
                1e3 * face.lip_gap(np.asarray(engine.decode(clip, Overrides(closure=mode)).vertices)), phones)
            for mode in ("off", "auto")}
    assert len(gaps["auto"]) >= 3 and max(gaps["auto"]) <= 2.5, gaps
    assert all(a <= o + 1e-6 for a, o in zip(gaps["auto"], gaps["off"], strict=True))
