"""Two-stage training end to end on a tiny VOCASET-layout corpus with a tiny random HuBERT."""

import json
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from memorytalker.testing import tiny_faceformer_corpus, tiny_hubert_dir


def _config(tmp_path: Path, corpus: Path, hub: Path, epochs: int = 3) -> Path:
    cfg = {
        "data": {"root": str(corpus), "kind": "vocaset", "lip_indices": str(corpus / "lips.npy"),
                 "upper_face_indices": str(corpus / "lips.npy")},
        "out": str(tmp_path / "run"),
        "model": {"head": "motion", "n_slots": 8, "channels": 16, "heads": 2, "ffn": 32, "dropout": 0.0,
                  "backbone": {"name": "hubert", "path": str(hub)},
                  "style": {"bank_size": 2, "bank_channels": 4, "channels": 16, "n_conv_blocks": 2,
                            "n_dense_blocks": 1, "embedding": 16}},
        "stage1": {"epochs": epochs, "lr": 0.003, "batch_size": 2, "num_threads": 1},
        "stage2": {"epochs": 2, "lr": 0.001, "batch_size": 3, "num_threads": 1},
    }
    path = tmp_path / "config.json"
    path.write_text(json.dumps(cfg))
    return path


@pytest.fixture(scope="module")
def tiny_setup(tmp_path_factory):
    base = tmp_path_factory.mktemp("train")
    return base, tiny_faceformer_corpus(base / "corpus"), tiny_hubert_dir(base / "hubert")


@pytest.mark.slow
def test_two_stages_train_and_evaluate(tiny_setup, tmp_path):
    from memorytalker.cli import main
    from memorytalker.model.checkpoint import load_checkpoint

    _, corpus, hub = tiny_setup
    cfg = _config(tmp_path, corpus, hub)
    assert main(["train", "--stage", "1", "--config", str(cfg), "--no-progress"]) == 0
    best1 = tmp_path / "run" / "stage1" / "best.safetensors"
    log1 = [json.loads(line) for line in (tmp_path / "run" / "stage1" / "log.jsonl").read_text().splitlines()]
    assert len(log1) == 3 and all(np.isfinite(r["val_mse"]) for r in log1)
    ck1 = load_checkpoint(best1)
    assert ck1.info["stage"] == 1 and ck1.config.n_vertices == 24
    # the decoder learned to move the face: the output head is no longer zero
    assert float(ck1.state_dict["decoder.head.weight"].abs().sum()) > 0

    assert main(["train", "--stage", "2", "--config", str(cfg), "--no-progress"]) == 0
    best2 = tmp_path / "run" / "stage2" / "best.safetensors"
    ck2 = load_checkpoint(best2)
    assert ck2.info["stage"] == 2
    # stage 2 trains only the style encoder: everything from stage 1 is unchanged
    for key in ("decoder.head.weight", "memory.memory", "motion_encoder.proj.weight"):
        assert np.array_equal(ck1.state_dict[key].numpy(), ck2.state_dict[key].numpy()), key
    assert not np.array_equal(ck1.state_dict["style_encoder.embed.weight"].numpy(),
                              ck2.state_dict["style_encoder.embed.weight"].numpy())

    out_json = tmp_path / "table.json"
    assert main(["eval", "--checkpoint", str(best1), "--name", "stage 1", "--checkpoint", str(best2),
                 "--name", "stage 2", "--data", str(corpus), "--kind", "vocaset", "--split", "test",
                 "--lip-indices", str(corpus / "lips.npy"), "--upper-face-indices", str(corpus / "lips.npy"),
                 "--json", str(out_json), "--no-progress"]) == 0
    rows = json.loads(out_json.read_text())["rows"]
    assert set(rows) == {"stage 1", "stage 2"}
    assert rows["stage 1"]["mode"] == "generic" and rows["stage 2"]["mode"] == "stylised"
    assert rows["stage 2"]["n_sequences"] == 2
    assert rows["stage 1"]["lve"] > 0 and rows["stage 1"]["fve"] > 0


def _train(argv: list[str]) -> int:
    """``memorytalker train ARGV`` through its command module, as cli.py runs it."""
    import argparse

    from memorytalker.commands import train as command

    parser = argparse.ArgumentParser(prog="memorytalker train")
    command.add_arguments(parser)
    return command.run(parser.parse_args(argv))


def test_the_train_command_module_is_light():
    """Its options come without torch or the trainer: they are imported when the command runs."""
    code = ("import argparse, sys\n"
            "from memorytalker.commands import train\n"
            "train.add_arguments(argparse.ArgumentParser())\n"
            "print([m for m in ('torch', 'memorytalker.training.train') if m in sys.modules])\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]"


def test_resume_continues_from_saved_epoch(tiny_setup, tmp_path):
    _, corpus, hub = tiny_setup
    cfg = _config(tmp_path, corpus, hub, epochs=2)
    assert _train(["--stage", "1", "--config", str(cfg), "--no-progress", "--set", "stage1.checkpoint_every=1"]) == 0
    assert _train(["--stage", "1", "--config", str(cfg), "--no-progress", "--resume", "--epochs", "3"]) == 0
    epochs = [json.loads(line)["epoch"] for line in
              (tmp_path / "run" / "stage1" / "log.jsonl").read_text().splitlines()]
    assert epochs == [0, 1, 2]


def _free_port() -> int:
    """A TCP port nobody listens on now (the OS picks it): parallel suites never collide."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.mark.slow
def test_torchrun_two_processes(tiny_setup, tmp_path):
    """DistributedDataParallel with gloo: 2 processes train stage 1 on the tiny corpus."""
    _, corpus, hub = tiny_setup
    cfg = _config(tmp_path, corpus, hub, epochs=2)
    torchrun = Path(sys.executable).with_name("torchrun")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([str(torchrun), "--nproc_per_node", "2", "--master_port", str(_free_port()),
                           "-m", "memorytalker.cli", "train", "--stage", "1", "--config", str(cfg),
                           "--no-progress"], capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    best = tmp_path / "run" / "stage1" / "best.safetensors"
    assert best.exists()
    from memorytalker.model.checkpoint import load_checkpoint

    assert load_checkpoint(best).info["world_size"] == 2


@pytest.mark.parametrize("key", ["epochz", "data.rooot", "phone_head.epoch"])
def test_run_config_refuses_unknown_keys(tmp_path, key):
    """A typo in the run config is an error naming the key, not a silently ignored setting."""
    from memorytalker.config import load_run_config
    from memorytalker.errors import MemoryTalkerError

    cfg = tmp_path / "run.json"
    cfg.write_text(json.dumps({"data": {"root": "x"}, "phone_head": {"epochs": 1}}))
    assert load_run_config(cfg).data_root == "x"
    with pytest.raises(MemoryTalkerError, match=key.split(".")[-1]):
        load_run_config(cfg, {key: 3})
    assert subprocess.run([sys.executable, "-m", "memorytalker.cli", "train", "--stage", "1",
                           "--config", str(cfg), "--set", f"{key}=3"],
                          capture_output=True, text=True).returncode == 2
    with pytest.raises(MemoryTalkerError, match=key.split(".")[-1]):
        _train(["--stage", "1", "--config", str(cfg), "--set", f"{key}=3"])


@pytest.mark.skipif(shutil.which("espeak-ng") is None or shutil.which("festival") is None,
                    reason="needs espeak-ng and festival")
@pytest.mark.slow
def test_synthetic_corpus_trains_in_the_motion_basis_and_eval_reports_intervals(tmp_path, capsys, caplog):
    """The default's path on the smallest working corpus: basis vertex terms in mm, closure and gap,
    scale augmentation, text dropout, the memory skip and log scale gain, style statistics;
    eval's intervals, order, silhouette, LVE ratios and the style-scale sweep."""
    from memorytalker.cli import main
    from memorytalker.data.synth import _parse_ranges, generate_corpus
    from memorytalker.data.synth_presets import PRESETS

    corpus = generate_corpus(tmp_path / "smoke", n_speakers=PRESETS["smoke"]["speakers"], workers=1,
                             progress=False, sentences=_parse_ranges(PRESETS["smoke"]["sentences"]))
    cfg = {
        "data": {"root": str(corpus), "kind": "synthetic"}, "out": str(tmp_path / "run"),
        "model": {"head": "phone", "key_kappa": 1.0, "channels": 16, "heads": 2, "ffn": 32,
                  "text_dropout": 0.5, "memory_skip": True, "scale_gain": "log",
                  "backbone": {"name": "whisper-tiny", "layer": 3},
                  "style": {"bank_size": 2, "bank_channels": 4, "channels": 16, "n_conv_blocks": 2,
                            "n_dense_blocks": 1, "embedding": 16, "statistics": True}},
        "phone_head": {"epochs": 2},
        "stage1": {"epochs": 2, "batch_size": 3, "num_threads": 1, "loss_unit": "mm",
                   "weight_closure": 0.5, "scale_augment": 0.4},
        "stage2": {"epochs": 1, "batch_size": 3, "num_threads": 1, "loss_unit": "mm",
                   "weight_lip": 0.5, "weight_closure": 0.5, "weight_gap": 0.5, "gap_sealed_weight": 3.0},
    }
    path = tmp_path / "config.json"
    path.write_text(json.dumps(cfg))
    with caplog.at_level(logging.INFO, logger="memorytalker.training.report"):
        for stage in ("1", "2"):
            assert main(["train", "--stage", stage, "--config", str(path), "--no-progress"]) == 0
    lines = [r.getMessage() for r in caplog.records if r.name == "memorytalker.training.report"]
    assert [ln.split(":")[0] for ln in lines] == ["stage 1 epoch 1/2", "stage 1 epoch 2/2",
                                                  "stage 2 epoch 1/1"]
    assert all(" mse " in ln and "val_mse" in ln and " s/epoch, ETA " in ln for ln in lines)
    assert "closure" in lines[0] and "style" in lines[2] and lines[-1].endswith("ETA 0 s")
    from memorytalker.model.checkpoint import load_checkpoint

    ck2 = load_checkpoint(tmp_path / "run" / "stage2" / "best.safetensors")
    assert ck2.config.memory_skip and ck2.config.scale_gain == "log"
    assert tuple(ck2.state_dict["memory_skip.weight"].shape) == (16, 16)
    log1 = [json.loads(x) for x in (tmp_path / "run" / "stage1" / "log.jsonl").read_text().splitlines()]
    share = log1[-1]["grad_share"]
    assert {"mse", "vel", "closure", "mem", "align", "mse_tf", "vel_tf"} <= set(share)
    assert sum(share.values()) == pytest.approx(1.0, abs=1e-4) and all(0 <= v <= 1 for v in share.values())
    assert all(np.isfinite(r["val_mse"]) and np.isfinite(r["closure"]) for r in log1)
    log2 = [json.loads(x) for x in (tmp_path / "run" / "stage2" / "log.jsonl").read_text().splitlines()]
    assert {"mse", "lip", "closure", "gap", "style"} <= set(log2[-1]["grad_share"])
    out = tmp_path / "table.json"
    run = tmp_path / "run"
    assert main(["eval", "--data", str(corpus), "--split", "test", "--no-progress",
                 "--checkpoint", str(run / "stage1" / "best.safetensors"), "--name", "s1",
                 "--checkpoint", str(run / "stage2" / "best.safetensors"), "--name", "s2",
                 "--oracle", "--sweep", "0,1,3", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    printed = capsys.readouterr().out
    rows = res["rows"]
    for row in rows.values():
        lo, hi = row["lve_ci"]
        assert lo <= row["lve"] <= hi
    # one test speaker: no silhouette (undefined); the train split's speakers give one,
    # for stylised rows only
    assert all("style_silhouette" not in r for r in rows.values())
    assert set(res["lve_ratios"]) == {"s2 / s1", "oracle style of s2 (ceiling) / s2"}
    assert rows["oracle style of s2 (ceiling)"]["checkpoint"] == str(run / "stage2" / "best.safetensors")
    sweep = res["sweep"]
    assert sweep["scales"] == [0.0, 1.0, 3.0] and len(sweep["amplitude_mm"]) == 3
    assert sweep["name"] == "s2" and sweep["checkpoint"] == rows["s2"]["checkpoint"]
    n_test = rows["s1"]["n_sequences"]
    assert (res["warnings"] != []) == (n_test < 10)            # the smoke corpus: a handful
    assert (f"warning: the 95% intervals rest on {n_test} utterance(s) only" in printed) == (n_test < 10)
    assert "style-scale sweep of s2 (" in printed and "| oracle style of s2 (ceiling) |" in printed
    if rows["s2"]["mouth_amplitude_r"] is None:                 # NaN is null in strict JSON
        assert "= nan (a correlation over" in printed
        assert "rows/s2/mouth_amplitude_r" in res["nulls"]
    assert isinstance(sweep["spans"], bool) and len(sweep["speaker_gt_mm"]) == 1
    train_out = tmp_path / "train_table.json"
    assert main(["eval", "--data", str(corpus), "--split", "train", "--no-progress",
                 "--checkpoint", str(run / "stage1" / "best.safetensors"), "--name", "s1",
                 "--checkpoint", str(run / "stage2" / "best.safetensors"), "--name", "s2",
                 "--json", str(train_out)]) == 0
    train_rows = json.loads(train_out.read_text())["rows"]
    assert -1.0 <= train_rows["s2"]["style_silhouette"] <= 1.0 and "style_silhouette" not in train_rows["s1"]
    assert main(["eval", "--data", str(corpus), "--checkpoint", str(run / "stage2" / "best.safetensors"),
                 "--sweep", "0,x"]) == 2


def _clips(subjects: list[str], frames: list[int]):
    import torch

    from memorytalker.training.batch import Clip

    return [Clip(f"c{i}", sub, torch.zeros(n, 4), torch.zeros(n * 2, 80), None, torch.zeros(n, 3), None, None)
            for i, (sub, n) in enumerate(zip(subjects, frames, strict=True))]


def test_epoch_plans():
    """Stage 1's plan: every clip once per epoch in batches; stage 2's: batch_size // 3 triplets
    per batch, anchors then positives then negatives (``Batch.n_triplets``), of one speaker, one
    speaker, another speaker."""
    import random

    from memorytalker.training.distributed import Dist
    from memorytalker.training.plans import LengthBatches, TripletBatches

    clips = _clips(["a", "a", "b", "b", "a", "b", "a"], [3, 5, 4, 6, 2, 7, 3])
    plan = LengthBatches(clips, 3, 1, "cpu", Dist(), random.Random(0))
    for epoch in range(2):
        got = list(plan.epoch(epoch))
        assert sorted(int(b.mask.sum(1)[i]) for b in got for i in range(b.mask.shape[0])) == sorted(
            c.n_frames for c in clips)
        assert all(b.n_triplets == 0 and b.coeffs.shape[0] <= 3 for b in got)
    plan2 = TripletBatches(clips, 7, 1, "cpu", Dist(), random.Random(0), seed=0)
    got = list(plan2.epoch(0))
    assert got and all(b.n_triplets == 2 and b.mask.shape[0] == 6 for b in got)
    by_len = {c.n_frames: c.subject for c in clips}            # the lengths tell the clips apart
    for b in got:
        who = [by_len[int(n)] for n in b.mask.sum(1)]
        assert who[0:2] == who[2:4] and all(n != a for a, n in zip(who[0:2], who[4:6], strict=True))
