"""Long clips: the lazily computed vertex track, windowed decoding, streamed writers, float16."""

import numpy as np
import pytest
import soundfile as sf
import torch

from memorytalker.model import vertex_track as vt
from memorytalker.model.inference import Engine, Overrides
from memorytalker.model.vertex_track import VertexTrack, float16_error_mm
from memorytalker.testing import tiny_checkpoint
from tests.helpers import tone


def _template(n_vertices):
    return np.linspace(-0.1, 0.1, n_vertices * 3, dtype=np.float32).reshape(-1, 3)


def _track(data, chunk=4, storage="float32"):
    tpl = _template(data.shape[1])
    calls = []

    def compute(a, b):
        calls.append((a, b))
        return data[a:b] - tpl[None]

    return VertexTrack(tpl, data.shape[0], compute, chunk_frames=chunk, storage=storage), calls


def test_track_indexes_like_the_array_it_stands_for():
    rng = np.random.default_rng(0)
    data = rng.normal(size=(11, 5, 3)).astype(np.float32)
    tr, calls = _track(data)
    full = np.asarray(tr)
    np.testing.assert_allclose(full, data, atol=1e-6)
    assert tr.shape == (11, 5, 3) and len(tr) == 11 and tr.dtype == np.float32 and tr.ndim == 3
    assert not tr.flags.writeable and not tr[3].flags.writeable
    for key in (0, 3, -1, slice(2, 9), slice(None, None, 3), slice(9, 2), (slice(1, 5), 2),
                (4, slice(0, 2)), (slice(None), np.array([0, 4]), 1), np.array([7, 0, 7]),
                np.arange(11) % 2 == 0):
        np.testing.assert_array_equal(tr[key], full[key])
    with pytest.raises(IndexError):
        tr[11]
    assert sorted(set(calls)) == [(0, 4), (4, 8), (8, 11)]   # chunk bounds, each computed once
    blocks = list(tr.iter_chunks(2, 10))
    assert [(a, b) for a, b, _ in blocks] == [(2, 4), (4, 8), (8, 10)]
    c = tr.copy()
    c[0] = 0.0          # a writable copy, the track is unchanged
    np.testing.assert_array_equal(tr[0], full[0])


def test_a_scan_that_does_not_keep_leaves_the_cache_as_it_was():
    data = np.random.default_rng(1).normal(size=(11, 5, 3)).astype(np.float32)
    tr, calls = _track(data)
    tr[5]                                               # the playhead's chunk (frames 4-7)
    blocks = [off for _, _, off in tr.iter_chunks(keep=False)]
    np.testing.assert_allclose(np.concatenate(blocks) + tr.template, data, atol=1e-6)
    assert calls == [(4, 8), (0, 4), (8, 11)]           # the cached chunk was not recomputed
    assert tr.is_cached(5) and not tr.is_cached(0) and not tr.is_cached(10)
    list(tr.iter_chunks())
    assert tr.is_cached(0) and tr.is_cached(10) and len(calls) == 5


@pytest.mark.slow
def test_cache_is_bounded_and_shared(monkeypatch):
    data = np.random.default_rng(1).normal(size=(40, 7, 3)).astype(np.float32)
    monkeypatch.setattr(vt.chunk_cache, "max_bytes", 3 * 4 * 7 * 3 * 4)   # three chunks of 4 frames
    tr, calls = _track(data)
    first = tr[0].copy()
    for t in range(40):
        tr[t]
    assert vt.chunk_cache.nbytes <= vt.chunk_cache.max_bytes
    assert tr.is_cached(39) and not tr.is_cached(0)
    n = len(calls)
    tr[0]                           # evicted: computed again, same values
    assert len(calls) == n + 1
    np.testing.assert_array_equal(tr[0], first)
    assert tr.prefetch(20, ahead=1) == 2 and tr.prefetch(20, ahead=1) == 0
    assert tr.prefetch(0, ahead=3, cancelled=lambda: True) == 0
    del tr
    import gc

    gc.collect()
    assert vt.chunk_cache.nbytes == 0   # a dropped track leaves nothing in the cache


def test_float16_storage_error_is_within_the_stated_bound():
    rng = np.random.default_rng(2)
    data = _template(50)[None] + rng.uniform(-0.03, 0.03, size=(9, 50, 3)).astype(np.float32)
    tr16, _ = _track(data, storage="float16")
    tr32, _ = _track(data)
    offsets = np.asarray(tr32) - tr32.template[None]
    err_mm = np.abs(np.asarray(tr16) - np.asarray(tr32)).max() * 1000
    bound = float16_error_mm(np.abs(offsets).max())
    assert 0 < err_mm <= bound * 1.01 + 1e-6
    assert bound < 0.01      # under 10 micrometres for offsets up to 32 mm


@pytest.fixture(scope="module")
def long_engine(tmp_path_factory):
    """A tiny model whose decoder windows (90 frames) and track chunks (40 frames) are short,
    so a 20 s clip has many of both."""
    import dataclasses

    from memorytalker.model.checkpoint import build_model, load_checkpoint

    path = tiny_checkpoint(tmp_path_factory.mktemp("long"))
    ckpt = load_checkpoint(path)
    ckpt = dataclasses.replace(ckpt, config=dataclasses.replace(ckpt.config, max_frames=90))
    return Engine(build_model(ckpt), ckpt)


@pytest.fixture(scope="module")
def long_speech():
    return tone(20.0, 180.0)


def test_windowed_decoding_around_any_frame_equals_the_full_decode(long_engine, long_speech, monkeypatch):
    monkeypatch.setattr(vt, "CHUNK_SECONDS", 40 / 30)
    engine = long_engine
    clip = engine.encode(long_speech)
    ov = Overrides(style_scale=1.7)
    whole = np.asarray(engine.decode(clip, ov).vertices)
    assert whole.shape[0] == 600 and engine.decode(clip, ov).vertices.chunk_frames == 40
    for playhead in (0, 301, 599, 45, 180):
        r = engine.decode(clip, ov, at_frame=playhead)
        assert r.vertices.is_cached(playhead)
        assert np.array_equal(r.vertices[playhead], whole[playhead])     # bit for bit
        lo = max(0, playhead - 30)
        assert np.array_equal(r.vertices[lo:playhead + 30], whole[lo:playhead + 30])
    # against the model's one-call path (all windows, the head on all frames at once)
    with torch.inference_mode():
        w, _ = engine.style_weights(clip, ov)
        ref = engine.model.decode(clip.content, w[None]).offsets[0].numpy() + engine.template[None]
    assert np.abs(ref - whole).max() * 1000 < 1e-4   # mm: float32 round-off of the chunked head


def test_infer_float16_and_streamed_npz(long_engine, long_speech, tmp_path, monkeypatch):
    from memorytalker.media.writers import export_internals_npz, export_vertices_npy

    monkeypatch.setattr(vt, "CHUNK_SECONDS", 40 / 30)
    r = long_engine.infer(long_speech[:16000 * 5])
    exact = np.asarray(r.vertices)
    export_internals_npz(r, tmp_path / "a.npz", vertices=True)
    export_internals_npz(r, tmp_path / "h.npz", vertices=True, float16=True)
    export_vertices_npy(r, tmp_path / "v.npy")
    a, h = np.load(tmp_path / "a.npz"), np.load(tmp_path / "h.npz")
    assert np.array_equal(a["vertices"], exact) and "offsets" not in a.files
    assert h["offsets"].dtype == np.float16 and "vertices" not in h.files
    back = h["template"][None] + h["offsets"].astype(np.float32)
    bound = float16_error_mm(np.abs(exact - r.template[None]).max())
    assert np.abs(back - exact).max() * 1000 <= bound * 1.01 + 1e-6
    assert np.array_equal(np.load(tmp_path / "v.npy").reshape(exact.shape), exact)
    assert (tmp_path / "h.npz").stat().st_size < 0.7 * (tmp_path / "a.npz").stat().st_size


def test_cli_infer_float16(tmp_path):
    from memorytalker.cli import main

    ckpt = tiny_checkpoint(tmp_path / "m")
    wav = tmp_path / "a.wav"
    sf.write(wav, (0.2 * np.sin(np.arange(16000) * 0.07)).astype(np.float32), 16000)
    out = tmp_path / "o.npz"
    assert main(["infer", str(wav), "--checkpoint", str(ckpt), "--float16", "-o", str(out)]) == 0
    z = np.load(out)
    assert z["offsets"].shape == (30, z["template"].shape[0], 3) and z["offsets"].dtype == np.float16
