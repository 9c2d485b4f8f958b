"""Long clips: progressive encoding (first frames early, exact in the end) in the engine and in
the session, decoding at the playhead, the prefetch of the frames ahead."""

import numpy as np
import pytest
import soundfile as sf
import torch

from memorytalker.model.inference import Engine, Overrides
from memorytalker.studio.clock import TimerClock
from memorytalker.studio.jobs import SyncRunner
from memorytalker.studio.session import Session
from memorytalker.testing import ManualRunner

SR = 16000


@pytest.fixture(scope="module")
def engine():
    """The bundled default model on a whisper backbone cut into 2 s windows (real weights;
    a 9 s clip then encodes in 5 steps, as a 10-minute clip does in 30 s windows)."""
    from memorytalker.backbones import load_backbone

    base = Engine.from_checkpoint(None)
    bb = load_backbone(base.config.backbone, chunk_seconds=2.0, overlap_seconds=0.4)
    return Engine(base.model, base.checkpoint, bb)


@pytest.fixture(scope="module")
def speech():
    rng = np.random.default_rng(0)
    t = np.arange(int(9.0 * SR)) / SR
    env = np.clip(np.sin(2 * np.pi * 3.1 * t), 0, None)
    f0 = 120 + 20 * np.sin(2 * np.pi * 0.5 * t)
    wav = env * np.sin(2 * np.pi * np.cumsum(f0) / SR) + 0.01 * rng.standard_normal(t.size)
    return (0.3 * wav).astype(np.float32)


def test_progressive_encoding_ends_exactly_where_encode_does(engine, speech):
    whole = engine.encode(speech)
    steps = list(engine.encode_progressive(speech))
    assert len(steps) >= 3
    lengths = [s.n_frames for s in steps]
    assert lengths == sorted(lengths) and lengths[-1] == whole.n_frames == 270
    assert steps[0].style_preview and not any(s.style_preview for s in steps[1:])
    assert not any(s.complete for s in steps[:-1]) and steps[-1].complete
    assert all(s.total_frames == 270 for s in steps[:-1])
    last = steps[-1]
    assert torch.equal(last.hidden, whole.hidden) and torch.equal(last.content.logits, whole.content.logits)
    assert torch.equal(last.style.features, whole.style.features)
    for s in steps[:-1]:      # the first frames are the whole clip's first frames
        assert torch.equal(s.hidden, whole.hidden[:s.n_frames])
        assert torch.allclose(s.content.logits[0], whole.content.logits[0, :s.n_frames], atol=1e-6)
    # with the whole clip's style, the decoded first frames are the final ones (one decoder
    # window covers this clip: frames are exact once the window's content is all there)
    final = np.asarray(engine.decode(whole).vertices)
    part = engine.decode(steps[1])
    err_mm = np.abs(np.asarray(part.vertices) - final[:steps[1].n_frames]).max() * 1000
    assert err_mm < 1.0


def test_session_shows_the_first_frames_then_the_whole_clip(engine, speech, tmp_path):
    path = tmp_path / "long.wav"
    sf.write(path, speech, SR)
    s = Session(SyncRunner(), TimerClock(), engine=engine)
    seen = []
    s.subscribe("result", lambda r: seen.append(r.n_frames))
    s.open_audio(path)
    assert len(seen) >= 3 and seen[-1] == 270 and seen[0] < 270
    assert seen == sorted(seen)
    assert s.features.complete and not s.encode_pending and s.n_frames == 270
    ref = engine.decode(engine.encode(s.audio))
    assert np.array_equal(np.asarray(s.result.vertices), np.asarray(ref.vertices))
    # a slider move decodes at the playhead first: that chunk is ready when the result arrives
    s.seek(200)
    s.set_style_scale(2.0)
    assert s.result.vertices.is_cached(200)
    np.testing.assert_array_equal(s.result.vertices[200],
                                  engine.decode(s.features, Overrides(style_scale=2.0)).vertices[200])


def test_a_superseded_progressive_load_stops_early(engine, speech, tmp_path):
    a, b = tmp_path / "a.wav", tmp_path / "b.wav"
    sf.write(a, speech, SR)
    sf.write(b, speech[: SR * 2], SR)
    runner = ManualRunner()
    s = Session(runner, TimerClock(), engine=engine)
    steps = []
    real = engine.encode_progressive

    def counting(wav, *args, **kw):
        for f in real(wav, *args, **kw):
            steps.append(f.n_frames)
            if len(steps) == 1:
                s.open_audio(b)       # the user opens another clip meanwhile
            yield f

    engine.encode_progressive = counting
    try:
        s.open_audio(a)
        runner.run(0)                  # a: first step reported, then superseded: stops
        assert len(steps) == 1
        runner.run_all()               # b
    finally:
        del engine.encode_progressive
    assert s.audio_path == b and s.n_frames == 60


def test_prefetch_computes_the_chunks_ahead_of_the_playhead(engine, speech, tmp_path, monkeypatch):
    from memorytalker.model import vertex_track as vt

    monkeypatch.setattr(vt, "CHUNK_SECONDS", 1.0)          # 30-frame chunks
    s = Session(SyncRunner(), TimerClock(), engine=engine)
    s.load_wav(speech, "clip")
    track = s.result.vertices
    assert track.chunk_frames == 30 and track.is_cached(0)
    s.seek(100)                     # the chunk of frame 100 and the next three, in the runner
    assert track.is_cached(100) and track.is_cached(120) and track.is_cached(200)
    assert not track.is_cached(240)
