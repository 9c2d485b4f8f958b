"""The release configs train (one epoch per stage, tiny corpus, tiny random HuBERT), fine-tuning
the HuBERT transformer inside the model with the CNN frozen; timing follows data.kind."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from memorytalker.errors import MemoryTalkerError
from memorytalker.testing import tiny_faceformer_corpus, tiny_hubert_dir

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _release_config(tmp_path: Path, corpus: Path, hub: Path, name: str = "vocaset_release.json") -> Path:
    cfg = json.loads((CONFIGS / name).read_text())
    cfg["data"].update(root=str(corpus), lip_indices=str(corpus / "lips.npy"),
                       upper_face_indices=str(corpus / "lips.npy"))
    cfg["out"] = str(tmp_path / "run")
    cfg["model"]["backbone"]["path"] = str(hub)
    for stage in ("stage1", "stage2"):
        cfg[stage].update(epochs=1, num_threads=1)
    path = tmp_path / "config.json"
    path.write_text(json.dumps(cfg))
    return path


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    base = tmp_path_factory.mktemp("release_train")
    return (tiny_faceformer_corpus(base / "voca"), tiny_faceformer_corpus(base / "biwi", kind="biwi"),
            tiny_hubert_dir(base / "hubert"))


@pytest.mark.slow
def test_release_config_trains_both_stages(setup, tmp_path):
    from safetensors.torch import load_file

    from memorytalker.cli import main
    from memorytalker.model.checkpoint import load_checkpoint
    from memorytalker.model.inference import Engine

    corpus, _, hub = setup
    cfg = _release_config(tmp_path, corpus, hub)
    assert main(["train", "--stage", "1", "--config", str(cfg), "--no-progress", "--device", "cpu"]) == 0
    s1 = tmp_path / "run" / "stage1" / "last.safetensors"
    ck1 = load_checkpoint(s1)
    assert ck1.config.variant == "release" and ck1.info["stage"] == 1
    assert ck1.config.backbone.hubert["hidden_size"] == 32 and ck1.info["train_config"]["align"] == "release"
    pre = load_file(str(hub / "model.safetensors"))
    # stage 1 fine-tuned HuBERT's transformer; its CNN stayed frozen
    q = "encoder.layers.0.attention.q_proj.weight"
    assert not torch.equal(ck1.state_dict["hubert." + q], pre[q])
    for key, value in pre.items():
        if key.startswith("feature_extractor."):
            assert torch.equal(ck1.state_dict["hubert." + key], value), key
    r = Engine.from_checkpoint(s1).infer(np.random.default_rng(0).standard_normal(16000).astype(np.float32) * 0.1)
    assert np.all(r.style_weights == 1.0)  # stage 1: the generic memory exactly

    assert main(["train", "--stage", "2", "--config", str(cfg), "--no-progress"]) == 0
    ck2 = load_checkpoint(tmp_path / "run" / "stage2" / "last.safetensors")
    assert ck2.info["stage"] == 2
    for key in ("hubert." + q, "memory.memory", "decoder.head.weight", "content_head.weight"):
        assert torch.equal(ck1.state_dict[key], ck2.state_dict[key]), key
    key = "style_encoder.to_slots.weight"
    assert not torch.equal(ck1.state_dict[key], ck2.state_dict[key])
    log = [json.loads(x) for x in (tmp_path / "run" / "stage1" / "log.jsonl").read_text().splitlines()]
    assert len(log) == 1 and np.isfinite(log[0]["align"]) and log[0]["align"] >= 0


def test_finetune_gradient_reaches_the_transformer_not_the_cnn(setup):
    from memorytalker.backbones import load_backbone
    from memorytalker.config import BackboneConfig, TrainConfig, model_config_from_dict
    from memorytalker.model import MemoryTalker
    from memorytalker.model.speech import clean_hubert_config, frame_rule
    from memorytalker.training.batch import Clip, collate
    from memorytalker.training.motion_space import MotionSpace
    from memorytalker.training.objectives import Stage1Objective

    _, _, hub = setup
    bb = load_backbone(BackboneConfig(name="hubert", path=str(hub)))
    mcfg = json.loads((CONFIGS / "vocaset_release.json").read_text())["model"]
    mcfg["backbone"] = {"name": "hubert", "path": str(hub), "finetune": True, "hidden_dim": 32,
                        "hubert": clean_hubert_config(bb.encoder.config.to_dict())}
    torch.manual_seed(0)
    model = MemoryTalker(model_config_from_dict({**mcfg, "n_vertices": 6})).train()
    model.hubert.feature_extractor.requires_grad_(False)
    model.hubert.config.layerdrop = 0.0  # no random layer skipping in this check
    with torch.no_grad():  # the zero-initialised output head passes no gradient back on step 0
        model.decoder.head.weight.normal_(0.0, 1e-3)
    wav = torch.randn(1, 16000)
    with torch.no_grad():
        cnn = frame_rule(model.hubert.feature_extractor(wav).transpose(1, 2), 30, 1)[0]
    clip = Clip("a", "s", cnn, torch.randn(101, 80), torch.randn(30, 6, 3) * 1e-3, None, None, None)
    space = MotionSpace(6, [0, 1])  # dense vertex terms in m^2, as the release computes them
    loss, parts = Stage1Objective(model, TrainConfig(align="release"), space)(collate([clip], 1, "cpu"))
    loss.backward()
    g = model.hubert.encoder.layers[0].attention.q_proj.weight.grad
    assert g is not None and float(g.abs().sum()) > 0
    assert float(model.content_head.weight.grad.abs().sum()) > 0
    assert all(p.grad is None for p in model.hubert.feature_extractor.parameters())
    assert "align" in parts


def test_biwi_release_config_derives_its_timing(setup, tmp_path):
    from memorytalker.cli import main
    from memorytalker.model.checkpoint import load_checkpoint

    _, biwi, hub = setup
    cfg = _release_config(tmp_path, biwi, hub, "biwi_release.json")
    assert main(["train", "--stage", "1", "--config", str(cfg), "--no-progress"]) == 0
    ck = load_checkpoint(tmp_path / "run" / "stage1" / "last.safetensors")
    assert (ck.config.fps, ck.config.period, ck.config.frames_per_content) == (25.0, 25, 2)
    # a BIWI run cannot silently use VOCASET's period
    assert main(["train", "--stage", "1", "--config", str(cfg), "--no-progress", "--set", "model.period=30"]) == 2


def test_timing_and_option_errors():
    from memorytalker.config import TrainConfig, with_dataset_timing
    from memorytalker.utils.device import resolve_device

    assert with_dataset_timing({}, "vocaset") == {"fps": 30.0, "period": 30, "frames_per_content": 1}
    with pytest.raises(MemoryTalkerError, match="model.period = 30 contradicts data.kind 'biwi'"):
        with_dataset_timing({"period": 30}, "biwi")
    with pytest.raises(MemoryTalkerError, match="lr_schedule 'linear'"):
        TrainConfig(lr_schedule="linear")
    with pytest.raises(MemoryTalkerError, match="align"):
        TrainConfig(align="other")
    assert resolve_device("cpu").type == "cpu"
    if not torch.cuda.is_available():
        with pytest.raises(MemoryTalkerError, match="--device cuda: no CUDA GPU"):
            resolve_device("cuda")


def test_release_alignment_loss_is_summed_over_frames():
    from memorytalker.training.losses import alignment_loss

    k = torch.softmax(torch.randn(1, 7, 5), -1)
    scores = torch.randn(1, 7, 5, requires_grad=True)
    per_frame = (k * (k.log() - torch.log_softmax(scores, -1))).sum(-1)
    summed = alignment_loss(None, k, key_logits=scores, reduction="batchmean")
    ref = torch.nn.functional.kl_div(torch.softmax(scores, -1).log(), k, reduction="batchmean")
    torch.testing.assert_close(summed, per_frame.sum())
    torch.testing.assert_close(summed, ref)
    torch.testing.assert_close(alignment_loss(None, k, key_logits=scores), per_frame.mean())
    summed.backward()
    assert scores.grad is not None
