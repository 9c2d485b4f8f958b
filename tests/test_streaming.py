"""Streaming inference: bounded windows, the same frames whatever the chunking, close to offline.

Measured deviations of the default checkpoint (default StreamConfig: 1.5 s look-back,
1 frame look-ahead + 20 ms, 150 decoder frames, style re-estimated over 4 s every 10
frames), vertices vs offline ``Engine.infer`` of the same audio, 2 CPU threads:

=====================  =========================  ===============================
clip                   vs Engine.infer            vs offline on the stream's time
                       max / lip mean (mm)        base, same style: max / lip mean
=====================  =========================  ===============================
sample.wav (5.5 s)     11.0 / 0.95                8.4 / 0.84
sample_quiet.wav       7.2 / 0.98                 5.5 / 0.79
=====================  =========================  ===============================

The max sits at the fastest lip motion (the default's lips move up to 13 mm per frame on
sample.wav; an earlier default's 11 mm gave 7.5 / 7.3 mm max): the stream sees 53 ms of
future audio, offline sees the whole clip; offline's own time base (``to_frames`` ends on
the last backbone frame, 13 ms late) alone is 6.2 / 6.0 mm max. A stream that fell behind
(8 frames per pass): 8.2 / 0.67 mm.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from memorytalker.backbones import resample_at
from memorytalker.errors import AudioError, MemoryTalkerError
from memorytalker.media.audio import load_audio
from memorytalker.media.face import load_face_asset
from memorytalker.model.inference import Engine, Overrides
from memorytalker.model.streaming import StreamConfig, StreamingEngine, result_from_frames, stream_wav
from memorytalker.paths import sample_audio
from tests.helpers import tone


@pytest.fixture(scope="module")
def tiny(tiny_ckpt):
    return Engine.from_checkpoint(tiny_ckpt)


@pytest.fixture(scope="module")
def default():
    return Engine.from_checkpoint(None)


@pytest.fixture(scope="module")
def speech():
    return tone(1.0, 180.0, noise=0.01, seed=1)


def natural_offline(engine, wav, overrides=Overrides()):
    """Offline inference with mesh frame j on backbone position j * rate / fps (the stream's
    time base) instead of ``to_frames``' align-corners stretch."""
    feats = engine.encode(wav)
    h50 = engine.backbone.hidden_states(wav)
    pos = torch.arange(feats.n_frames, dtype=torch.float64) * engine.backbone.rate / engine.config.fps
    clip = engine.features_from(resample_at(h50, pos), feats.mel, feats.duration_s)
    return clip, engine.decode(clip, overrides)


def stack(frames):
    return np.stack([f.vertices for f in frames])


def test_windows_covering_the_clip_reproduce_offline(tiny, speech):
    """With every window as long as the clip the stream is offline inference, frame by frame
    (the plumbing: time base, positional code offsets, caches, style, decoder rows)."""
    clip, ref = natural_offline(tiny, speech)
    cfg = StreamConfig(lookback_s=30.0, lookahead_frames=60, decoder_frames=540, preroll_s=0.0)
    frames = stream_wav(tiny, speech, cfg, style=clip.style)
    assert [f.index for f in frames] == list(range(ref.n_frames))
    np.testing.assert_allclose(stack(frames), ref.vertices, atol=2e-6, rtol=0)
    np.testing.assert_allclose(np.stack([f.key_address for f in frames]), ref.key_address, atol=1e-5)
    np.testing.assert_allclose(np.stack([f.retrieved for f in frames]), ref.retrieved, atol=1e-5)
    np.testing.assert_allclose(frames[-1].style_weights, ref.style_weights, atol=1e-6)


@pytest.mark.slow
def test_frames_do_not_depend_on_the_chunking(tiny, speech):
    a = stack(stream_wav(tiny, speech, block=533))
    for block in (1, 160, 4000, len(speech)):
        np.testing.assert_array_equal(stack(stream_wav(tiny, speech, block=block)), a)


def test_push_emits_frames_when_their_lookahead_arrived(tiny, speech):
    s = StreamingEngine(tiny, StreamConfig(lookahead_frames=2, margin_s=0.02))
    assert s.latency_s == pytest.approx(s.window_end(0) / 16000)
    got = []
    for i in range(0, 8000, 100):
        got += s.push(speech[i:i + 100])
        # every frame out so far had its whole window, and no frame was held back
        assert all(f.audio_end <= s.n_samples for f in got)
        assert s.window_end(s.next_frame) > s.n_samples
    assert [f.index for f in got] == list(range(len(got)))
    rest = s.flush()
    assert len(got) + len(rest) == 15             # n_frames_for(8000) at 30 fps
    with pytest.raises(MemoryTalkerError, match="ended"):
        s.push(speech[:10])


@pytest.mark.slow
def test_memory_is_bounded(tiny, speech):
    cfg = StreamConfig(lookback_s=0.5, style_window_s=0.5, decoder_frames=10)
    s = StreamingEngine(tiny, cfg)
    long = np.tile(speech, 6)
    for i in range(0, long.size, 533):
        s.push(long[i:i + 533])
    assert s._buf.size <= 0.5 * 16000 + 5 * s.hop
    assert len(s._cache) <= 10


def test_overrides_apply_to_the_next_frames(tiny, speech):
    s = StreamingEngine(tiny)
    first = s.push(speech[:8000])
    s.overrides = Overrides(style_scale=2.5, slot_weights=((1, 0.0),))
    later = s.push(speech[8000:])
    assert first and later
    assert all(f.style_scale != 2.5 for f in first)
    assert all(f.style_scale == 2.5 and f.style_weights[1] == 0.0 for f in later)
    s.overrides = Overrides(generic=True)
    last = s.flush()
    assert all(np.all(f.style_weights == 1.0) for f in last)


def test_bad_input_is_refused(tiny, speech):
    s = StreamingEngine(tiny)
    bad = speech[:1000].copy()
    bad[5] = np.nan
    with pytest.raises(AudioError, match="NaN"):
        s.push(bad)
    assert s.n_samples == 0                        # nothing was taken in
    with pytest.raises(MemoryTalkerError, match="lookahead_frames"):
        StreamConfig(lookahead_frames=-1)
    with pytest.raises(MemoryTalkerError, match="lookback_s"):
        StreamConfig(lookback_s=0.0)
    assert StreamingEngine(tiny).flush() == []     # no audio: no frame


def test_take_as_result(tiny, speech):
    frames = stream_wav(tiny, speech)
    r = result_from_frames(frames, tiny)
    assert r.n_frames == len(frames) and r.vertices.shape == (len(frames), *tiny.template.shape)
    np.testing.assert_array_equal(r.key_address[3], frames[3].key_address)
    assert not r.vertices.flags.writeable
    with pytest.raises(MemoryTalkerError, match="no frames"):
        result_from_frames([], tiny)


@pytest.mark.slow
def test_default_model_close_to_offline(default):
    """The figures of the module docstring, with margin."""
    face = load_face_asset()
    wav = load_audio(sample_audio())
    ref = default.infer(wav)
    live = stack(stream_wav(default, wav))
    assert live.shape == ref.vertices.shape
    d = np.linalg.norm(live - ref.vertices, axis=-1)
    assert d.max() < 0.015 and d[:, face.lip_indices].mean() < 0.0013
    # a stream that fell behind makes up to 8 frames per pass (each with more look-ahead)
    behind = stack(stream_wav(default, wav, StreamConfig(catch_up_frames=8), block=4267))
    db = np.linalg.norm(behind - ref.vertices, axis=-1)
    assert db.max() < 0.011 and db[:, face.lip_indices].mean() < 0.0013
    clip, nat = natural_offline(default, wav)
    same_style = stack(stream_wav(default, wav, style=clip.style))
    dn = np.linalg.norm(same_style - nat.vertices, axis=-1)
    assert dn.max() < 0.013 and dn[:, face.lip_indices].mean() < 0.0011


@pytest.mark.slow
def test_no_start_of_clip_artefact(default):
    """Offline, frame 0 sits at backbone position 0, where a model can open the mouth (the
    sample starts in silence; an early default opened it +2.6 mm over frames 1-3, the
    current one +0.19 mm); the stream's first frame is preceded by its preroll and does
    not jump (-0.43 mm with the current default)."""
    face = load_face_asset()
    wav = load_audio(sample_audio())

    def jump(v):
        gap = face.lip_gap(v) * 1000.0
        return gap[0] - gap[1:4].mean()

    live = stack(stream_wav(default, wav))
    assert abs(jump(live)) < 1.0
    steps = np.linalg.norm(np.diff(live[:, face.lip_indices], axis=0), axis=-1).max(1)
    assert steps[0] <= np.median(steps)
