"""The command-line fault suite (issue 12): every bad input a new user can give ``memorytalker``.

For every fault the real CLI (``memorytalker.cli.main``, in process) must exit with status 2
and print exactly one ``memorytalker: error: ...`` line naming the problem, with no traceback;
the output folder must be exactly as before (no new, partial or temporary file; the file
already at the destination untouched). Valid variants of the same inputs must work and give
correct output. Ctrl-C and SIGTERM are sent to the real CLI in a subprocess in the middle of
writing; a full disk is a small tmpfs (as root, as CI runs; skipped with the reason otherwise).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import pickle
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from memorytalker import cli
from memorytalker.media.audio import MIN_SECONDS, SAMPLE_RATE
from memorytalker.testing import tone

SR = SAMPLE_RATE
PRECIOUS = b"the user's own file: must survive every failure\n"


class _Evil:
    """Unpickling this would run a shell command that creates a marker file."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


# --------------------------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fx(tmp_path_factory):
    """Every input of the suite: a tiny real checkpoint, good and broken audio, checkpoints,
    templates and configs (``{in}`` in the case table)."""
    import torch
    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    from memorytalker.testing import tiny_checkpoint, tiny_faceformer_corpus

    d = tmp_path_factory.mktemp("faults_in")
    ckpt = tiny_checkpoint(d / "model", output_scale=0.0005)
    f = {"in": d, "ckpt": ckpt, "marker": d / "PWNED"}
    sf.write(d / "good.wav", tone(0.6), SR)
    # --- audio
    (d / "empty.wav").write_bytes(b"")
    (d / "text.wav").write_text("definitely not audio\n" * 40)
    (d / "garbage.mp3").write_bytes(np.random.default_rng(0).integers(0, 256, 6000, np.uint8).tobytes())
    (d / "folder.wav").mkdir()
    sf.write(d / "zero_frames.wav", np.zeros(0, np.float32), SR)
    sf.write(d / "one_sample.wav", np.full(1, 0.1, np.float32), SR)
    sf.write(d / "10ms.wav", tone(0.01), SR)
    sf.write(d / "1hz.wav", tone(100, sr=1), 1)
    sf.write(d / "4khz.wav", tone(1.0, sr=4000), 4000)
    sf.write(d / "nan.wav", np.where(np.arange(8000) == 100, np.nan, 0.1).astype(np.float32), SR,
             subtype="FLOAT")
    sf.write(d / "inf.wav", np.where(np.arange(8000) == 7, np.inf, 0.1).astype(np.float32), SR,
             subtype="FLOAT")
    sf.write(d / "long.wav", np.zeros(601 * 8000, np.int16), 8000, subtype="PCM_U8")
    sf.write(d / "500khz.wav", tone(0.2, sr=500000), 500000)
    nan2 = tone(0.5, channels=2)
    nan2[10, 1] = np.nan
    sf.write(d / "nan_channel2.wav", nan2, SR, subtype="FLOAT")
    (d / "text.flac").write_text("not flac\n" * 30)
    (d / "text.ogg").write_text("not ogg\n" * 30)
    (d / "garbage.m4a").write_bytes(b"\x00\x01garbage" * 300)
    (d / "folder.mp3").mkdir()
    (d / "dangling.wav").symlink_to(d / "nowhere.wav")
    os.mkfifo(d / "fifo.wav")
    # --- valid variants
    sf.write(d / "ch16.wav", tone(5.5, channels=16), SR)         # > 8 channels: not channels-first
    sf.write(d / "ch6.wav", tone(1.0, sr=48000, channels=6), 48000)
    sf.write(d / "pcm24.wav", tone(1.0, sr=44100), 44100, subtype="PCM_24")
    sf.write(d / "8khz.wav", tone(1.0, sr=8000), 8000)
    sf.write(d / "96khz.flac", tone(1.0, sr=96000), 96000)
    sf.write(d / "clip.ogg", tone(1.0), SR, format="OGG", subtype="VORBIS")
    sf.write(d / "clip.mp3", tone(1.0, sr=44100), 44100, format="MP3")
    sf.write(d / "float_hot.wav", 4.0 * tone(1.0), SR, subtype="FLOAT")
    sf.write(d / "min_length.wav", tone(MIN_SECONDS), SR)
    raw = (d / "good.wav").read_bytes()
    (d / "truncated.wav").write_bytes(raw[: 44 + (len(raw) - 44) // 2])   # header says 0.6 s
    # --- checkpoints
    tensors = load_file(str(ckpt))
    with safe_open(str(ckpt), "pt") as fh:
        meta = fh.metadata()

    def write_ckpt(name, tensors_=None, **m):
        save_file(tensors_ if tensors_ is not None else tensors, str(d / name), metadata={**meta, **m})

    key = next(k for k in tensors if k.startswith("model.decoder.head"))
    nan_w = dict(tensors)
    nan_w[key] = tensors[key].clone()
    nan_w[key].view(-1)[3] = float("nan")
    write_ckpt("nan_weight.safetensors", nan_w)
    nan_t = dict(tensors)
    nan_t["asset.template"] = tensors["asset.template"].clone()
    nan_t["asset.template"][7, 1] = float("inf")
    write_ckpt("nan_template.safetensors", nan_t)
    cfg = json.loads(meta["model_config"])
    write_ckpt("config_list.safetensors", model_config="[1, 2]")
    write_ckpt("config_str_int.safetensors", model_config=json.dumps({**cfg, "n_slots": "16"}))
    write_ckpt("config_backbone_str.safetensors", model_config=json.dumps({**cfg, "backbone": "hubert"}))
    write_ckpt("config_typo.safetensors", model_config=json.dumps({**cfg, "chanels": 4}))
    write_ckpt("config_json.safetensors", model_config="{not json")
    write_ckpt("config_heads.safetensors", model_config=json.dumps({**cfg, "heads": 3}))
    write_ckpt("info_list.safetensors", info="[1]")
    write_ckpt("version.safetensors", format_version="99")
    write_ckpt("other_format.safetensors", format="someone-else")
    write_ckpt("config_negative.safetensors", model_config=json.dumps({**cfg, "n_slots": -1}))
    write_ckpt("config_variant.safetensors", model_config=json.dumps({**cfg, "variant": "nope"}))
    write_ckpt("config_fps_nan.safetensors", model_config=json.dumps({**cfg, "fps": float("nan")}))
    write_ckpt("config_null.safetensors", model_config=json.dumps({**cfg, "channels": None}))
    no_cfg = {k: v for k, v in meta.items() if k != "model_config"}
    save_file(tensors, str(d / "no_config.safetensors"), metadata=no_cfg)
    (d / "empty.safetensors").write_bytes(b"")
    save_file(tensors, str(d / "no_meta.safetensors"))
    no_tpl = {k: v for k, v in tensors.items() if k != "asset.template"}
    write_ckpt("no_template.safetensors", no_tpl)
    small_tpl = dict(tensors)
    small_tpl["asset.template"] = torch.zeros(10, 3)
    write_ckpt("template_shape.safetensors", small_tpl)
    missing_w = {k: v for k, v in tensors.items() if k != key}
    write_ckpt("missing_weight.safetensors", missing_w)
    wrong_shape = dict(tensors)
    wrong_shape[key] = torch.zeros(3, 3)
    write_ckpt("weight_shape.safetensors", wrong_shape)
    bad_tri = dict(tensors)
    bad_tri["asset.triangles"] = torch.tensor([[0, 1, 99999]], dtype=torch.int32)
    write_ckpt("triangles.safetensors", bad_tri)
    (d / "text.safetensors").write_text("not a checkpoint")
    (d / "truncated.safetensors").write_bytes(ckpt.read_bytes()[:4000])
    (d / "folder.safetensors").mkdir()
    # --- templates (the model animates the bundled face: 4706 vertices)
    v = tensors["asset.template"].numpy()
    np.save(d / "tpl_nan.npy", np.where(np.arange(v.size).reshape(v.shape) == 5, np.nan, v).astype(np.float32))
    np.save(d / "tpl_small.npy", np.zeros((12, 3), np.float32))
    np.save(d / "tpl_empty.npy", np.zeros((0, 3), np.float32))
    np.save(d / "tpl_2d.npy", np.zeros((10, 4), np.float32))
    np.save(d / "tpl_object.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    np.save(d / "tpl_strings.npy", np.array(["a", "b", "c"]))
    np.save(d / "tpl_good.npy", v + np.float32(0.001))
    (d / "tpl_text.npy").write_text("not numpy")
    (d / "tpl.xyz").write_text("1 2 3\n")
    (d / "tpl_bad.obj").write_text("v 1 2\nf 1 2 3\n")
    (d / "tpl_words.obj").write_text("v a b c\n")
    (d / "tpl_bad.ply").write_text("ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    (d / "tpl_cut.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 100\n"
                                    b"property float x\nproperty float y\nproperty float z\nend_header\nabc")
    (d / "tpl_noply.ply").write_text("solid nothing\n")
    (d / "tpl_inf.obj").write_text("v 1 2 inf\nv 0 0 0\n")
    (d / "tpl_folder.npy").mkdir()
    with open(d / "flat_bad.pkl", "wb") as fh:
        pickle.dump({"S": np.zeros(10, np.float32)}, fh)
    with open(d / "nan.pkl", "wb") as fh:
        pickle.dump({"S": np.full((4706, 3), np.nan, np.float32)}, fh)
    with open(d / "evil.pkl", "wb") as fh:
        pickle.dump({"S": _Evil(f["marker"])}, fh)
    with open(d / "two.pkl", "wb") as fh:
        pickle.dump({"A": v, "B": v}, fh)
    with open(d / "list.pkl", "wb") as fh:
        pickle.dump([v], fh)
    # --- datasets (eval): a tiny VOCASET layout, and one whose templates.pkl would run code
    corpus = tiny_faceformer_corpus(d / "corpus", n_vertices=24, seconds=0.5)
    evil = d / "evil_corpus"
    shutil.copytree(corpus, evil)
    with open(evil / "templates.pkl", "wb") as fh:
        pickle.dump({"FaceTalk_170809_00138_TA": _Evil(f["marker"])}, fh)
    f.update(corpus=corpus, evil_corpus=evil)
    # --- release checkpoints (import-release)
    torch.save({"PPE.pe": torch.zeros(3), "x": _Evil(f["marker"])}, d / "evil.pth")
    (d / "text.pth").write_text("not a torch file")
    f["release_tpl"] = Path(__file__).parent / "data" / "release_tiny" / "template.npy"
    # --- run configs (train)
    configs = {
        "typo_top": {"modle": {}}, "list": [1, 2], "batch0": {"stage1": {"batch_size": 0}},
        "batch_str": {"stage1": {"batch_size": "8"}}, "batch_bool": {"stage1": {"batch_size": True}},
        "lr_str": {"stage1": {"lr": "fast"}}, "lr_neg": {"stage1": {"lr": -1}},
        "epochs0": {"stage1": {"epochs": 0}}, "typo_stage": {"stage1": {"epoch": 3}},
        "typo_backbone": {"model": {"backbone": {"nmae": "hubert"}}},
        "backbone_list": {"model": {"backbone": [1]}}, "model_list": {"model": [1]},
        "channels_str": {"model": {"channels": "96"}}, "heads": {"model": {"heads": 5}},
        "dropout": {"model": {"dropout": 1.5}}, "typo_model": {"model": {"chanels": 96}},
        "data_kind": {"data": {"kind": "vocasett"}}, "data_root_int": {"data": {"root": 3}},
        "head_epochs": {"phone_head": {"epochs": "x"}}, "stage_list": {"stage2": [1]},
        "out_file": {"out": str(d / "good.wav")}, "out_empty": {"out": ""},
        "select": {"stage1": {"select": "worst"}},
        "weight_neg": {"stage1": {"weight_mse": -1}}, "grad_clip_str": {"stage1": {"grad_clip": "1"}},
        "threads0": {"stage2": {"num_threads": 0}}, "max_utts0": {"stage1": {"max_train_utterances": 0}},
        "schedule": {"stage1": {"lr_schedule": "linear"}}, "align": {"stage1": {"align": "kl"}},
        "variant": {"model": {"variant": "paper"}}, "head": {"model": {"head": "audio"}},
        "kappa_neg": {"model": {"kappa": -2}}, "labels_int": {"model": {"slot_labels": [1, 2]}},
        "data_list": {"data": []}, "phone_head_list": {"phone_head": [20]},
        "epochs_null": {"stage1": {"epochs": None}}, "style_typo": {"model": {"style": {"chanels": 3}}},
        "style_dropout": {"model": {"style": {"dropout": -0.5}}},
    }
    for name, obj in configs.items():
        (d / f"cfg_{name}.json").write_text(json.dumps(obj))
    (d / "cfg_syntax.json").write_text('{"stage1": {"epochs": 3,}}')
    _round3_inputs(d, f, tensors, meta, write_ckpt)
    # --- phone alignments (lipsync)
    (d / "al_broken.phones.json").write_text('[["in", "IH", 0.0,')
    (d / "al_unknown.phones.json").write_text(json.dumps([["x", "QQ", 0.0, 0.2]]))
    (d / "al_times.phones.json").write_text(json.dumps([["x", "M", 0.3, 0.1]]))
    (d / "al_silence.phones.json").write_text(json.dumps([["sil", 0.0, 0.5]]))
    (d / "al_other_clip.phones.json").write_text(json.dumps([["x", "M", 0.0, 0.1], ["x", "AA", 40.0, 41.0]]))
    (d / "al_rows.phones.json").write_text(json.dumps({"phones": "M 0 1"}))
    return f


def _round3_inputs(d: Path, f: dict, tensors: dict, meta: dict, write_ckpt) -> None:
    """The inputs of round 3 (issue 21): special files, odd dtypes, a release import, bad
    HuBERT configs and metadata."""
    import torch

    from memorytalker.model.release_import import import_release
    from memorytalker.testing import tiny_checkpoint, uv_sphere

    # --- special files as inputs (named like the real thing)
    for name in ("fifo.safetensors", "fifo.npy", "fifo.json", "fifo.pth", "fifo.obj", "fifo.pkl"):
        os.mkfifo(d / name)
    fifo_meta = d / "fifo_meta_corpus"
    fifo_meta.mkdir()
    os.mkfifo(fifo_meta / "metadata.json")
    # --- checkpoint dtypes
    for dtype in ("float16", "bfloat16", "float64", "int32"):
        write_ckpt(f"{dtype}.safetensors", {k: (v.to(getattr(torch, dtype)) if k.startswith("model.")
                                               and v.is_floating_point() else v) for k, v in tensors.items()})
    # --- a release checkpoint: imported (100 vertices), and one with a NaN weight
    rel = Path(__file__).parent / "data" / "release_tiny"
    f["hub"] = rel / "hubert_config.json"
    f["release_pth"] = rel / "vocaset" / "state_dict.pth"
    f["release_ckpt"] = d / "release.safetensors"
    import_release(f["release_pth"], f["release_ckpt"], dataset="vocaset",
                   template=np.load(rel / "template.npy"), hubert_config=f["hub"])
    state = torch.load(f["release_pth"], map_location="cpu", weights_only=True)
    state["output_proj.weight"] = state["output_proj.weight"].clone()
    state["output_proj.weight"].view(-1)[5] = float("nan")
    torch.save(state, d / "nan_release.pth")
    state["output_proj.weight"] = state["output_proj.weight"].to(torch.int32)
    torch.save(state, d / "int_release.pth")
    base = json.loads(f["hub"].read_text())
    for name, cfg in {"hidden_str": {**base, "hidden_size": "big"}, "layers_float": {**base, "num_hidden_layers": 2.5},
                      "conv_short": {**base, "conv_dim": [4]}, "act": {**base, "hidden_act": "nope"},
                      "heads": {**base, "num_attention_heads": 7}, "vocab0": {**base, "vocab_size": 0}}.items():
        (d / f"hub_{name}.json").write_text(json.dumps(cfg))
    (d / "hub_folder.json").mkdir()
    # --- a mesh without the ARKit basis (a sphere)
    sv, sfaces = uv_sphere()
    f["sphere"] = tiny_checkpoint(d / "sphere", sv, sfaces, name="sphere", output_scale=0.0005)
    # --- synthetic-corpus metadata of the wrong types
    for name, fps in (("fps_text", "thirty"), ("fps_zero", 0), ("fps_bool", True)):
        root = d / f"meta_{name}"
        root.mkdir()
        (root / "metadata.json").write_text(json.dumps({"format": "memorytalker-synth", "fps": fps,
                                                        "speakers": {}, "utterances": []}))
    root = d / "meta_utts"
    root.mkdir()
    (root / "metadata.json").write_text(json.dumps({"format": "memorytalker-synth", "fps": 30,
                                                    "speakers": {}, "utterances": 7}))


def _fill(argv, f, out):
    return [str(a).format(**{k: v for k, v in f.items()}, out=out) for a in argv]


def run_cli(argv):
    """``memorytalker ARGV`` in this process: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main([str(a) for a in argv])
        except SystemExit as exc:   # argparse
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


def snapshot(folder: Path) -> dict[str, str]:
    """{relative path: sha256 or "<dir>"} of everything under ``folder``, hidden files too."""
    snap = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        snap[rel] = "<dir>" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return snap


def _out_folder(tmp_path: Path) -> Path:
    """The output folder of a case, with the user's files already at every destination."""
    out = tmp_path / "out"
    out.mkdir()
    for name in ("o.npz", "o.mp4", "a.npy", "b.npy", "o.tmp.npz", "o.json"):
        (out / name).write_bytes(PRECIOUS)
    (out / "dir.mp4").mkdir()
    return out


def assert_clean_error(rc, err, pattern, argparse_error=False):
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if " error: " in ln]
    assert len(errors) == 1, err
    assert rc == 2, (rc, err)
    assert re.search(pattern, errors[0]), f"{pattern!r} not in {errors[0]!r}"
    assert "internal error" not in errors[0]
    if not argparse_error:
        assert errors[0].startswith("memorytalker: error: "), errors[0]


# --------------------------------------------------------------------------------------------
# the case table: (id, argv, the problem the one-line message must name)
# --------------------------------------------------------------------------------------------
def _infer(audio="{in}/good.wav", *extra, out="{out}/o.npz", ckpt="{ckpt}"):
    return ["infer", audio, "-o", out, "--checkpoint", ckpt, *extra]


def _export(*extra, audio="{in}/good.wav"):
    return ["export", audio, "--checkpoint", "{ckpt}", *extra]


def _train(cfg, *extra):
    return ["train", "--stage", "1", "--config", f"{{in}}/cfg_{cfg}.json", "--out", "{out}/run",
            "--no-progress", *extra]


AUDIO_FAULTS = [
    ("audio-missing", _infer("{in}/missing.wav"), r"missing\.wav: no such file"),
    ("audio-folder", _infer("{in}/folder.wav"), r"folder\.wav: is a folder"),
    ("audio-device", _infer("/dev/null"), r"/dev/null: not a regular file"),
    ("audio-empty-bytes", _infer("{in}/empty.wav"), r"empty\.wav: the file is empty"),
    ("audio-text", _infer("{in}/text.wav"), r"text\.wav: not a readable audio file \(unknown or corrupt"),
    ("audio-garbage-mp3", _infer("{in}/garbage.mp3"), r"garbage\.mp3: not a readable audio file \(unknown or corrupt format\)$"),
    ("audio-zero-frames", _infer("{in}/zero_frames.wav"), r"zero_frames\.wav: the file holds no audio samples"),
    ("audio-one-sample", _infer("{in}/one_sample.wav"), r"\(1 samples\) is shorter than the minimum of 100 ms"),
    ("audio-10ms", _infer("{in}/10ms.wav"), r"10\.0 ms of audio .* shorter than the minimum of 100 ms"),
    ("audio-1hz", _infer("{in}/1hz.wav"), r"1hz\.wav: sample rate 1 Hz is not usable.*8000\.\.384000 Hz"),
    ("audio-4khz", _infer("{in}/4khz.wav"), r"sample rate 4000 Hz is not usable"),
    ("audio-nan", _infer("{in}/nan.wav"), r"nan\.wav: 1 of 8000 samples are NaN or infinite"),
    ("audio-inf", _infer("{in}/inf.wav"), r"inf\.wav: 1 of 8000 samples are NaN or infinite"),
    ("audio-too-long", _infer("{in}/long.wav"), r"601\.0 s of audio is longer than the limit of 600 s"),
    ("audio-500khz", _infer("{in}/500khz.wav"), r"sample rate 500000 Hz is not usable"),
    ("audio-nan-second-channel", _infer("{in}/nan_channel2.wav"), r"1 of 8000 samples are NaN"),
    ("audio-text-flac", _infer("{in}/text.flac"), r"text\.flac: not a readable audio file"),
    ("audio-text-ogg", _infer("{in}/text.ogg"), r"text\.ogg: not a readable audio file"),
    ("audio-garbage-m4a", _infer("{in}/garbage.m4a"), r"garbage\.m4a: not a readable audio file \(unknown or corrupt format\)"),
    ("audio-folder-mp3", _infer("{in}/folder.mp3"), r"folder\.mp3: is a folder"),
    ("audio-dangling-link", _infer("{in}/dangling.wav"), r"dangling\.wav: no such file"),
    ("audio-fifo", _infer("{in}/fifo.wav"), r"fifo\.wav: not a regular file"),
    ("export-compare-missing", _export("-o", "{out}/o.mp4", "--compare", "{in}/none.wav"), r"none\.wav: no such file"),
]

CHECKPOINT_FAULTS = [
    ("ckpt-missing", _infer(ckpt="{in}/none.safetensors"), r"none\.safetensors: no such checkpoint file"),
    ("ckpt-folder", _infer(ckpt="{in}/folder.safetensors"), r"folder\.safetensors: is a folder; give the checkpoint"),
    ("ckpt-text", _infer(ckpt="{in}/text.safetensors"), r"text\.safetensors: not a safetensors checkpoint"),
    ("ckpt-truncated", _infer(ckpt="{in}/truncated.safetensors"), r"truncated\.safetensors: not a safetensors checkpoint"),
    ("ckpt-audio-file", _infer(ckpt="{in}/good.wav"), r"good\.wav: not a safetensors checkpoint"),
    ("ckpt-no-metadata", _infer(ckpt="{in}/no_meta.safetensors"), r"not a MemoryTalker checkpoint"),
    ("ckpt-version", _infer(ckpt="{in}/version.safetensors"), r"format version 99 is not supported"),
    ("ckpt-config-list", _infer(ckpt="{in}/config_list.safetensors"), r"broken model config \(model_config: expected a JSON object, got list\)"),
    ("ckpt-config-str-int", _infer(ckpt="{in}/config_str_int.safetensors"), r'model_config\.n_slots = "16": expected an integer'),
    ("ckpt-config-backbone-str", _infer(ckpt="{in}/config_backbone_str.safetensors"), r"model_config\.backbone: expected a JSON object, got str"),
    ("ckpt-config-typo", _infer(ckpt="{in}/config_typo.safetensors"), r"unknown ModelConfig field\(s\) \['chanels'\]"),
    ("ckpt-config-json", _infer(ckpt="{in}/config_json.safetensors"), r"broken model config \(Expecting property name"),
    ("ckpt-config-heads", _infer(ckpt="{in}/config_heads.safetensors"), r"model\.channels = 16 must be a multiple of model\.heads = 3"),
    ("ckpt-info-list", _infer(ckpt="{in}/info_list.safetensors"), r"broken info metadata \(a JSON list"),
    ("ckpt-nan-weight", _infer(ckpt="{in}/nan_weight.safetensors"), r"NaN/inf weights in decoder\.head\.\w+ \(1 of \d+\)"),
    ("ckpt-nan-template", _infer(ckpt="{in}/nan_template.safetensors"), r"asset\.template\) has 1 NaN/inf coordinates"),
    ("ckpt-no-template", _infer(ckpt="{in}/no_template.safetensors"), r"has no neutral template"),
    ("ckpt-template-shape", _infer(ckpt="{in}/template_shape.safetensors"), r"template has shape \(10, 3\) but the model expects \(4706, 3\)"),
    ("ckpt-missing-weight", _infer(ckpt="{in}/missing_weight.safetensors"), r"does not fit its config: missing weights \['decoder\.head"),
    ("ckpt-weight-shape", _infer(ckpt="{in}/weight_shape.safetensors"), r"shape mismatch decoder\.head\.\w+: checkpoint \(3, 3\)"),
    ("ckpt-triangles", _infer(ckpt="{in}/triangles.safetensors"), r"asset\.triangles \(1, 3\) are not \(F, 3\) indices into 4706"),
    ("ckpt-other-format", _infer(ckpt="{in}/other_format.safetensors"), r"not a MemoryTalker checkpoint \(format='someone-else'\)"),
    ("ckpt-config-negative", _infer(ckpt="{in}/config_negative.safetensors"), r"model\.n_slots = -1: must be >= 1"),
    ("ckpt-config-variant", _infer(ckpt="{in}/config_variant.safetensors"), r"model\.variant 'nope' is not one of compact, release"),
    ("ckpt-config-fps-nan", _infer(ckpt="{in}/config_fps_nan.safetensors"), r"model\.fps = nan: must be > 0"),
    ("ckpt-config-null", _infer(ckpt="{in}/config_null.safetensors"), r"model_config\.channels = null: expected an integer"),
    ("ckpt-no-config", _infer(ckpt="{in}/no_config.safetensors"), r"has no model_config metadata"),
    ("ckpt-empty-file", _infer(ckpt="{in}/empty.safetensors"), r"empty\.safetensors: not a safetensors checkpoint"),
]

TEMPLATE_FAULTS = [
    ("tpl-missing", _infer("{in}/good.wav", "--template", "{in}/none.npy"), r"template file not found: .*none\.npy"),
    ("tpl-suffix", _infer("{in}/good.wav", "--template", "{in}/tpl.xyz"), r"unsupported type '\.xyz'"),
    ("tpl-nan", _infer("{in}/good.wav", "--template", "{in}/tpl_nan.npy"), r"tpl_nan\.npy: vertices contain NaN or inf"),
    ("tpl-vertex-count", _infer("{in}/good.wav", "--template", "{in}/tpl_small.npy"), r"template has shape \(12, 3\), but the model animates \(4706, 3\)"),
    ("tpl-empty", _infer("{in}/good.wav", "--template", "{in}/tpl_empty.npy"), r"expected \(V, 3\) vertices, got shape \(0, 3\)"),
    ("tpl-4-columns", _infer("{in}/good.wav", "--template", "{in}/tpl_2d.npy"), r"expected \(V, 3\) vertices, got shape \(10, 4\)"),
    ("tpl-object-npy", _infer("{in}/good.wav", "--template", "{in}/tpl_object.npy"), r"cannot be read: Object arrays cannot be loaded"),
    ("tpl-strings-npy", _infer("{in}/good.wav", "--template", "{in}/tpl_strings.npy"), r"vertices are not numbers"),
    ("tpl-text-npy", _infer("{in}/good.wav", "--template", "{in}/tpl_text.npy"), r"tpl_text\.npy cannot be read"),
    ("tpl-obj-short-vertex", _infer("{in}/good.wav", "--template", "{in}/tpl_bad.obj"), r"tpl_bad\.obj, line 1: a vertex needs x y z"),
    ("tpl-obj-words", _infer("{in}/good.wav", "--template", "{in}/tpl_words.obj"), r"tpl_words\.obj cannot be read"),
    ("tpl-ply-no-xyz", _infer("{in}/good.wav", "--template", "{in}/tpl_bad.ply"), r"the PLY vertex element needs x, y, z"),
    ("tpl-ply-cut", _infer("{in}/good.wav", "--template", "{in}/tpl_cut.ply"), r"declares 100 vertices; the file is cut off after 0"),
    ("tpl-ply-not-ply", _infer("{in}/good.wav", "--template", "{in}/tpl_noply.ply"), r"not a PLY file"),
    ("tpl-evil-pickle", _infer("{in}/good.wav", "--template", "{in}/evil.pkl:S"), r"refused posix\.system: only numpy arrays"),
    ("tpl-pickle-subject", _infer("{in}/good.wav", "--template", "{in}/two.pkl"), r"name a subject as FILE\.pkl:SUBJECT; it holds A, B"),
    ("tpl-pickle-unknown", _infer("{in}/good.wav", "--template", "{in}/two.pkl:C"), r"no subject 'C'; it holds A, B"),
    ("tpl-pickle-list", _infer("{in}/good.wav", "--template", "{in}/list.pkl"), r"holds a list, expected a dict"),
    ("tpl-obj-inf", _infer("{in}/good.wav", "--template", "{in}/tpl_inf.obj"), r"tpl_inf\.obj: vertices contain NaN or inf"),
    ("tpl-folder", _infer("{in}/good.wav", "--template", "{in}/tpl_folder.npy"), r"tpl_folder\.npy: is a folder"),
    ("tpl-pickle-flat", _infer("{in}/good.wav", "--template", "{in}/flat_bad.pkl"), r"subject 'S' .* has shape \(10,\), expected \(V, 3\)"),
    ("tpl-pickle-nan", _infer("{in}/good.wav", "--template", "{in}/nan.pkl"), r"subject 'S' .* has NaN/inf values"),
    ("tpl-good-but-audio-bad", _infer("{in}/text.wav", "--template", "{in}/tpl_good.npy"), r"text\.wav: not a readable"),
]

OVERRIDE_FAULTS = [
    ("scale-nan", _infer("{in}/good.wav", "--style-scale", "nan"), r"style scale nan: must be a finite number"),
    ("scale-inf", _infer("{in}/good.wav", "--style-scale", "inf"), r"style scale inf: must be a finite number"),
    ("scale-minus-inf", _infer("{in}/good.wav", "--style-scale=-inf"), r"style scale -inf: must be a finite"),
    ("scale-huge", _infer("{in}/good.wav", "--style-scale", "1e30"), r"style scale 1e\+30: must be a finite number in \[-100, 100\]"),
    ("slot-nan", _infer("{in}/good.wav", "--slot", "3=nan"), r"slot 3 weight nan: must be a finite number"),
    ("slot-inf", _infer("{in}/good.wav", "--slot", "3=inf"), r"slot 3 weight inf"),
    ("slot-huge", _infer("{in}/good.wav", "--slot", "1=1e38"), r"slot 1 weight 1e\+38"),
    ("slot-out-of-range", _infer("{in}/good.wav", "--slot", "99=1"), r"slot 99 out of range: the model has slots 0\.\.7"),
    ("slot-negative", _infer("{in}/good.wav", "--slot=-1=2"), r"slot override \(-1, 2\.0\): the slot must be an index >= 0"),
    ("slot-no-weight", _infer("{in}/good.wav", "--slot", "3"), r"--slot '3': expected K=W"),
    ("slot-words", _infer("{in}/good.wav", "--slot", "a=b"), r"--slot 'a=b': expected K=W"),
    ("slot-two-equals", _infer("{in}/good.wav", "--slot", "3=1=2"), r"--slot '3=1=2': expected K=W"),
    ("slot-float-index", _infer("{in}/good.wav", "--slot", "2.5=1"), r"--slot '2\.5=1': expected K=W"),
    ("scale-text", _infer("{in}/good.wav", "--style-scale", "big"), r"argument --style-scale: invalid float value: 'big'"),
    ("scale-too-big", _infer("{in}/good.wav", "--style-scale", "101"), r"style scale 101\.0: must be a finite number in \[-100, 100\]"),
    ("slot-too-small", _infer("{in}/good.wav", "--slot=2=-101"), r"slot 2 weight -101\.0"),
    ("slot-empty-weight", _infer("{in}/good.wav", "--slot", "3="), r"--slot '3=': expected K=W"),
    ("slot-empty-index", _infer("{in}/good.wav", "--slot", "=3"), r"--slot '=3': expected K=W"),
    ("slot-hex-weight", _infer("{in}/good.wav", "--slot", "3=0x10"), r"--slot '3=0x10': expected K=W"),
    ("slot-huge-index", _infer("{in}/good.wav", "--slot", "100000000000=1"), r"slot 100000000000 out of range"),
    ("slot-second-bad", _infer("{in}/good.wav", "--slot", "1=0.5", "--slot", "2=nan"), r"slot 2 weight nan"),
    ("slot-twice", _infer("{in}/good.wav", "--slot", "3=1", "--slot", "3=2"),
     r"--slot '3=2': slot 3 is already given \(--slot 3=1\); give each slot once"),
    ("slot-twice-spelled-otherwise", _infer("{in}/good.wav", "--slot", "3=1", "--slot", "03=1"),
     r"--slot '03=1': slot 03 is already given \(--slot 3=1\)"),
    ("export-slot-twice", _export("-o", "{out}/o.mp4", "--slot", "1=0.5", "--slot", "2=1", "--slot", "1=2"),
     r"--slot '1=2': slot 1 is already given \(--slot 1=0\.5\)"),
]

OUTPUT_FAULTS = [
    ("infer-out-missing-folder", _infer(out="{out}/nodir/o.npz"), r"the folder .*nodir does not exist"),
    ("infer-out-is-folder", _infer(out="{out}/dir.mp4"), r"dir\.mp4: it is a folder"),
    ("infer-out-empty", _infer(out=""), r"argument -o/--output: no output path given"),
    ("infer-out-proc", _infer(out="/proc/o.npz"), r"cannot write /proc/o\.npz: files cannot be created in /proc"),
    ("infer-out-below-file", _infer(out="{out}/o.npz/x.npz"), r"o\.npz is not a folder"),
    ("infer-out-suffix", _infer(out="{out}/o.txt"), r"o\.txt: infer writes a \.npz archive"),
    ("export-suffix", _export("-o", "{out}/o.gif"), r"cannot tell the format of .*o\.gif from its suffix '\.gif'"),
    ("export-two-npy", _export("-o", "{out}/a.npy", "--npy", "{out}/b.npy"), r"two \.npy outputs: -o .*a\.npy and --npy .*b\.npy"),
    ("export-two-npz", _export("-o", "{out}/o.npz", "--npz", "{out}/c.npz"), r"two \.npz outputs"),
    ("export-same-file-twice", _export("--npz", "{out}/x.npz", "--run-json", "{out}/x.npz"), r"x\.npz is given for two outputs"),
    ("export-missing-folder", _export("-o", "{out}/nodir/o.mp4"), r"the folder .*nodir does not exist"),
    ("export-out-is-folder", _export("-o", "{out}/dir.mp4"), r"dir\.mp4: it is a folder"),
    ("export-out-empty", _export("-o", ""), r"argument -o/--output: no output path given"),
    ("export-proc", _export("-o", "/proc/o.mp4"), r"files cannot be created in /proc"),
    ("export-obj-dir-is-file", _export("--obj-dir", "{out}/o.npz"), r"cannot write into .*o\.npz: it is a file, not a folder"),
    ("export-run-json-missing-folder", _export("--npz", "{out}/x.npz", "--run-json", "{out}/nodir/r.json"), r"nodir does not exist"),
    ("export-nothing", _export(), r"nothing to export"),
    ("export-five-clips", _export("-o", "{out}/o.mp4", "--compare", "{in}/good.wav", "{in}/good.wav",
                                  "{in}/good.wav", "{in}/good.wav"), r"at most 4 clips side by side, got 5"),
    ("export-bad-audio", _export("-o", "{out}/o.mp4", audio="{in}/text.wav"), r"text\.wav: not a readable audio file"),
    ("export-bad-compare-audio", _export("-o", "{out}/o.mp4", "--compare", "{in}/1hz.wav"), r"sample rate 1 Hz"),
    ("export-bad-template", _export("-o", "{out}/o.mp4", "--template", "{in}/tpl_small.npy"), r"\(12, 3\)"),
    ("export-bad-slot", _export("-o", "{out}/o.mp4", "--slot", "40=1"), r"slot 40 out of range"),
    ("export-tiny-width", _export("-o", "{out}/o.mp4", "--width", "8"), r"width 8 too small"),
    ("export-huge-width", _export("-o", "{out}/o.mp4", "--width", "100000"), r"width 100000 too large \(4096 pixels per pane at most\)"),
    ("export-huge-height", _export("--png-dir", "{out}/frames", "--height", "5000"), r"height 5000 too large"),
    ("export-png-dir-is-file", _export("--png-dir", "{out}/o.npz"), r"it is a file, not a folder"),
    ("export-ply-dir-missing-parent", _export("--ply-dir", "{out}/nodir/frames"), r"nodir does not exist"),
    ("export-two-png-folders", _export("-o", "{out}/frames", "--png-dir", "{out}/other"), r"give the PNG folder once"),
    ("export-npz-over-the-audio", _export("--npz", "{in}/good.wav"), r"cannot write .*good\.wav: it is an audio clip of this command"),
    ("export-run-json-over-the-checkpoint", _export("--npy", "{out}/o.npy", "--run-json", "{ckpt}"),
     r"tiny\.safetensors: it is the checkpoint of this command"),
    ("export-npy-over-the-template", _export("--npy", "{in}/tpl_good.npy", "--template", "{in}/tpl_good.npy"),
     r"tpl_good\.npy: it is the template of this command"),
    ("eval-json-over-the-checkpoint", ["eval", "--checkpoint", "{ckpt}", "--data", "{corpus}", "--json", "{ckpt}"],
     r"tiny\.safetensors: it is a checkpoint of this command"),
    ("export-npy-below-file", _export("--npy", "{out}/o.npz/x.npy"), r"o\.npz is not a folder"),
    ("eval-json-is-markdown", ["eval", "--checkpoint", "{ckpt}", "--data", "{corpus}", "--json", "{out}/r.txt",
                               "--markdown", "{out}/r.txt"], r"--json and --markdown both name"),
    ("eval-json-missing-folder", ["eval", "--checkpoint", "{ckpt}", "--data", "{in}/nodata", "--json",
                                  "{out}/nodir/r.json"], r"cannot write .*r\.json: the folder .*nodir does not exist"),
    ("eval-markdown-is-folder", ["eval", "--checkpoint", "{ckpt}", "--data", "{corpus}", "--markdown",
                                 "{out}/dir.mp4"], r"dir\.mp4: it is a folder"),
    ("eval-json-empty", ["eval", "--checkpoint", "{ckpt}", "--data", "{corpus}", "--json", ""], r"argument --json: no output path given"),
    ("eval-evil-templates", ["eval", "--checkpoint", "{ckpt}", "--data", "{evil_corpus}", "--json", "{out}/r.json",
                             "--no-progress"], r"refused posix\.system: only numpy arrays"),
    ("eval-missing-data", ["eval", "--checkpoint", "{ckpt}", "--data", "{in}/nodata"], r"dataset folder not found"),
    ("eval-bad-checkpoint", ["eval", "--checkpoint", "{in}/text.safetensors", "--data", "{corpus}"], r"not a safetensors checkpoint"),
]

def _release(pth, *extra, out="{out}/r.safetensors"):
    return ["import-release", pth, "-o", out, "--dataset", "vocaset", "--template", "{release_tpl}", *extra]


RELEASE_AND_NEW_EXPORT_FAULTS = [
    ("release-missing", _release("{in}/none.pth"), r"none\.pth: no such file"),
    ("release-text", _release("{in}/text.pth"), r"text\.pth: not a readable torch checkpoint"),
    ("release-evil-pickle", _release("{in}/evil.pth"), r"evil\.pth: refused: it refers to .*nothing was run"),
    ("release-out-suffix", _release("{in}/text.pth", out="{out}/r.pt"), r"must be a \.safetensors checkpoint"),
    ("release-out-missing-folder", _release("{in}/text.pth", out="{out}/nodir/r.safetensors"), r"nodir does not exist"),
    ("release-out-empty", _release("{in}/text.pth", out=""), r"argument -o/--output: no output path given"),
    ("release-template-missing", ["import-release", "{in}/text.pth", "-o", "{out}/r.safetensors", "--dataset",
                                  "vocaset", "--template", "{in}/none.npy"], r"template file not found"),
    ("export-glb-suffix", _export("--glb", "{out}/x.obj"), r"a glTF binary must end in \.glb"),
    ("export-arkit-suffix", _export("--arkit", "{out}/x.txt"), r"ARKit curves are written as \.csv"),
    ("export-arkit-smoothness-negative", _export("--arkit", "{out}/a.csv", "--arkit-smoothness=-1"),
     r"--arkit-smoothness must be a number >= 0, got -1"),
    ("export-arkit-smoothness-nan", _export("--arkit", "{out}/a.csv", "--arkit-smoothness", "nan"),
     r"--arkit-smoothness must be a number >= 0, got nan"),
    ("export-glb-missing-folder", _export("--glb", "{out}/nodir/x.glb"), r"nodir does not exist"),
    ("export-two-glb", _export("-o", "{out}/a.glb", "--glb", "{out}/b.glb"), r"two \.glb outputs"),
    ("export-arkit-is-folder", _export("--arkit", "{out}/dir.mp4"), r"ARKit curves are written as \.csv"),
    ("export-arkit-timecode-format", _export("--arkit", "{out}/a.csv", "--arkit-timecode-start", "10:00:00"),
     r"timecode '10:00:00' is not HH:MM:SS:FF"),
    ("export-arkit-timecode-hours", _export("--arkit", "{out}/a.csv", "--arkit-timecode-start", "24:00:00:00"),
     r"timecode '24:00:00:00' is out of range"),
    ("export-arkit-timecode-frames", _export("--arkit", "{out}/a.csv", "--arkit-timecode-start", "10:00:00:45"),
     r"timecode '10:00:00:45' is out of range: .* frames 0-29 \(at 30 fps\)"),     # the clip's rate
    ("export-arkit-timecode-no-csv", _export("--arkit", "{out}/a.a2f.json", "--arkit-timecode-start",
                                             "10:00:00:00"), r"timecode of a Live Link Face \.csv"),
    ("export-pane-slot-twice", _export("-o", "{out}/o.mp4", "--pane", "{in}/good.wav --slot 3=1 --slot 3=2"),
     r"--pane '.*good\.wav --slot 3=1 --slot 3=2': --slot '3=2': slot 3 is already given"),
    ("export-pane-unknown-option", _export("-o", "{out}/o.mp4", "--pane", "{in}/good.wav --nope"),
     r"--pane '.*good\.wav --nope': unrecognized arguments: --nope"),
    ("export-pane-empty", _export("-o", "{out}/o.mp4", "--pane", ""), r"--pane '': the following arguments are required: audio"),
    ("export-pane-missing-audio", _export("-o", "{out}/o.mp4", "--pane", "{in}/missing.wav"), r"missing\.wav: no such file"),
    ("export-pane-bad-checkpoint", _export("-o", "{out}/o.mp4", "--pane", "{in}/good.wav --checkpoint {in}/text.safetensors"),
     r"text\.safetensors: not a safetensors checkpoint"),
    ("export-pane-bad-slot", _export("-o", "{out}/o.mp4", "--pane", "{in}/good.wav --slot 40=1"), r"slot 40 out of range"),
    ("export-five-panes", _export("-o", "{out}/o.mp4", "--compare", "{in}/good.wav", "{in}/good.wav", "{in}/good.wav",
                                  "--pane", "{in}/good.wav"), r"at most 4 clips side by side, got 5"),
    ("export-sound-out-of-range", _export("-o", "{out}/o.mp4", "--sound", "2"), r"--sound 2: give a pane from 1 to 1 \(0: no sound\)"),
    ("export-pane-over-the-audio", _export("--npz", "{in}/ch6.wav", "--pane", "{in}/ch6.wav"),
     r"ch6\.wav: it is an audio clip of this command"),
]

def _lipsync(*extra, audio="{in}/good.wav"):
    return ["lipsync", audio, "--checkpoint", "{ckpt}", *extra]


LIPSYNC_FAULTS = [
    # --closure in a pane (the command's own --closure: test_closure_takes_only_auto_or_off)
    ("closure-unknown-pane", _export("-o", "{out}/o.mp4", "--pane", "{in}/good.wav --closure 1"), r"--closure: invalid choice: '1'"),
    ("lipsync-audio-missing", _lipsync(audio="{in}/missing.wav"), r"missing\.wav: no such file"),
    ("lipsync-audio-nan", _lipsync(audio="{in}/nan.wav"), r"nan\.wav: 1 of 8000 samples are NaN or infinite"),
    ("lipsync-alignment-missing", _lipsync("--alignment", "{in}/none.phones.json"), r"none\.phones\.json: no such alignment file"),
    ("lipsync-alignment-folder", _lipsync("--alignment", "{in}/folder.wav"), r"folder\.wav: cannot read the alignment"),
    ("lipsync-alignment-broken", _lipsync("--alignment", "{in}/al_broken.phones.json"), r"al_broken\.phones\.json: not a TextGrid, label or JSON"),
    ("lipsync-alignment-unknown-phone", _lipsync("--alignment", "{in}/al_unknown.phones.json"), r"unknown phone label 'QQ': neither ARPAbet"),
    ("lipsync-alignment-bad-times", _lipsync("--alignment", "{in}/al_times.phones.json"), r"entry 0 \('M', 0\.3, 0\.1\): bad times"),
    ("lipsync-alignment-only-silence", _lipsync("--alignment", "{in}/al_silence.phones.json"), r"the alignment holds no phone"),
    ("lipsync-alignment-other-clip", _lipsync("--alignment", "{in}/al_other_clip.phones.json"),
     r"its phones run to 41\.00 s but the clip is 0\.60 s long: is it this clip's alignment\?"),
    ("lipsync-alignment-not-rows", _lipsync("--alignment", "{in}/al_rows.phones.json"), r"expected a list of \[phone, start_s, end_s\]"),
    ("lipsync-alignment-audio", _lipsync("--alignment", "{in}/good.wav"), r"good\.wav: cannot read the alignment"),
    ("lipsync-alignment-and-transcript", _lipsync("--alignment", "{in}/al_silence.phones.json", "--transcript", "hello"),
     r"argument --transcript: not allowed with argument --alignment"),
    ("lipsync-transcript-digits", _lipsync("--transcript", "in 1455"), r"the transcript has digits \(1455\): write numbers as words"),
    ("lipsync-transcript-empty", _lipsync("--transcript", " ... "), r"the transcript has no words"),
    ("lipsync-json-missing-folder", _lipsync("--json", "{out}/nodir/r.json"), r"nodir does not exist"),
    ("lipsync-json-is-folder", _lipsync("--json", "{out}/dir.mp4"), r"dir\.mp4: it is a folder"),
    ("lipsync-json-empty", _lipsync("--json", ""), r"argument --json: no output path given"),
    ("lipsync-json-is-the-audio", _lipsync("--json", "{in}/good.wav"), r"good\.wav: it is the audio of this command"),
    ("lipsync-json-is-the-alignment", _lipsync("--alignment", "{in}/al_silence.phones.json", "--json", "{in}/al_silence.phones.json"),
     r"al_silence\.phones\.json: it is the alignment of this command"),
    ("lipsync-bad-checkpoint", ["lipsync", "{in}/good.wav", "--checkpoint", "{in}/text.safetensors"],
     r"text\.safetensors: not a safetensors checkpoint"),
    ("lipsync-bad-slot", _lipsync("--slot", "40=1"), r"slot 40 out of range"),
    ("lipsync-bad-template", _lipsync("--template", "{in}/tpl_small.npy"), r"template has shape \(12, 3\), but the model animates \(4706, 3\)"),
]

CONFIG_FAULTS = [
    ("cfg-missing", ["train", "--stage", "1", "--config", "{in}/none.json", "--out", "{out}/run"], r"none\.json: no such config file"),
    ("cfg-syntax", _train("syntax"), r"cfg_syntax\.json: not valid JSON"),
    ("cfg-typo-top", _train("typo_top"), r"unknown key\(s\) \['modle'\]"),
    ("cfg-list", _train("list"), r"cfg_list\.json: expected a JSON object, got list"),
    ("cfg-batch0", _train("batch0"), r"cfg_batch0\.json: stage1\.batch_size = 0: must be >= 1"),
    ("cfg-batch-str", _train("batch_str"), r'stage1\.batch_size = "8": expected an integer'),
    ("cfg-batch-bool", _train("batch_bool"), r"stage1\.batch_size = true: expected an integer"),
    ("cfg-lr-str", _train("lr_str"), r'stage1\.lr = "fast": expected a number'),
    ("cfg-lr-negative", _train("lr_neg"), r"stage1\.lr = -1: must be > 0"),
    ("cfg-epochs0", _train("epochs0"), r"stage1\.epochs = 0: must be >= 1"),
    ("cfg-typo-stage", _train("typo_stage"), r"stage1: unknown TrainConfig field\(s\) \['epoch'\]"),
    ("cfg-typo-backbone", _train("typo_backbone"), r"model\.backbone: unknown BackboneConfig field\(s\) \['nmae'\]"),
    ("cfg-backbone-list", _train("backbone_list"), r"model\.backbone: expected a JSON object, got list"),
    ("cfg-model-list", _train("model_list"), r"model: expected a JSON object, got list"),
    ("cfg-channels-str", _train("channels_str"), r'model\.channels = "96": expected an integer'),
    ("cfg-heads", _train("heads"), r"model\.channels = 96 must be a multiple of model\.heads = 5"),
    ("cfg-dropout", _train("dropout"), r"model\.dropout = 1\.5: must be in \[0, 1\)"),
    ("cfg-typo-model", _train("typo_model"), r"unknown ModelConfig field\(s\) \['chanels'\]"),
    ("cfg-data-kind", _train("data_kind"), r"data\.kind 'vocasett' is not one of auto"),
    ("cfg-data-root-int", _train("data_root_int"), r"data\.root = 3: expected a string"),
    ("cfg-head-epochs", _train("head_epochs"), r'phone_head\.epochs = "x": expected an integer'),
    ("cfg-stage-list", _train("stage_list"), r"stage2: expected a JSON object, got list"),
    ("cfg-select", _train("select"), r"stage1\.select 'worst' is not one of best, last"),
    ("cfg-out-file", ["train", "--stage", "1", "--config", "{in}/cfg_out_file.json"], r"good\.wav is a file, not a folder"),
    ("cfg-out-empty", ["train", "--stage", "1", "--config", "{in}/cfg_out_empty.json"], r"out is empty"),
    ("cfg-weight-negative", _train("weight_neg"), r"stage1\.weight_mse = -1: must be >= 0"),
    ("cfg-grad-clip-str", _train("grad_clip_str"), r'stage1\.grad_clip = "1": expected a number'),
    ("cfg-threads0", _train("threads0"), r"stage2\.num_threads = 0: must be >= 1"),
    ("cfg-max-utterances0", _train("max_utts0"), r"stage1\.max_train_utterances = 0: must be >= 1"),
    ("cfg-lr-schedule", _train("schedule"), r"stage1\.lr_schedule 'linear' is not one of cosine, constant"),
    ("cfg-align", _train("align"), r"stage1\.align 'kl' is not one of auto, release"),
    ("cfg-variant", _train("variant"), r"model\.variant 'paper' is not one of compact, release"),
    ("cfg-head", _train("head"), r"model\.head 'audio' is not one of phone, motion"),
    ("cfg-kappa-negative", _train("kappa_neg"), r"model\.kappa = -2: must be > 0"),
    ("cfg-slot-labels-int", _train("labels_int"), r"model\.slot_labels = \[1, 2\]: expected a list of strings or null"),
    ("cfg-data-list", _train("data_list"), r"data: expected a JSON object, got list"),
    ("cfg-phone-head-list", _train("phone_head_list"), r"phone_head: expected a JSON object, got list"),
    ("cfg-epochs-null", _train("epochs_null"), r"stage1\.epochs = null: expected an integer"),
    ("cfg-style-typo", _train("style_typo"), r"model\.style: unknown StyleEncoderConfig field\(s\) \['chanels'\]"),
    ("cfg-style-dropout", _train("style_dropout"), r"model\.style\.dropout = -0\.5: must be in \[0, 1\)"),
    ("cli-epochs-negative", _train("epochs0", "--epochs", "-3"), r"stage1\.epochs = -3: must be >= 1"),
    ("cli-set-batch0", _train("epochs0", "--epochs", "2", "--set", "stage1.batch_size=0"), r"stage1\.batch_size = 0"),
    ("cli-set-gap-negative", _train("epochs0", "--epochs", "2", "--set", "stage1.weight_gap=-1"),
     r"stage1\.weight_gap = -1(\.0)?: must be >= 0"),
    ("cli-set-gap-nan", _train("epochs0", "--epochs", "2", "--set", "stage1.weight_gap=NaN"),
     r"stage1\.weight_gap = nan: must be >= 0"),
    ("cli-set-sealed-weight-0", _train("epochs0", "--epochs", "2", "--set", "stage2.gap_sealed_weight=0"),
     r"stage2\.gap_sealed_weight = 0(\.0)?: must be > 0"),
    ("cli-set-typo", _train("epochs0", "--epochs", "2", "--set", "model.backbone.nmae=1"), r"unknown BackboneConfig field"),
    ("cli-set-below-value", _train("epochs0", "--epochs", "2", "--set", "out.x=1"), r"out is not a JSON object; cannot set out\.x"),
    ("cli-set-twice", _train("epochs0", "--set", "stage1.lr=1e-3", "--set", "stage1.lr=1e-2"),
     r"--set 'stage1\.lr=1e-2': key stage1\.lr is already given \(--set stage1\.lr=1e-3\)"),
    ("cli-set-and-epochs", _train("epochs0", "--epochs", "2", "--set", "stage1.epochs=5"),
     r"--set 'stage1\.epochs=5': key stage1\.epochs is already given \(--epochs 2\)"),
    ("cli-set-and-out", _train("epochs0", "--set", "out={out}/other"), r"key out is already given \(--out "),
    ("cli-set-no-equals", _train("epochs0", "--set", "stage1.lr"), r"--set 'stage1\.lr': expected KEY=JSON"),
    ("cli-missing-data", ["train", "--stage", "1", "--data", "{in}/nodata", "--out", "{out}/run", "--no-progress"], r"dataset folder not found"),
    ("cli-init-missing", ["train", "--stage", "2", "--data", "{corpus}", "--out", "{out}/run", "--init",
                          "{in}/none.safetensors", "--no-progress", "--set", "model.head=\"motion\"",
                          "--set", "data.lip_indices=\"{corpus}/lips.npy\""], r"none\.safetensors: no such checkpoint file"),
]

# --- round 3 (issue 21) ---------------------------------------------------------------------
LONG = "a" * 252         # + ".npz": 256 bytes, one more than a file name can have
FIFO = r"not a regular file \(a named pipe \(FIFO\)\)"
TOO_LONG = r"the name is 256 bytes long, file names can have at most 255 bytes"


def _synth(*extra):
    return ["data", "synth", "--out", "{out}/corpus", "--preset", "smoke", "--no-progress", *extra]


def _init(ckpt, *extra):
    return ["train", "--stage", "2", "--data", "{corpus}", "--out", "{out}/run", "--init", ckpt,
            "--no-progress", "--set", "data.lip_indices=\"{corpus}/lips.npy\"", *extra]


ROUND3_FAULTS = [
    # 2: special files as inputs are refused before they are opened (a FIFO blocked for ever)
    ("r3-fifo-checkpoint", _infer(ckpt="{in}/fifo.safetensors"), rf"fifo\.safetensors: {FIFO}; give the checkpoint"),
    ("r3-device-checkpoint", _infer(ckpt="/dev/null"), r"/dev/null: not a regular file \(a device\)"),
    ("r3-fifo-template-npy", _infer("{in}/good.wav", "--template", "{in}/fifo.npy"), rf"fifo\.npy: {FIFO}; give the template"),
    ("r3-fifo-template-obj", _infer("{in}/good.wav", "--template", "{in}/fifo.obj"), rf"fifo\.obj: {FIFO}"),
    ("r3-fifo-template-pkl", _infer("{in}/good.wav", "--template", "{in}/fifo.pkl:S"), rf"fifo\.pkl: {FIFO}"),
    ("r3-device-template", _infer("{in}/good.wav", "--template", "/dev/null"), r"/dev/null: not a regular file \(a device\)"),
    ("r3-fifo-export-checkpoint", _export("-o", "{out}/o.mp4", "--pane", "{in}/good.wav --checkpoint {in}/fifo.safetensors"),
     rf"fifo\.safetensors: {FIFO}"),
    ("r3-fifo-config", ["train", "--stage", "1", "--config", "{in}/fifo.json", "--out", "{out}/run"], rf"fifo\.json: {FIFO}; give the config"),
    ("r3-folder-config", ["train", "--stage", "1", "--config", "{in}/folder.wav", "--out", "{out}/run"], r"folder\.wav: is a folder; give the config"),
    ("r3-fifo-init", _init("{in}/fifo.safetensors"), rf"fifo\.safetensors: {FIFO}"),
    ("r3-fifo-eval-checkpoint", ["eval", "--checkpoint", "{in}/fifo.safetensors", "--data", "{corpus}"], rf"fifo\.safetensors: {FIFO}"),
    ("r3-fifo-lip-indices", ["eval", "--checkpoint", "{ckpt}", "--data", "{corpus}", "--lip-indices", "{in}/fifo.npy"],
     rf"fifo\.npy: {FIFO}; give the lips index file"),
    ("r3-fifo-metadata", ["eval", "--checkpoint", "{ckpt}", "--data", "{in}/fifo_meta_corpus", "--kind", "synthetic"],
     rf"metadata\.json: {FIFO}; give the metadata"),
    ("r3-fifo-release", _release("{in}/fifo.pth"), rf"fifo\.pth: {FIFO}; give the release checkpoint"),
    ("r3-fifo-hubert-config", _release("{release_pth}", "--hubert-config", "{in}/fifo.json"), rf"fifo\.json: {FIFO}; give the HuBERT config"),
    ("r3-fifo-release-template", ["import-release", "{release_pth}", "-o", "{out}/r.safetensors", "--dataset", "vocaset",
                                  "--template", "{in}/fifo.npy"], rf"fifo\.npy: {FIFO}"),
    ("r3-long-input-name", _infer("{in}/" + "b" * 300 + ".wav"), r"no such file \(the name is 304 bytes long"),
    ("r3-long-checkpoint-name", _infer(ckpt="{in}/" + "c" * 300 + ".safetensors"), r"no such file \(the name is 312 bytes long"),
    # 4: integer weights refused by name (float16/bfloat16/float64 load: test_checkpoint_dtypes_load)
    ("r3-ckpt-int-weights", _infer(ckpt="{in}/int32.safetensors"),
     r"int32\.safetensors: integer weights where the model has real numbers: content_head\.bias \(int32\)"),
    ("r3-release-int-weights", _release("{in}/int_release.pth", "--hubert-config", "{hub}"),
     r"integer weights where the model has real numbers: output_proj\.weight \(int32\)"),
    # 6: one line before the slow work
    ("r3-train-init-vertex-count", _init("{release_ckpt}"),
     r"release\.safetensors: the checkpoint animates 100 vertices, but the vocaset dataset at .* has 24"),
    ("r3-eval-vertex-count", ["eval", "--checkpoint", "{release_ckpt}", "--data", "{corpus}", "--lip-indices", "{corpus}/lips.npy"],
     r"release\.safetensors: the model animates 100 vertices, but the vocaset dataset at .* has 24"),
    ("r3-meta-fps-text-eval", ["eval", "--checkpoint", "{ckpt}", "--data", "{in}/meta_fps_text"],
     r"metadata\.json: 'fps' = \"thirty\": expected a frame rate, a number > 0"),
    ("r3-meta-fps-text-train", ["train", "--stage", "1", "--data", "{in}/meta_fps_text", "--out", "{out}/run", "--no-progress"],
     r"metadata\.json: 'fps' = \"thirty\": expected a frame rate"),
    ("r3-meta-fps-zero", ["eval", "--checkpoint", "{ckpt}", "--data", "{in}/meta_fps_zero"], r"'fps' = 0: expected a frame rate"),
    ("r3-meta-fps-bool", ["eval", "--checkpoint", "{ckpt}", "--data", "{in}/meta_fps_bool"], r"'fps' = true: expected a frame rate"),
    ("r3-meta-utterances-int", ["eval", "--checkpoint", "{ckpt}", "--data", "{in}/meta_utts"], r"'utterances' is a int, expected a list"),
    ("r3-hubert-hidden-str", _release("{release_pth}", "--hubert-config", "{in}/hub_hidden_str.json"),
     r"HuBERT config .*hub_hidden_str\.json: not a usable HuBERT config \(.*'hidden_size'"),
    ("r3-hubert-layers-float", _release("{release_pth}", "--hubert-config", "{in}/hub_layers_float.json"),
     r"not a usable HuBERT config \(.*'num_hidden_layers' expected int, got float"),
    ("r3-hubert-conv-short", _release("{release_pth}", "--hubert-config", "{in}/hub_conv_short.json"),
     r"hub_conv_short\.json: not a usable HuBERT config \(.*convolutional layers"),
    ("r3-hubert-activation", _release("{release_pth}", "--hubert-config", "{in}/hub_act.json"),
     r"state_dict\.pth: the HuBERT config does not build \(KeyError: 'nope'\)"),
    ("r3-hubert-heads", _release("{release_pth}", "--hubert-config", "{in}/hub_heads.json"),
     r"the HuBERT config does not build \(ValueError: embed_dim must be divisible by num_heads"),
    ("r3-hubert-vocab0", _release("{release_pth}", "--hubert-config", "{in}/hub_vocab0.json"), r"vocab_size = 0: expected an integer >= 1"),
    ("r3-hubert-folder", _release("{release_pth}", "--hubert-config", "{in}/hub_folder.json"), r"hub_folder\.json: is a folder; give its config\.json"),
    ("r3-hubert-missing", _release("{release_pth}", "--hubert-config", "{in}/none.json"), r"HuBERT config .*none\.json: no such file"),
    ("r3-synth-seed-negative", _synth("--seed", "-1"), r"--seed -1: the seed must be a whole number from 0 to 2\^63-1"),
    ("r3-synth-seed-huge", _synth("--seed", "99999999999999999999999"), r"--seed 99999999999999999999999: the seed must be"),
    ("r3-synth-sentences-backwards", _synth("--sentences", "5-2"), r"--sentences '5-2': the range 5-2 runs backwards \(write 2-5\)"),
    ("r3-infer-long-name", _infer(out="{out}/" + LONG + ".npz"), TOO_LONG),
    ("r3-export-long-npy", _export("--npy", "{out}/" + LONG + ".npy"), TOO_LONG),
    ("r3-export-long-video", _export("-o", "{out}/" + LONG + ".mp4"), TOO_LONG),
    ("r3-export-long-run-json", _export("--npy", "{out}/" + "a" * 248 + ".npy"),
     r"\.run\.json: the name is 257 bytes long.*\(the run\.json beside .*; give --run-json\)"),
    ("r3-eval-long-json", ["eval", "--checkpoint", "{ckpt}", "--data", "{corpus}", "--json", "{out}/" + LONG[:-1] + ".json"], TOO_LONG),
    ("r3-release-long-output", _release("{release_pth}", "--hubert-config", "{hub}", out="{out}/" + "a" * 244 + ".safetensors"), TOO_LONG),
    ("r3-train-long-out", ["train", "--stage", "1", "--data", "{corpus}", "--out", "{out}/" + "a" * 256, "--no-progress"], TOO_LONG),
    # 8: --generic cannot be scaled or weighted
    ("r3-generic-slot", _infer("{in}/good.wav", "--generic", "--slot", "3=1"),
     r"--generic decodes with the unstylised \(stage-1\) memory, which --slot cannot change: give --generic or --slot, not both"),
    ("r3-generic-scale", _infer("{in}/good.wav", "--generic", "--style-scale", "2"), r"which --style-scale cannot change"),
    ("r3-generic-both-export", _export("-o", "{out}/o.mp4", "--generic", "--slot", "1=2", "--style-scale", "1.5"),
     r"which --style-scale and --slot cannot change"),
    ("r3-generic-pane", _export("-o", "{out}/o.mp4", "--pane", "{in}/good.wav --generic --style-scale 3"),
     r"--pane '.*good\.wav --generic --style-scale 3': --generic decodes"),
    # 9: a NaN weight is refused at import, not by every later command
    ("r3-release-nan-weight", _release("{in}/nan_release.pth", "--hubert-config", "{hub}"),
     r"nan_release\.pth: NaN/inf weights in output_proj\.weight \(1 of \d+\)"),
    # 10: every output checked before anything is written (the npz would have come first)
    ("r3-export-arkit-no-basis", ["export", "{in}/good.wav", "--checkpoint", "{sphere}", "--npz", "{out}/o.npz",
                                  "--arkit", "{out}/a.csv"], r"a\.csv: the mesh has \d+ vertices and no ARKit basis"),
    ("r3-export-glb-arkit-no-basis", ["export", "{in}/good.wav", "--checkpoint", "{sphere}", "--npy", "{out}/a.npy",
                                      "--glb", "{out}/x.glb", "--glb-basis", "arkit"], r"x\.glb: the mesh \(\d+ vertices\) has no ARKit basis"),
    ("r3-export-frames-no-triangles", ["export", "{in}/good.wav", "--checkpoint", "{release_ckpt}", "--npz", "{out}/o.npz",
                                       "--obj-dir", "{out}/meshes"], r"OBJ meshes need\(s\) the mesh triangles"),
    # 11: run folders
    ("r3-train-resume-and-overwrite", ["train", "--stage", "1", "--data", "{corpus}", "--out", "{out}/run", "--resume",
                                       "--overwrite", "--no-progress"], r"give one of them"),
    ("r3-train-resume-nothing", ["train", "--stage", "1", "--data", "{corpus}", "--out", "{out}/run", "--resume",
                                 "--no-progress"], r"--resume: no training state at .*state\.pt: nothing to continue"),
]

ALL_FAULTS = (AUDIO_FAULTS + CHECKPOINT_FAULTS + TEMPLATE_FAULTS + OVERRIDE_FAULTS + OUTPUT_FAULTS
              + RELEASE_AND_NEW_EXPORT_FAULTS + CONFIG_FAULTS + ROUND3_FAULTS + LIPSYNC_FAULTS)


@pytest.mark.parametrize("argv,pattern", [pytest.param(a, p, id=i) for i, a, p in ALL_FAULTS])
def test_fault_gives_one_clear_line_and_loses_nothing(fx, tmp_path, argv, pattern):
    out = _out_folder(tmp_path)
    before = snapshot(out)
    rc, _, err = run_cli(_fill(argv, fx, out))
    assert_clean_error(rc, err, pattern, argparse_error="argument " in pattern)
    assert snapshot(out) == before            # nothing new, nothing partial, nothing changed
    assert not fx["marker"].exists()          # no pickle ran code


def test_case_count():
    """The suite covers every fault the issue names and more (the note quotes this count)."""
    ids = [i for i, _, _ in ALL_FAULTS]
    assert len(ids) == len(set(ids)) and len(ids) >= 250


# --------------------------------------------------------------------------------------------
# valid variants: they work, with correct output
# --------------------------------------------------------------------------------------------
VALID_AUDIO = [("ch16.wav", 5.5), ("ch6.wav", 1.0), ("pcm24.wav", 1.0), ("8khz.wav", 1.0),
               ("96khz.flac", 1.0), ("clip.ogg", 1.0), ("clip.mp3", None), ("float_hot.wav", 1.0),
               ("min_length.wav", MIN_SECONDS), ("good.wav", 0.6)]


@pytest.mark.parametrize("name,seconds", VALID_AUDIO, ids=[n for n, _ in VALID_AUDIO])
def test_valid_audio_variants_work(fx, tmp_path, name, seconds):
    out = tmp_path / "o.npz"
    rc, _, err = run_cli(_infer(str(fx["in"] / name), out=str(out), ckpt=str(fx["ckpt"])))
    assert rc == 0, err
    with np.load(out) as z:
        v = z["vertices"]
        assert v.ndim == 3 and v.shape[1:] == (4706, 3) and np.all(np.isfinite(v))
        if seconds is not None:     # channels read from the header: the whole clip, not 1 frame
            assert v.shape[0] == round(seconds * 30)
        else:                       # mp3 decoders add a little padding
            assert abs(v.shape[0] - 30) <= 2
        assert int(z["n_frames"]) == v.shape[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.npz"]   # no temporary left


SOUND_VARIANTS = [("ch16.wav", 16000, 2), ("ch6.wav", 48000, 6), ("pcm24.wav", 44100, 1),
                  ("8khz.wav", 8000, 1), ("96khz.flac", 96000, 1), ("clip.mp3", 44100, 1)]


@pytest.mark.parametrize("name,rate,channels", SOUND_VARIANTS, ids=[n for n, _, _ in SOUND_VARIANTS])
def test_valid_audio_variants_export_their_own_sound(fx, tmp_path, name, rate, channels):
    """The mp4 carries each recording's own rate and channels (AAC's limits: more than 8
    channels are mixed to stereo); the .wav beside a .glb keeps them all."""
    from memorytalker.media.ffmpeg import decode_audio

    src = fx["in"] / name
    rc, _, err = run_cli(["export", str(src), "--checkpoint", str(fx["ckpt"]), "-o", str(tmp_path / "o.mp4"),
                          "--width", "32", "--height", "32", "--glb", str(tmp_path / "o.glb")])
    assert rc == 0, err
    back, sr = decode_audio(tmp_path / "o.mp4", 10.0)
    assert (sr, back.shape[1]) == (rate, channels)
    info = sf.info(str(tmp_path / "o.wav"))
    assert (info.samplerate, info.channels) == (rate, sf.info(str(src)).channels)


def test_m4a_works_through_the_fallback(fx, tmp_path):
    from memorytalker.media.ffmpeg import ffmpeg_exe

    m4a = tmp_path / "clip.m4a"
    subprocess.run([ffmpeg_exe(), "-loglevel", "error", "-i", str(fx["in"] / "pcm24.wav"), "-c:a", "aac",
                    str(m4a)], check=True)
    rc, _, err = run_cli(_infer(str(m4a), out=str(tmp_path / "o.npz"), ckpt=str(fx["ckpt"])))
    assert rc == 0, err                  # decoded by the bundled ffmpeg (no system ffmpeg needed)
    with np.load(tmp_path / "o.npz") as z:
        assert abs(z["vertices"].shape[0] - 30) <= 2


def test_truncated_wav_is_read_with_a_warning(fx, tmp_path, caplog):
    rc, _, err = run_cli(_infer(str(fx["in"] / "truncated.wav"), out=str(tmp_path / "o.npz"),
                                ckpt=str(fx["ckpt"])))
    assert rc == 0, err
    assert any("header declares 0.60 s of audio but the file holds 0.30 s" in r.getMessage()
               for r in caplog.records)
    with np.load(tmp_path / "o.npz") as z:
        assert z["vertices"].shape[0] == 9


def test_success_never_touches_the_users_files(fx, tmp_path):
    """The old fixed temporary name (``OUT.tmp.npz``) belongs to the user: left alone."""
    out = _out_folder(tmp_path)
    before = snapshot(out)
    rc, _, err = run_cli(_infer(str(fx["in"] / "good.wav"), out=str(out / "o.npz"),
                                ckpt=str(fx["ckpt"])))
    assert rc == 0, err
    after = snapshot(out)
    assert after.pop("o.npz") != before.pop("o.npz")        # replaced by the result
    assert after == before                                   # o.tmp.npz and the rest untouched
    with np.load(out / "o.npz") as z:
        assert z["vertices"].shape == (18, 4706, 3)


def test_failed_training_leaves_no_empty_folders(fx, tmp_path):
    run = tmp_path / "deep" / "run"
    rc, _, err = run_cli(["train", "--stage", "1", "--data", str(fx["in"] / "nodata"), "--out", str(run),
                          "--no-progress"])
    assert_clean_error(rc, err, r"dataset folder not found")
    assert not (tmp_path / "deep").exists()


def test_export_writes_the_npy_named_by_o(fx, tmp_path):
    """``-o a.npy`` is written (the issue: it never was, with exit 0)."""
    rc, _, err = run_cli(["export", str(fx["in"] / "good.wav"), "--checkpoint", str(fx["ckpt"]),
                          "-o", str(tmp_path / "a.npy")])
    assert rc == 0, err
    assert np.load(tmp_path / "a.npy").shape == (18, 4706 * 3)
    assert json.loads((tmp_path / "a.run.json").read_text())["extra"]["outputs"] == [str(tmp_path / "a.npy")]


def test_run_json_records_a_custom_template(fx, tmp_path):
    """The sidecar names the template the export used (the issue: it omitted a custom one)."""
    tpl = fx["in"] / "tpl_good.npy"
    rc, _, err = run_cli(["export", str(fx["in"] / "good.wav"), "--checkpoint", str(fx["ckpt"]),
                          "--npz", str(tmp_path / "t.npz"), "--template", str(tpl)])
    assert rc == 0, err
    doc = json.loads((tmp_path / "t.run.json").read_text())
    assert doc["extra"]["template"] == str(tpl)


def test_an_output_naming_an_input_leaves_the_input_intact(fx, tmp_path):
    """``--npz CLIP.wav`` would have replaced the user's recording by an archive."""
    clip = tmp_path / "take1.wav"
    clip.write_bytes((fx["in"] / "good.wav").read_bytes())
    before = clip.read_bytes()
    rc, _, err = run_cli(["export", str(clip), "--checkpoint", str(fx["ckpt"]), "--npz", str(clip)])
    assert_clean_error(rc, err, r"take1\.wav: it is an audio clip of this command")
    assert clip.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["take1.wav"]


def test_eval_json_fault_is_found_before_the_evaluation(fx, tmp_path):
    """The output path is checked first: the (missing) dataset is never even opened."""
    rc, _, err = run_cli(["eval", "--checkpoint", str(fx["ckpt"]), "--data", str(tmp_path / "nodata"),
                          "--json", str(tmp_path / "nodir" / "r.json")])
    assert_clean_error(rc, err, r"nodir does not exist")
    assert "dataset" not in err


# --------------------------------------------------------------------------------------------
# signals: the real CLI in a subprocess, interrupted while it writes
# --------------------------------------------------------------------------------------------
def _start(argv, cwd):
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "memorytalker.cli", *argv], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _signal_when(proc, folder: Path, pattern: str, sig: int, timeout: float = 240.0) -> str:
    """Send ``sig`` as soon as a file matching ``pattern`` appears in ``folder`` (the writer's
    temporary): the signal lands in the middle of writing. Returns the stderr."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if list(folder.glob(pattern)):
            proc.send_signal(sig)
            break
        if proc.poll() is not None:
            _, err = proc.communicate()
            pytest.fail(f"the command ended (rc {proc.returncode}) before writing {pattern}: {err[-2000:]}")
        time.sleep(0.005)
    else:
        proc.kill()
        pytest.fail(f"no {pattern} after {timeout} s")
    _, err = proc.communicate(timeout=120)
    return err


@pytest.fixture(scope="module")
def long_wav(fx):
    path = fx["in"] / "long_speech.wav"
    sf.write(path, tone(90.0), SR)      # 90 s: a 150 MB npz takes seconds to write
    return path


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_signal_mid_infer_removes_the_partial_npz(fx, long_wav, tmp_path, sig):
    out = _out_folder(tmp_path)
    before = snapshot(out)
    proc = _start(["infer", str(long_wav), "-o", str(out / "o.npz"), "--checkpoint", str(fx["ckpt"])], tmp_path)
    err = _signal_when(proc, out, ".o.tmp-*.npz", sig)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err
    assert re.search(rf"memorytalker: interrupted by {signal.Signals(sig).name}; partial output was removed", err)
    assert snapshot(out) == before


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_signal_mid_export_removes_the_hidden_video(fx, tmp_path, sig):
    from memorytalker.media import render

    if not render.offscreen_available():
        pytest.skip("no off-screen OpenGL (EGL) on this machine: video export cannot run")
    out = _out_folder(tmp_path)
    sf.write(tmp_path / "clip.wav", tone(8.0), SR)
    before = snapshot(out)
    proc = _start(["export", str(tmp_path / "clip.wav"), "-o", str(out / "o.mp4"), "--checkpoint",
                   str(fx["ckpt"]), "--width", "320", "--height", "288"], tmp_path)
    err = _signal_when(proc, out, ".o.video-*.mp4", sig)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err and f"interrupted by {signal.Signals(sig).name}" in err
    assert snapshot(out) == before


# --------------------------------------------------------------------------------------------
# a full disk: a small tmpfs (needs root, as in CI)
# --------------------------------------------------------------------------------------------
@pytest.fixture
def small_disk(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("a full disk needs a small tmpfs: mounting one needs root (CI runs as root)")
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({proc.stderr.strip()}): no full-disk case")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_full_disk_during_infer(fx, small_disk):
    (small_disk / "o.npz").write_bytes(PRECIOUS)
    before = snapshot(small_disk)
    rc, _, err = run_cli(_infer(str(fx["in"] / "good.wav"), out=str(small_disk / "o.npz"),
                                ckpt=str(fx["ckpt"])))
    assert_clean_error(rc, err, r"disk full while writing .*o\.npz: free some space")
    assert snapshot(small_disk) == before


def test_full_disk_during_export(fx, small_disk):
    from memorytalker.media import render

    if not render.offscreen_available():
        pytest.skip("no off-screen OpenGL (EGL) on this machine: video export cannot run")
    (small_disk / "o.mp4").write_bytes(PRECIOUS)
    before = snapshot(small_disk)
    rc, _, err = run_cli(["export", str(fx["in"] / "good.wav"), "--checkpoint", str(fx["ckpt"]),
                          "-o", str(small_disk / "o.mp4")])
    assert_clean_error(rc, err, r"disk full while writing .*o\.mp4")
    assert snapshot(small_disk) == before


# --------------------------------------------------------------------------------------------
# round 3 (issue 21): special files as outputs, symbolic links, leftovers, dtypes, caches,
# interruptions, outputs as a set, run folders, frame folders, WAV headers
# --------------------------------------------------------------------------------------------
def _run(fx, argv, out: Path = Path("/nonexistent")):
    """:func:`run_cli` of ``argv`` with the suite's inputs filled in."""
    return run_cli(_fill(argv, fx, out))


SPECIAL_OUTPUTS = [
    ("infer", lambda d: _infer(out=d), ".npz"),
    ("export-npy", lambda d: _export("--npy", d), ".npy"),
    ("export-npz", lambda d: _export("--npz", d), ".npz"),
    ("export-run-json", lambda d: _export("--npy", "{out}/o.npy", "--run-json", d), ".json"),
    ("export-video", lambda d: _export("-o", d), ".mp4"),
    ("export-arkit", lambda d: _export("--arkit", d), ".csv"),
    ("export-glb", lambda d: _export("--glb", d), ".glb"),
    ("eval-json", lambda d: ["eval", "--checkpoint", "{ckpt}", "--data", "{corpus}", "--json", d], ".json"),
    ("eval-markdown", lambda d: ["eval", "--checkpoint", "{ckpt}", "--data", "{corpus}", "--markdown", d], ".md"),
    ("import-release", lambda d: _release("{release_pth}", "--hubert-config", "{hub}", out=d), ".safetensors"),
]


def _make_special(kind: str, path: Path):
    """A named pipe, a socket, a character device (/dev/full's numbers, made here: the real
    one is never risked) or a link to a pipe at ``path``; returns what must be closed."""
    import socket
    import stat as st

    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "socket":
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.bind(str(path))
        return sock
    elif kind == "device":
        try:
            os.mknod(path, st.S_IFCHR | 0o666, os.makedev(1, 7))
        except PermissionError:
            pytest.skip("making a device node needs root (CI runs as root)")
    else:                                   # a symbolic link to a named pipe
        os.mkfifo(path.with_name("pipe"))
        path.symlink_to(path.with_name("pipe"))
    return None


@pytest.mark.parametrize("kind", ["fifo", "socket", "device", "link-to-fifo"])
@pytest.mark.parametrize("command,suffix", [pytest.param(c, s, id=i) for i, c, s in SPECIAL_OUTPUTS])
def test_a_special_file_as_output_is_refused_and_kept(fx, tmp_path, kind, command, suffix):
    """``--npy /dev/full`` turned the device into a regular file (the writer renamed onto it);
    a FIFO or a link was replaced too. Now: one line naming the kind; the file stays what it
    was and nothing else appears beside it."""
    dest = tmp_path / f"special{suffix}"
    keep = _make_special(kind, dest)
    try:
        mode = os.lstat(dest).st_mode
        before = sorted(os.listdir(tmp_path))
        rc, _, err = run_cli(_fill(command(str(dest)), fx, tmp_path))
        name = {"fifo": r"a named pipe \(FIFO\)", "socket": "a socket", "device": "a device",
                "link-to-fifo": r"a named pipe \(FIFO\)"}[kind]
        assert_clean_error(rc, err, rf"cannot write .*special{re.escape(suffix)}: it is {name}, not a regular file")
        assert os.lstat(dest).st_mode == mode and sorted(os.listdir(tmp_path)) == before
    finally:
        if keep is not None:
            keep.close()


def test_outputs_through_symbolic_links_are_written_at_their_targets(fx, tmp_path):
    """A link is followed: the target is replaced atomically (its temporary beside it), the
    link stays a link; a dangling link's target is created."""
    real, links = tmp_path / "real", tmp_path / "links"
    real.mkdir()
    links.mkdir()
    (real / "target.npz").write_bytes(PRECIOUS)
    (links / "o.npz").symlink_to(real / "target.npz")
    (links / "v.npy").symlink_to(Path("..") / "real" / "new.npy")          # relative, dangling
    rc, _, err = _run(fx, _infer(str(fx["in"] / "good.wav"), out=str(links / "o.npz"), ckpt=str(fx["ckpt"])))
    assert rc == 0, err
    rc, _, err = _run(fx, _export("--npy", str(links / "v.npy"), "--run-json", str(links / "v.json")))
    assert rc == 0, err
    assert (links / "o.npz").is_symlink() and (links / "v.npy").is_symlink()
    with np.load(real / "target.npz") as z:
        assert z["vertices"].shape == (18, 4706, 3)
    assert np.load(real / "new.npy").shape == (18, 4706 * 3)
    assert sorted(os.listdir(real)) == ["new.npy", "target.npz"]            # no temporary left
    assert sorted(os.listdir(links)) == ["o.npz", "v.json", "v.npy"]


def test_leftovers_of_killed_runs_are_removed_and_live_ones_kept(fx, tmp_path, caplog):
    """SIGKILL leaves ``.NAME.video-PID-*.mp4`` / ``.NAME.tmp-PID-*`` / ``.NAME.frames-PID-*``
    behind; the next export of that destination removes those of dead processes (with a log
    line) and keeps those of a live one (another export writing now)."""
    from memorytalker.media import render

    dead, alive = 2147480000, 1               # no process has the first; init is alive
    out = tmp_path / "out"
    out.mkdir()
    stale = [out / f".o.tmp-{dead}-0123abcd.npz", out / f".o.tmp-{dead}-4567abcd.npy"]
    live = [out / f".o.tmp-{alive}-89abcdef.npz"]
    video = render.offscreen_available()
    if video:
        stale.append(out / f".o.video-{dead}-0123abcd.mp4")
        stale.append(out / f".frames.frames-{dead}-0123abcd")
    for p in stale + live:
        p.mkdir() if p.suffix == "" else p.write_bytes(b"left behind")
    extra = ["-o", str(out / "o.mp4"), "--png-dir", str(out / "frames"), "--width", "64", "--height", "64"] if video else []
    rc, _, err = _run(fx, _export("--npz", str(out / "o.npz"), "--npy", str(out / "o.npy"), *extra))
    assert rc == 0, err
    assert not any(p.exists() for p in stale) and all(p.exists() for p in live)
    said = [r.getMessage() for r in caplog.records]
    assert all(any(f"removed {p}, left by an earlier run that was killed (process {dead})" in m for m in said)
               for p in stale)


@pytest.mark.parametrize("dtype", ["float16", "bfloat16", "float64"])
def test_checkpoint_dtypes_load_as_float32(fx, tmp_path, caplog, dtype):
    """float16/bfloat16/float64 weights: converted to float32 with a log line (they crashed at
    the first matmul); the animation is the float32 checkpoint's within the rounding."""
    import logging

    caplog.set_level(logging.INFO, logger="memorytalker.model.checkpoint")
    rc, _, err = _run(fx, _infer(ckpt=str(fx["in"] / f"{dtype}.safetensors"), out=str(tmp_path / "a.npz")))
    assert rc == 0, err
    assert any(f"{dtype} weight tensors converted to float32" in r.getMessage() for r in caplog.records)
    rc, _, err = _run(fx, _infer(out=str(tmp_path / "b.npz"), ckpt=str(fx["ckpt"])))
    assert rc == 0, err
    with np.load(tmp_path / "a.npz") as a, np.load(tmp_path / "b.npz") as b:
        tol = {"float16": 2e-4, "bfloat16": 2e-3, "float64": 1e-6}[dtype]      # metres
        np.testing.assert_allclose(a["vertices"], b["vertices"], atol=tol)


@pytest.mark.slow
def test_eval_writes_no_cache_into_the_dataset(fx, tmp_path, monkeypatch):
    """The feature cache goes to the user cache folder (here a fresh one), never into the
    dataset: a read-only dataset evaluates, its folder unchanged."""
    corpus = tmp_path / "corpus"
    shutil.copytree(fx["corpus"], corpus)
    monkeypatch.setenv("MEMORYTALKER_CACHE", str(tmp_path / "cache"))
    before = snapshot(corpus)
    ro = tmp_path / "ro"
    ro.mkdir()
    mounted = os.geteuid() == 0 and shutil.which("mount") is not None and subprocess.run(
        ["mount", "--bind", "-o", "ro", str(corpus), str(ro)], capture_output=True).returncode == 0
    if mounted:   # a remount makes the bind read-only on older kernels
        subprocess.run(["mount", "-o", "remount,bind,ro", str(ro)], capture_output=True)
    data = ro if mounted else corpus
    try:
        rc, _, err = run_cli(["eval", "--checkpoint", str(fx["release_ckpt"]), "--data", str(data),
                              "--lip-indices", str(data / "lips.npy"), "--no-progress"])
        assert_clean_error(rc, err, r"animates 100 vertices")       # refused before the features
        ck = fx["in"] / "v24.safetensors"
        if not ck.exists():
            import pickle as pk

            from memorytalker.testing import tiny_checkpoint

            with open(corpus / "templates.pkl", "rb") as fh:
                tpl = next(iter(pk.load(fh, encoding="latin1").values()))
            shutil.copy(tiny_checkpoint(tmp_path / "m", np.asarray(tpl, np.float32), name="v24"), ck)
        rc, out, err = run_cli(["eval", "--checkpoint", str(ck), "--data", str(data), "--lip-indices",
                                str(data / "lips.npy"), "--json", str(tmp_path / "e.json"), "--no-progress"])
        assert rc == 0, err
        assert json.loads((tmp_path / "e.json").read_text())["rows"]["v24"]["n_sequences"] == 2
        assert list((tmp_path / "cache" / "features").glob("*/features-test-*.safetensors"))
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(ro)], capture_output=True)
    assert snapshot(corpus) == before


@pytest.fixture(scope="module")
def tiny_synth(tmp_path_factory):
    """A synthetic corpus of 4 utterances (1 test utterance: the amplitude r is undefined)."""
    if shutil.which("espeak-ng") is None:
        pytest.skip("the synthetic corpus needs espeak-ng")
    out = tmp_path_factory.mktemp("synth") / "corpus"
    rc, _, err = run_cli(["data", "synth", "--out", str(out), "--preset", "smoke", "--sentences", "1,61",
                          "--no-progress"])
    assert rc == 0, err
    return out


@pytest.mark.slow
def test_eval_json_writes_null_for_nan_and_says_why(fx, tiny_synth, tmp_path, caplog):
    """A split with one test utterance has no Pearson r: ``NaN`` made the file invalid JSON."""
    rc, _, err = run_cli(["eval", "--checkpoint", str(fx["ckpt"]), "--data", str(tiny_synth), "--json",
                          str(tmp_path / "e.json"), "--no-progress"])
    assert rc == 0, err

    def no_nan(text):
        raise AssertionError(f"{text} in the JSON")

    doc = json.loads((tmp_path / "e.json").read_text(), parse_constant=no_nan)   # strict JSON
    row = doc["rows"]["tiny"]
    assert row["mouth_amplitude_r"] is None
    assert "needs 3 or more utterances" in doc["nulls"]["rows/tiny/mouth_amplitude_r"]
    assert any("rows/tiny/mouth_amplitude_r is not a number on this split, written as null" in r.getMessage()
               for r in caplog.records)
    assert np.isfinite(row["lve"]) and row["n_sequences"] == 1


def _mapped(pid: int, name: str) -> bool:
    try:
        return name in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc to see the imports")
@pytest.mark.parametrize("library", ["_multiarray_umath", "libtorch_cpu"], ids=["numpy-imported", "torch-imported"])
def test_ctrl_c_during_the_imports_is_a_clean_interruption(fx, tmp_path, library):
    """Ctrl-C in the first second (while the command imports numpy, then torch) printed a
    KeyboardInterrupt traceback: the interruption is handled from the start."""
    proc = _start(["infer", str(fx["in"] / "good.wav"), "-o", str(tmp_path / "o.npz"), "--checkpoint",
                   str(fx["ckpt"])], tmp_path)
    t0 = time.monotonic()
    while not _mapped(proc.pid, library) and proc.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.002)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert re.search(r"memorytalker: interrupted by SIGINT; (before it started; nothing was written|partial "
                     "output was removed)", err), err
    assert sorted(os.listdir(tmp_path)) == []


def test_a_late_failure_writes_none_of_the_outputs(fx, tmp_path, monkeypatch):
    """Every output of one export is put in place together: a failure at the last writer
    (here the glTF) leaves the npz, npy and CSV, already finished in their temporaries, unwritten."""
    from memorytalker.errors import ExportError
    from memorytalker.media import gltf

    out = _out_folder(tmp_path)
    before = snapshot(out)

    def fail(*a, **k):
        raise ExportError("the glTF writer failed (a test)")

    monkeypatch.setattr(gltf, "export_glb", fail)
    rc, _, err = _run(fx, _export("--npz", str(out / "o.npz"), "--npy", str(out / "a.npy"),
                                 "--arkit", str(out / "c.csv"), "--glb", str(out / "x.glb")))
    assert_clean_error(rc, err, r"the glTF writer failed")
    assert snapshot(out) == before


def _train_args(fx, run: Path, *extra):
    return ["train", "--stage", "1", "--data", str(fx["corpus"]), "--out", str(run), "--no-progress",
            "--set", "model.head=\"motion\"", "--set", f"data.lip_indices=\"{fx['corpus']}/lips.npy\"",
            "--set", "model.channels=16", "--set", "model.heads=2", "--set", "model.ffn=32",
            "--set", "model.n_slots=8", "--set", "model.dropout=0.1",
            "--set", f"model.backbone={{\"name\": \"hubert\", \"path\": \"{fx['ckpt'].parent / 'hubert'}\"}}",
            "--set", "stage1.batch_size=2", "--set", "stage1.num_threads=1", *extra]


@pytest.mark.slow
def test_sigterm_during_training_keeps_a_resumable_run(fx, tmp_path):
    """SIGTERM after the first epoch: best.safetensors stays with state.pt (weights,
    optimizer, random states) and the message says how to continue; a rerun without
    --resume is refused; --resume ends where an uninterrupted run ends (within rounding);
    --overwrite starts again."""
    from safetensors.torch import load_file

    whole, cut = tmp_path / "whole", tmp_path / "cut"
    rc, _, err = run_cli(_train_args(fx, whole, "--epochs", "3"))
    assert rc == 0, err
    proc = _start(_train_args(fx, cut, "--epochs", "3"), tmp_path)
    err = _signal_when(proc, cut / "stage1", "state.pt", signal.SIGTERM)
    assert proc.returncode == 143, err
    assert "Traceback" not in err and re.search(r"stage1 keeps the finished epochs \(best\.safetensors, .*state\.pt.*\): "
                                                r"continue with --resume", err), err
    assert not list((cut / "stage1").glob(".*"))                  # no temporary left
    rc, _, err = run_cli(_train_args(fx, cut, "--epochs", "3"))
    assert_clean_error(rc, err, r"stage1 holds an earlier run \(best\.safetensors.*\): continue it with --resume, "
                                r"start it again with --overwrite")
    rc, _, err = run_cli(_train_args(fx, cut, "--epochs", "3", "--resume"))
    assert rc == 0, err
    epochs = [json.loads(x)["epoch"] for x in (cut / "stage1" / "log.jsonl").read_text().splitlines()]
    assert epochs == [0, 1, 2]
    a, b = load_file(str(whole / "stage1" / "last.safetensors")), load_file(str(cut / "stage1" / "last.safetensors"))
    assert a.keys() == b.keys()
    for k in a:
        # exactly resumed: float round-off only (~2e-5; without the random states: ~2e-3)
        np.testing.assert_allclose(a[k].float().numpy(), b[k].float().numpy(), atol=2e-4, err_msg=k)
    rc, _, err = run_cli(_train_args(fx, cut, "--epochs", "1", "--overwrite"))
    assert rc == 0, err
    assert [json.loads(x)["epoch"] for x in (cut / "stage1" / "log.jsonl").read_text().splitlines()] == [0]


def test_a_shorter_png_export_leaves_only_its_frames(fx, tmp_path):
    """Re-exporting a shorter clip into a folder of PNG frames: exactly the new frames (the
    older, longer export's and one of more digits are gone; other files stay)."""
    from memorytalker.media import render

    if not render.offscreen_available():
        pytest.skip("no off-screen OpenGL (EGL) on this machine: PNG export cannot run")
    frames = tmp_path / "frames"
    short = tmp_path / "short.wav"
    sf.write(short, tone(0.3), SR)
    base = ["--width", "64", "--height", "64", "--run-json", str(tmp_path / "r.json")]
    rc, _, err = _run(fx, _export("--png-dir", str(frames), *base))
    assert rc == 0, err
    assert len(list(frames.glob("frame_*.png"))) == 18
    (frames / "frame_0000031.png").write_bytes(b"an even older export's frame")
    (frames / "notes.txt").write_text("the user's own file")
    rc, _, err = _run(fx, _export("--png-dir", str(frames), *base, audio=str(short)))
    assert rc == 0, err
    assert sorted(p.name for p in frames.iterdir()) == [f"frame_{i:05d}.png" for i in range(9)] + ["notes.txt"]


def test_a_wav_header_claiming_less_than_the_file_warns(fx, tmp_path, caplog):
    """A header that declares half the data: read as declared, with a warning (it read half
    the audio silently); a WAV with a chunk after its data reads without one."""
    import struct

    raw = bytearray((fx["in"] / "good.wav").read_bytes())
    i = raw.index(b"data")
    size = struct.unpack("<I", raw[i + 4:i + 8])[0]
    raw[i + 4:i + 8] = struct.pack("<I", size // 2)
    (tmp_path / "half.wav").write_bytes(raw)
    rc, _, err = _run(fx, _infer(str(tmp_path / "half.wav"), out=str(tmp_path / "o.npz"), ckpt=str(fx["ckpt"])))
    assert rc == 0, err
    assert any("header declares 0.30 s of audio but the file is long enough for 0.60 s" in r.getMessage()
               for r in caplog.records)
    with np.load(tmp_path / "o.npz") as z:
        assert z["vertices"].shape[0] == 9
    caplog.clear()
    tail = b"LIST" + struct.pack("<I", 10) + b"INFOabcdef"
    (tmp_path / "meta.wav").write_bytes((fx["in"] / "good.wav").read_bytes() + tail)
    rc, _, err = _run(fx, _infer(str(tmp_path / "meta.wav"), out=str(tmp_path / "m.npz"), ckpt=str(fx["ckpt"])))
    assert rc == 0, err
    assert not any("header declares" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("argv", [["infer", "A", "-o", "O.npz", "--closure", "sometimes"],
                                  ["export", "A", "-o", "O.mp4", "--closure", "on"],
                                  ["lipsync", "A", "--closure", "yes"]], ids=["infer", "export", "lipsync"])
def test_closure_takes_only_auto_or_off(fx, tmp_path, argv):
    """argparse's choice check: exit 2, one error line naming the value and the choices, no
    traceback, nothing written."""
    argv = [{"A": str(fx["in"] / "good.wav"), "O.npz": str(tmp_path / "o.npz"), "O.mp4": str(tmp_path / "o.mp4")}.get(a, a)
            for a in argv]
    proc = subprocess.run([sys.executable, "-m", "memorytalker.cli", *argv], capture_output=True,
                          text=True, timeout=120)
    errors = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert len(errors) == 1 and "--closure: invalid choice" in errors[0] and "'auto', 'off'" in errors[0]
    assert list(tmp_path.iterdir()) == []

