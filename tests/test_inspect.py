"""Memory-slot inspector (memorytalker.studio.inspection) on a tiny real model and hand-made addresses."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from memorytalker.model.inference import Engine, Overrides
from memorytalker.studio import inspection as ins
from memorytalker.testing import textgrid_text
from tests.helpers import face_asset_or_skip, make_synthetic, tone


@pytest.fixture(scope="module")
def engine(tmp_path_factory):
    import torch

    torch.set_num_threads(1)
    from memorytalker.testing import tiny_checkpoint

    return Engine.from_checkpoint(tiny_checkpoint(tmp_path_factory.mktemp("tiny")))


@pytest.fixture(scope="module")
def clip(engine):
    return engine.encode(tone(0.7, 220.0))


@pytest.fixture(scope="module")
def result(engine, clip):
    return engine.decode(clip)


def hand_result(top: list[int], n: int = 3, fps: float = 30.0, rows_per_frame: int = 1):
    """A result-like object whose key address has arg-max ``top[t]`` at frame t."""
    key = np.full((len(top), n), 0.1, dtype=np.float32)
    key[np.arange(len(top)), top] = 0.8
    key = np.repeat(key, rows_per_frame, axis=0)
    return SimpleNamespace(key_address=key, n_frames=len(top), fps=fps)


# -- activations ------------------------------------------------------------------------------


def test_activation_is_key_address_column(result):
    n = result.key_address.shape[1]
    for slot in range(n):
        act = ins.slot_activation(result, slot)
        assert act.shape == (result.n_frames,)
        np.testing.assert_array_equal(act, result.key_address[:, slot])
        assert not act.flags.writeable


def test_top_frames_partition_the_clip(result):
    n = result.key_address.shape[1]
    top = np.argmax(result.key_address, axis=1)
    seen = []
    for slot in range(n):
        frames = ins.top_slot_frames(result, slot)
        assert np.all(top[frames] == slot)
        # each frame's key value for its top slot is the row maximum
        assert np.allclose(result.key_address[frames, slot], result.key_address[frames].max(axis=1))
        segs = ins.top_slot_segments(result, slot)
        assert sum(e - s for s, e in segs) == frames.size
        seen.extend(frames.tolist())
    assert sorted(seen) == list(range(result.n_frames))
    np.testing.assert_array_equal(ins.top_slots(result), top)


def test_segments_hand_made():
    r = hand_result([0, 0, 1, 1, 1, 0, 2, 2])
    assert ins.top_slot_segments(r, 0) == [(0, 2), (5, 6)]
    assert ins.top_slot_segments(r, 1) == [(2, 5)]
    assert ins.top_slot_segments(r, 2) == [(6, 8)]
    np.testing.assert_array_equal(ins.top_slot_frames(r, 0), [0, 1, 5])
    assert ins.segments_from_mask([]) == []
    assert ins.segments_from_mask([1, 1, 1]) == [(0, 3)]
    assert ins.segments_from_mask([0, 1, 0, 1]) == [(1, 2), (3, 4)]


def test_dense_content_rows_are_averaged_per_frame():
    r = hand_result([2, 0, 1], rows_per_frame=2)
    assert ins.frame_key_address(r).shape == (3, 3)
    assert ins.top_slot_segments(r, 0) == [(1, 2)]
    np.testing.assert_allclose(ins.slot_activation(r, 2), [0.8, 0.1, 0.1])


def test_bad_slot_raises(result):
    n = result.key_address.shape[1]
    with pytest.raises(ins.SlotError, match="out of range"):
        ins.slot_activation(result, n)
    with pytest.raises(ValueError):
        ins.top_slot_frames(result, -1)


# -- phones -----------------------------------------------------------------------------------


def test_phones_for_slot_from_intervals_and_labels():
    from memorytalker.phonetics.phones import PHONE_INDEX

    r = hand_result([0, 0, 1, 1, 1, 0, 2, 2])      # 30 fps: frame k centre (k + .5)/30
    phones = [("aa", 0.0, 2 / 30), ("m", 2 / 30, 4 / 30), ("p", 4 / 30, 6 / 30), ("sil", 6 / 30, 1.0)]
    assert ins.phones_for_slot(r, 1, phones) == {"m": 2, "p": 1}
    assert ins.phones_for_slot(r, 0, phones) == {"aa": 2, "p": 1}
    assert ins.phones_for_slot(r, 2, phones) == {"sil": 2}
    assert ins.phones_for_slot(r, 1, None) == {}
    labels = np.array([PHONE_INDEX[p] for p in ["aa", "aa", "m", "m", "p", "p", "sil", "sil"]], dtype=np.int64)
    assert ins.phones_for_slot(r, 1, labels) == {"m": 2, "p": 1}
    # a short label track: the missing tail counts as silence
    assert ins.phones_for_slot(r, 2, labels[:6]) == {"sil": 2}


# -- style weights ----------------------------------------------------------------------------


def test_slot_style_weights(engine, clip, result):
    other = engine.decode(clip, Overrides().with_slot(3, 0.5))
    generic = engine.decode(clip, Overrides(generic=True))
    w = ins.slot_style_weights({"a": result, "b": other, "g": generic}, 3)
    pred = float(result.predicted_style_weights[3])
    assert w["a"] == pytest.approx((pred, pred))
    assert w["b"] == pytest.approx((pred, 0.5))
    assert w["g"] == pytest.approx((pred, 1.0))


# -- slot alone -------------------------------------------------------------------------------


def test_slot_alone_mesh_shapes_and_differs(engine, clip, result):
    a = ins.slot_alone_mesh(engine, clip, 1)
    b = ins.slot_alone_mesh(engine, clip, 2)
    v = engine.config.n_vertices
    assert a.vertices.shape == (v, 3) and a.offsets.shape == (v, 3) and a.displacement_mm.shape == (v,)
    assert a.frames.shape == (engine.config.period, v, 3)
    assert np.all(np.isfinite(a.displacement_mm)) and a.max_mm > 0
    assert a.max_mm == pytest.approx(float(a.displacement_mm.max()))
    np.testing.assert_allclose(a.displacement_mm, np.linalg.norm(a.offsets, axis=1) * 1000, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(a.vertices, engine.template + a.offsets, atol=1e-6)
    assert np.abs(a.vertices - b.vertices).max() > 1e-6
    assert a.label == engine.slot_labels[1]
    # default weight: the clip's predicted w_s[slot]; recalled feature = w * M[slot]
    assert a.weight == pytest.approx(float(result.predicted_style_weights[1]), rel=1e-5)
    np.testing.assert_allclose(a.retrieved, a.weight * result.generic_memory[1], rtol=1e-5, atol=1e-6)


def test_slot_alone_weight_and_baselines(engine, clip):
    # weight 0 relative to the no-memory decode: nothing is added
    z = ins.slot_alone_mesh(engine, clip, 0, weight=0.0, baseline="no_memory")
    assert z.max_mm == pytest.approx(0.0, abs=1e-9)
    # a non-zero weight adds motion on top of the text features
    m = ins.slot_alone_mesh(engine, clip, 0, weight=2.0, baseline="no_memory")
    assert m.max_mm > 0 and m.weight == 2.0
    g = ins.slot_alone_mesh(engine, clip, 0, overrides=Overrides(generic=True))
    assert g.weight == 1.0
    c = ins.slot_alone_mesh(engine, clip, 0, text="clip")
    assert c.frames.shape[0] == clip.n_frames and np.all(np.isfinite(c.displacement_mm))
    with pytest.raises(ins.SlotError):
        ins.slot_alone_mesh(engine, clip, 0, text="other")
    with pytest.raises(ins.SlotError):
        ins.slot_alone_mesh(engine, clip, 0, n_frames=0)


def test_slot_summary_bundles(engine, clip, result):
    slot = int(np.argmax(result.key_address, axis=1)[0])
    phones = [("aa", 0.0, 0.3), ("m", 0.3, 1.0)]
    s = ins.slot_summary(engine, clip, result, slot, phones=phones)
    np.testing.assert_array_equal(s.activation, result.key_address[:, slot])
    np.testing.assert_array_equal(s.top_frames, ins.top_slot_frames(result, slot))
    assert sum(s.phones.values()) == s.top_frames.size >= 1
    assert s.segments[0][0] == 0
    assert s.segments_s()[0][0] == 0.0
    assert s.top_fraction == pytest.approx(s.top_frames.size / result.n_frames)
    assert s.used_weight == pytest.approx(float(result.style_weights[slot]))
    assert s.alone.slot == slot and s.label == engine.slot_labels[slot]
    # overrides of the result reach the alone-mesh
    r2 = engine.decode(clip, Overrides().with_slot(slot, 0.25))
    assert ins.slot_summary(engine, clip, r2, slot).alone.weight == pytest.approx(0.25)


def test_result_is_frozen_dataclass(result):
    # slot functions accept replaced results (e.g. an edited key address)
    key = np.zeros_like(result.key_address)
    key[:, 2] = 1.0
    r = dataclasses.replace(result, key_address=key)
    assert ins.top_slot_segments(r, 2) == [(0, result.n_frames)]


def test_phones_for_audio_reads_the_corpus(tmp_path):
    """The inspector's phone timings come from the corpus reader, not a second parser."""
    asset, asset_path = face_asset_or_skip()
    made = make_synthetic(tmp_path / "synth", asset, asset_path)
    utt = made["meta"]["utterances"][0]
    phones = ins.phones_for_audio(tmp_path / "synth" / "wav" / f"{utt['id']}.wav")
    assert phones == [(p, float(s), float(e)) for p, s, e in utt["phones"]]
    assert ins.phones_for_audio(tmp_path / "synth" / "wav" / "nobody_sentence01.wav") is None
    assert ins.phones_for_audio(tmp_path / "elsewhere.wav") is None and ins.phones_for_audio(None) is None
    (tmp_path / "synth" / "metadata.json").write_text("{broken")
    assert ins.phones_for_audio(tmp_path / "synth" / "wav" / f"{utt['id']}.wav") is None


def test_phones_sidecar_beside_any_clip(tmp_path):
    import json

    from memorytalker.data.alignment import read_alignment
    from memorytalker.errors import MemoryTalkerError

    clip = tmp_path / "take3.wav"
    rows = [["sil", 0.0, 0.1], ["m", 0.1, 0.25], ["aa", 0.25, 0.5]]
    (tmp_path / "take3.phones.json").write_text(json.dumps(rows))
    assert ins.phones_for_audio(clip) == [(p, s, e) for p, s, e in rows]
    (tmp_path / "take3.phones.json").write_text(json.dumps({"phones": rows[:1]}))
    assert ins.phones_for_audio(clip) == [("sil", 0.0, 0.1)]
    for bad, why in (([["zz", 0, 1]], "unknown phone"), ([["m", 1, 0]], "bad times"),
                     ([["m", 0]], r"not \[phone"), ("{", "not a readable")):
        (tmp_path / "take3.phones.json").write_text(bad if isinstance(bad, str) else json.dumps(bad))
        with pytest.raises(MemoryTalkerError, match=why):
            read_alignment(tmp_path / "take3.phones.json", require_phone=False)
        assert ins.phones_for_audio(clip) is None          # logged, no crash


def test_an_aligners_textgrid_beside_the_clip_gives_its_phones(tmp_path):
    """Montreal Forced Aligner / Praat write CLIP.TextGrid beside CLIP.wav: the studio reads its
    phone tier (ARPAbet mapped to the inventory); a CLIP.phones.json beside it comes first."""
    import json

    clip = tmp_path / "take4.wav"
    assert ins.phones_for_audio(clip) is None
    (tmp_path / "take4.TextGrid").write_text(textgrid_text(
        {"phones": [(0.0, 0.2, ""), (0.2, 0.45, "M"), (0.45, 0.7, "AA1")]}))
    assert ins.phones_for_audio(clip) == [("sil", 0.0, 0.2), ("m", 0.2, 0.45), ("aa", 0.45, 0.7)]
    (tmp_path / "take4.phones.json").write_text(json.dumps([["b", 0.0, 0.7]]))
    assert ins.phones_for_audio(clip) == [("b", 0.0, 0.7)]


def test_region_motion_and_arrows_name_what_a_slot_moves(engine, clip):
    from memorytalker.media.face import face_regions

    m = ins.slot_alone_mesh(engine, clip, 3)
    rows = ins.region_motion(m, engine.template, top=20, min_mm=0.0)
    regions = face_regions(engine.template)
    names = np.asarray(regions.names)[regions.labels]
    for name, mx, mean in rows:
        d = m.displacement_mm[names == name]
        assert mx == pytest.approx(float(d.max()), rel=1e-6) and mean == pytest.approx(float(d.mean()), rel=1e-5)
    assert [r[1] for r in rows] == sorted((r[1] for r in rows), reverse=True)
    assert rows[0][1] == pytest.approx(m.max_mm, rel=1e-6)  # the top region holds the maximum
    assert len(ins.region_motion(m, engine.template, top=2)) <= 2
    idx, off = ins.motion_arrows(m, count=25)
    assert 0 < idx.size <= 25 and off.shape == (idx.size, 3)
    np.testing.assert_allclose(off, m.offsets[idx])
    assert m.displacement_mm[idx].min() >= 0.25 * m.max_mm - 1e-6
    assert int(np.argmax(m.displacement_mm)) in idx          # the largest motion has an arrow


# -- every slot's effect on the lips: "which slot closes the lips?" ---------------------------


def test_slot_effects_are_the_slot_alone_meshes_lip_gaps(engine, clip):
    """Each row is the slot-alone mesh's lip gap minus the neutral face's (signed, mm), its
    memory row's share is the same decode minus the one with w_s[slot] = 0, and its regions
    are the alone mesh's displacement maxima: computed in batches, equal to one at a time."""
    from memorytalker.media.face import bundled_face_for, face_regions

    face = bundled_face_for(engine.template.shape[0])
    effects = ins.slot_effects(engine, clip, chunk=3)
    assert [e.slot for e in effects] == list(range(engine.config.n_slots))
    regions = face_regions(engine.template)
    for e in effects:
        alone = ins.slot_alone_mesh(engine, clip, e.slot)
        mem = ins.slot_alone_mesh(engine, clip, e.slot, baseline="no_memory")
        gap = 1000.0 * (face.lip_gap(alone.vertices)[0] - face.lip_gap(engine.template)[0])
        own = 1000.0 * (face.lip_gap(mem.vertices)[0] - face.lip_gap(mem.vertices - mem.offsets)[0])
        assert e.lip_gap_mm == pytest.approx(gap, abs=1e-4)
        assert e.memory_lip_gap_mm == pytest.approx(own, abs=1e-4)
        assert e.weight == pytest.approx(alone.weight, rel=1e-6) and e.label == alone.label
        assert e.max_mm == pytest.approx(alone.max_mm, rel=1e-4)
        region = e.regions[e.top_region]
        assert region == pytest.approx(e.max_mm, rel=1e-6)
        i = regions.names.index("lower lip")
        assert e.regions["lower lip"] == pytest.approx(
            float(alone.displacement_mm[regions.labels == i].max()), rel=1e-4)
    # a slot whose weight is 0 adds nothing through its memory row
    zero = ins.slot_effects(engine, clip, overrides=Overrides().with_slot(2, 0.0), slots=[2])[0]
    assert zero.memory_lip_gap_mm == pytest.approx(0.0, abs=1e-6) and zero.weight == 0.0
    with pytest.raises(ins.SlotError):
        ins.slot_effects(engine, clip, slots=[engine.config.n_slots])


def _effect(slot, lip, mem, regions):
    return ins.SlotEffect(slot=slot, label=str(slot), weight=1.0, lip_gap_mm=lip,
                          memory_lip_gap_mm=mem, regions=regions,
                          top_region=max(regions, key=regions.get), max_mm=max(regions.values()))


def test_rank_slots_by_lips_and_by_region():
    rows = [_effect(0, 5.0, 4.0, {"chin": 1.0, "lower lip": 3.0}),
            _effect(1, -0.5, -0.1, {"chin": 6.0, "lower lip": 0.5}),
            _effect(2, 0.2, -0.9, {"chin": 2.0, "lower lip": 9.0}),
            _effect(3, 0.2, 0.3, {"chin": 2.0, "lower lip": 1.0})]
    order = lambda by: [e.slot for e in ins.rank_slots(rows, by)]  # noqa: E731
    assert order("closes the lips most") == [1, 2, 3, 0]          # ties in slot order
    assert order("opens the lips most") == [0, 2, 3, 1]
    assert order("memory row closes most") == [2, 1, 3, 0]
    assert order("memory row opens most") == [0, 3, 1, 2]
    assert order("moves the face most") == [2, 1, 0, 3]
    assert order("chin") == [1, 2, 3, 0]
    assert order("lower lip") == [2, 0, 3, 1]
    assert order("slot order") == [0, 1, 2, 3]
    # another mesh (no lip pairs): those slots go last in a lip ranking
    rows.append(_effect(4, None, None, {"chin": 0.0, "lower lip": 0.0}))
    assert order("closes the lips most")[-1] == 4 and order("opens the lips most")[-1] == 4
    assert rows[4].effect() == "" and rows[1].effect().startswith("closes the lips: lip gap -0.50 mm")
    with pytest.raises(ins.SlotError, match="cannot rank"):
        ins.rank_slots(rows, "ears")


def test_clip_lip_effect_at_the_slots_top_frames(engine, clip, result):
    from memorytalker.media.face import bundled_face_for

    face = bundled_face_for(engine.template.shape[0])
    slot = int(np.argmax(result.key_address, axis=1)[0])
    c = ins.clip_lip_effect(engine, clip, result, slot)
    np.testing.assert_array_equal(c.frames, ins.top_slot_frames(result, slot))
    assert c.gap_mm == pytest.approx(1000.0 * face.lip_gap(result.vertices[c.frames]).mean(), abs=1e-4)
    without = engine.decode(clip, Overrides().with_slot(slot, 0.0))
    assert c.without_mm == pytest.approx(1000.0 * face.lip_gap(without.vertices[c.frames]).mean(), abs=1e-4)
    assert c.change_mm == pytest.approx(c.gap_mm - c.without_mm)
    # its weight already 0: setting it to 0 changes nothing
    r0 = engine.decode(clip, Overrides().with_slot(slot, 0.0))
    assert ins.clip_lip_effect(engine, clip, r0, slot).change_mm == pytest.approx(0.0, abs=1e-6)
    # the generic memory (weights 1): the slot set to 0 on top of ones
    rg = engine.decode(clip, Overrides(generic=True))
    g = ins.clip_lip_effect(engine, clip, rg, slot)
    ones = Overrides(slot_weights=tuple((k, 1.0) for k in range(engine.config.n_slots)))
    np.testing.assert_allclose(engine.decode(clip, ones).vertices, rg.vertices, atol=1e-6)
    assert np.isfinite(g.change_mm)
    never = [k for k in range(engine.config.n_slots) if ins.top_slot_frames(result, k).size == 0]
    if never:
        e = ins.clip_lip_effect(engine, clip, result, never[0])
        assert e.frames.size == 0 and np.isnan(e.gap_mm)
