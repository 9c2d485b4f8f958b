"""hubert backbone on a tiny random HubertConfig saved to tmp_path (nothing downloaded)."""

from __future__ import annotations

import json
import os

os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["TRANSFORMERS_OFFLINE"] = "1"

import numpy as np
import pytest
import torch

from memorytalker.backbones import load_backbone  # transformers is imported lazily, after the skip
from memorytalker.backbones.hubert import HubertBackbone
from memorytalker.config import BackboneConfig
from memorytalker.errors import BackboneError
from memorytalker.utils.files import sha256_file

transformers = pytest.importorskip("transformers")

SR = 16000


def tiny_config(**kw):
    return transformers.HubertConfig(
        hidden_size=32, num_hidden_layers=2, num_attention_heads=2, intermediate_size=64,
        conv_dim=(16,) * 7, conv_stride=(5, 2, 2, 2, 2, 2, 2), conv_kernel=(10, 3, 3, 3, 3, 2, 2),
        num_conv_pos_embeddings=16, num_conv_pos_embedding_groups=2, **kw,
    )


def signal(seconds: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * SR)) / SR
    x = 0.3 * np.sin(2 * np.pi * (140 + 20 * np.sin(2 * np.pi * 0.5 * t)) * t) * (1 + 0.5 * np.sin(2 * np.pi * 3 * t))
    return (x + 0.05 * rng.standard_normal(t.size)).astype(np.float32)


@pytest.fixture(scope="module")
def plain_dir(tmp_path_factory):
    torch.manual_seed(0)
    d = tmp_path_factory.mktemp("hubert_plain")
    transformers.HubertModel(tiny_config()).eval().save_pretrained(d)
    return d


@pytest.fixture(scope="module")
def ctc_dir(tmp_path_factory):
    torch.manual_seed(1)
    d = tmp_path_factory.mktemp("hubert_ctc")
    vocab = {"<pad>": 0, "<s>": 1, "</s>": 2, "<unk>": 3, "|": 4, "E": 5, "T": 6, "A": 7}
    transformers.HubertForCTC(tiny_config(vocab_size=len(vocab))).eval().save_pretrained(d)
    (d / "vocab.json").write_text(json.dumps(vocab))
    (d / "preprocessor_config.json").write_text(json.dumps({"do_normalize": True, "sampling_rate": 16000}))
    return d


@pytest.fixture(scope="module")
def bb(plain_dir):
    torch.set_num_threads(min(2, torch.get_num_threads()))
    return load_backbone(BackboneConfig(name="hubert", path=str(plain_dir)))


def test_shapes_and_equals_plain_transformers_call(bb, plain_dir):
    assert isinstance(bb, HubertBackbone)
    assert bb.name == "hubert" and bb.hidden_dim == 32 and bb.rate == 50.0
    assert bb.stride == 320 and bb.receptive == 400
    wav = signal(3.0)
    h = bb.hidden_states(wav)
    assert h.shape == (bb.num_frames(wav.size), 32)
    assert abs(h.shape[0] - wav.size / 320) <= 1  # ~N/320 frames at 50 Hz
    assert h.is_inference()
    ref_model = transformers.HubertModel.from_pretrained(plain_dir, local_files_only=True).eval()
    with torch.inference_mode():
        ref = ref_model(torch.from_numpy(wav)[None]).last_hidden_state[0]
    torch.testing.assert_close(h, ref, atol=1e-5, rtol=1e-5)
    d = bb.describe()
    assert d["sha256"] == sha256_file(plain_dir / "model.safetensors")
    assert d["params"] == sum(p.numel() for p in ref_model.parameters())
    assert d["hidden_dim"] == 32 and d["ctc"] is False
    assert bb.hidden_states(np.zeros(10, np.float32)).shape == (1, 32)  # padded to the receptive field


def test_chunked_matches_unchunked_away_from_seams(plain_dir):
    wav = signal(12.0, seed=2)
    single = load_backbone(BackboneConfig(name="hubert", path=str(plain_dir)), chunk_seconds=60.0).hidden_states(wav)
    chunked = load_backbone(BackboneConfig(name="hubert", path=str(plain_dir)),
                            chunk_seconds=4.0, overlap_seconds=1.0).hidden_states(wav)
    assert chunked.shape == single.shape
    inner = slice(25, -25)
    err = (chunked[inner] - single[inner]).abs()
    assert err.max() < 0.1 * single.std(), (err.max(), single.std())
    assert err.mean() < 0.01 * single.std()


def test_layer_selection(plain_dir, bb):
    wav = signal(1.0)
    l1 = load_backbone(BackboneConfig(name="hubert", path=str(plain_dir), layer=1))
    with torch.inference_mode():
        out = bb.encoder(torch.from_numpy(wav)[None], output_hidden_states=True)
    torch.testing.assert_close(l1.hidden_states(wav), out.hidden_states[1][0], atol=1e-5, rtol=1e-5)
    with pytest.raises(BackboneError, match="layer"):
        load_backbone(BackboneConfig(name="hubert", path=str(plain_dir), layer=7))


def test_frozen_and_finetune(plain_dir, bb):
    assert not any(p.requires_grad for p in bb.module.parameters())
    ft = load_backbone(BackboneConfig(name="hubert", path=str(plain_dir), finetune=True))
    assert not any(p.requires_grad for p in ft.encoder.feature_extractor.parameters())
    assert all(p.requires_grad for p in ft.encoder.encoder.parameters())
    batch = torch.from_numpy(np.stack([signal(1.0, 0), signal(1.0, 1)]))
    out = ft.forward_train(batch)
    assert out.shape == (2, 49, 32) and out.requires_grad
    out.square().mean().backward()
    assert ft.encoder.encoder.layers[0].attention.q_proj.weight.grad is not None
    assert all(p.grad is None for p in ft.encoder.feature_extractor.parameters())
    assert ft.hidden_states(signal(0.5)).requires_grad


def test_ctc_head_logits_and_vocab(ctc_dir):
    bb = load_backbone(BackboneConfig(name="hubert", path=str(ctc_dir)))
    assert bb.has_ctc and bb.do_normalize
    assert bb.ctc_vocab == ["<pad>", "<s>", "</s>", "<unk>", "|", "E", "T", "A"]
    wav = signal(2.0)
    logits = bb.ctc_logits(wav)
    assert logits.shape == (bb.num_frames(wav.size), 8)
    norm = (wav - wav.mean()) / np.sqrt(wav.var() + 1e-7)
    with torch.inference_mode():
        ref = bb.module(torch.from_numpy(norm.astype(np.float32))[None]).logits[0]
    torch.testing.assert_close(logits, ref, atol=1e-5, rtol=1e-5)
    assert bb.hidden_states(wav).shape == (logits.shape[0], 32)
    assert bb.describe()["vocab_size"] == 8


def test_no_ctc_logits_on_plain_model(bb):
    with pytest.raises(BackboneError, match="no CTC head"):
        bb.ctc_logits(signal(0.5))


def test_errors(tmp_path, plain_dir):
    with pytest.raises(BackboneError, match="path is required"):
        load_backbone(BackboneConfig(name="hubert", path=None))
    with pytest.raises(BackboneError, match="not found"):
        load_backbone(BackboneConfig(name="hubert", path=str(tmp_path / "missing")))
    with pytest.raises(BackboneError, match="no config.json"):
        load_backbone(BackboneConfig(name="hubert", path=str(tmp_path)))
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(BackboneError, match="not valid JSON"):
        load_backbone(BackboneConfig(name="hubert", path=str(tmp_path)))
    (tmp_path / "config.json").write_text(json.dumps({"model_type": "wav2vec2"}))
    with pytest.raises(BackboneError, match="expected 'hubert'"):
        load_backbone(BackboneConfig(name="hubert", path=str(tmp_path)))
    (tmp_path / "config.json").write_text((plain_dir / "config.json").read_text())
    with pytest.raises(BackboneError, match="no HuBERT weights"):
        load_backbone(BackboneConfig(name="hubert", path=str(tmp_path)))
    (tmp_path / "model.safetensors").write_bytes(b"garbage")
    with pytest.raises(BackboneError, match="cannot load"):
        load_backbone(BackboneConfig(name="hubert", path=str(tmp_path)))
    with pytest.raises(BackboneError) as err:
        load_backbone(BackboneConfig(name="hubert", path=str(plain_dir), sha256="f" * 64))
    assert "f" * 64 in str(err.value) and sha256_file(plain_dir / "model.safetensors") in str(err.value)
    cfg = BackboneConfig(name="hubert", path=str(plain_dir))
    load_backbone(cfg)
    assert cfg.hidden_dim == 32 and cfg.sha256 == sha256_file(plain_dir / "model.safetensors")
