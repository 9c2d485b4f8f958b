"""The release variant's pieces: frame rules, exact chunked CNN, long clips, config checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from memorytalker.config import BackboneConfig, ModelConfig, timing_for
from memorytalker.errors import MemoryTalkerError
from memorytalker.model import speech

DATA = Path(__file__).parent / "data" / "release_tiny"


@pytest.fixture(scope="module")
def hubert():
    import json

    torch.manual_seed(0)
    return speech.build_hubert(json.loads((DATA / "hubert_config.json").read_text())).eval()


def test_release_frame_counts():
    # VOCASET int(T50 / 50 * 30): 3 s -> T50 149 -> 89, 10 s -> 499 -> 299; BIWI: T50 // 2
    assert speech.release_frame_count(149, 30.0) == 89 and speech.release_frame_count(499, 30.0) == 299
    assert speech.release_frame_count(99, 25.0) == 49 and speech.release_frame_count(100, 25.0) == 50


def test_frame_rule_interpolates_vocaset_and_trims_biwi():
    cnn = torch.arange(5.0).reshape(1, 5, 1).repeat(1, 1, 2)
    v = speech.frame_rule(cnn, 3, 1)  # align_corners: positions 0, 2, 4
    assert v[0, :, 0].tolist() == [0.0, 2.0, 4.0]
    b = speech.frame_rule(cnn, 2, 2)  # odd T50: last frame dropped, 2T = 4 kept
    assert b[0, :, 0].tolist() == [0.0, 1.0, 2.0, 3.0]
    longer = speech.frame_rule(cnn, 3, 2)  # GT longer than the audio: last frame repeated
    assert longer[0, :, 0].tolist() == [0.0, 1.0, 2.0, 3.0, 3.0, 3.0]


def test_cnn_in_blocks_equals_one_pass(hubert):
    wav = torch.from_numpy(np.random.default_rng(0).standard_normal(16000 * 3).astype(np.float32))
    with torch.inference_mode():
        whole = hubert.feature_extractor(wav[None]).transpose(1, 2)[0]
        blocks = speech.cnn_features(hubert, wav, block_frames=40)
        assert torch.equal(speech.cnn_features(hubert, wav), whole)  # fits one block: the plain call
    assert blocks.shape == whole.shape == (speech.conv_frames(hubert, wav.shape[0]), 32)
    torch.testing.assert_close(blocks, whole, atol=2e-5, rtol=1e-5)


def test_long_clip_runs_in_transformer_windows(tmp_path):
    from memorytalker.model.inference import Engine
    from memorytalker.model.release_import import import_release

    out = tmp_path / "r.safetensors"
    import_release(DATA / "vocaset" / "state_dict.pth", out, dataset="vocaset",
                   template=np.load(DATA / "template.npy"), hubert_config=DATA / "hubert_config.json")
    engine = Engine.from_checkpoint(out)
    wav = (0.1 * np.random.default_rng(3).standard_normal(16000 * 25)).astype(np.float32)
    r = engine.infer(wav)  # 25 s: beyond the release's 21 s table and the 20 s window
    t50 = speech.conv_frames(engine.model.hubert, wav.size)
    assert r.n_frames == speech.release_frame_count(t50, 30.0) == 749
    assert np.isfinite(r.vertices).all()
    short = engine.infer(wav[: 16000 * 10])  # one pass; the windowed run agrees where context matters little
    corr = np.corrcoef(short.content_logits[:200].ravel(), r.content_logits[:200].ravel())[0, 1]
    assert corr > 0.9


def test_release_config_checks():
    with pytest.raises(MemoryTalkerError, match="variant 'nope'"):
        ModelConfig(n_vertices=3, variant="nope")
    with pytest.raises(MemoryTalkerError, match="backbone.name must be 'hubert'"):
        ModelConfig(n_vertices=3, variant="release", backbone=BackboneConfig(name="whisper-tiny"))
    assert timing_for("biwi") == {"fps": 25.0, "period": 25, "frames_per_content": 2}
    with pytest.raises(MemoryTalkerError, match="no known frame rate"):
        timing_for("auto")


def test_release_mel_matches_its_definition():
    """HTK filterbank rows sum like torchaudio's (peak 1, unnormalised) and the dB floor."""
    from memorytalker.media.audio import htk_mel_filterbank, release_log_mel

    fb = htk_mel_filterbank()
    assert fb.shape == (201, 80) and float(fb.max()) <= 1.0 and float(fb.max()) > 0.9
    mel = release_log_mel(torch.zeros(1600))
    assert mel.shape == (11, 80) and torch.all(mel == -100.0)  # 10 log10(1e-10)


def test_cnn_as_gemms_is_the_same_cnn(hubert):
    """The reduced-precision CNN path (time-major GEMMs) computes the same function: exact to
    float32 round-off in float32, bfloat16 rounding in bfloat16; also in blocks."""
    wav = torch.from_numpy(np.random.default_rng(1).standard_normal(16000 * 2).astype(np.float32))
    with torch.inference_mode():
        ref = hubert.feature_extractor(wav[None]).transpose(1, 2)[0]
        f32 = speech.cnn_gemm(hubert, wav, dtype=torch.float32)
        blocks = speech.cnn_gemm(hubert, wav, block_frames=30, dtype=torch.float32)
        bf16 = speech.cnn_gemm(hubert, wav, dtype=torch.bfloat16)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            auto = speech.cnn_features(hubert, wav)
    scale = float(ref.abs().max())
    assert float((f32 - ref).abs().max()) < 1e-5 * scale
    assert float((blocks - ref).abs().max()) < 1e-4 * scale
    err = float((bf16 - ref).abs().max())
    assert 1e-5 * scale < err < 3e-2 * scale  # bfloat16 rounding, not float32
    assert torch.equal(auto, bf16) and auto.dtype == torch.float32


def test_bfloat16_engine_stays_close_to_float32(tmp_path):
    from memorytalker.model.inference import Engine
    from memorytalker.model.release_import import import_release

    out = tmp_path / "r.safetensors"
    import_release(DATA / "vocaset" / "state_dict.pth", out, dataset="vocaset",
                   template=np.load(DATA / "template.npy"), hubert_config=DATA / "hubert_config.json")
    wav = (0.1 * np.random.default_rng(4).standard_normal(32000)).astype(np.float32)
    a = Engine.from_checkpoint(out).infer(wav)
    b = Engine.from_checkpoint(out, precision="bfloat16").infer(wav)
    assert b.vertices.dtype == np.float32 and b.key_address.dtype == np.float32
    dev = float(np.abs(np.asarray(a.vertices) - np.asarray(b.vertices)).max())
    # an approximation (opt-in; bench/inference.py --release reports it on the full-size
    # model): on this tiny random model ~12 % of the largest offset
    assert 0 < dev < 0.25 * float(np.abs(np.asarray(a.offsets)).max())
    np.testing.assert_allclose(b.key_address.sum(1), 1.0, atol=1e-5)
    with pytest.raises(MemoryTalkerError, match="precision 'float16'"):
        Engine.from_checkpoint(out, precision="float16")


def test_small_op_stages_run_with_one_thread_and_restore_the_count(tmp_path):
    """The style encoder, decoder and vertex head run with SMALL_OP_THREADS intra-op threads
    (OpenMP fork/join on shared cores made them 20x slower with 2); the count is restored."""
    from memorytalker.model.inference import Engine
    from memorytalker.model.release_import import import_release
    from memorytalker.utils.device import SMALL_OP_THREADS, torch_threads

    out = tmp_path / "r.safetensors"
    import_release(DATA / "vocaset" / "state_dict.pth", out, dataset="vocaset",
                   template=np.load(DATA / "template.npy"), hubert_config=DATA / "hubert_config.json")
    engine = Engine.from_checkpoint(out)
    seen: dict[str, int] = {}

    def record(name):
        return lambda *_: seen.__setitem__(name, torch.get_num_threads())

    engine.model.style_encoder.register_forward_hook(record("style"))
    engine.model.decoder.head.register_forward_hook(record("head"))
    engine.model.hubert.encoder.register_forward_hook(record("hubert"))
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        res = engine.infer((0.1 * np.random.default_rng(0).standard_normal(32000)).astype(np.float32))
        np.asarray(res.vertices)
        assert seen == {"style": SMALL_OP_THREADS, "head": SMALL_OP_THREADS, "hubert": 2}
        assert torch.get_num_threads() == 2
        with torch_threads(1):
            assert torch.get_num_threads() == 1
            with torch_threads(4):  # never raises the count
                assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
