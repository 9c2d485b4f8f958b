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
    # --- phone alignments (lipsync)
    (d / "al_broken.phones.json").write_text('[["in", "IH", 0.0,')
    (d / "al_unknown.phones.json").write_text(json.dumps([["x", "QQ", 0.0, 0.2]]))
    (d / "al_times.phones.json").write_text(json.dumps([["x", "M", 0.3, 0.1]]))
    (d / "al_silence.phones.json").write_text(json.dumps([["sil", 0.0, 0.5]]))
    (d / "al_other_clip.phones.json").write_text(json.dumps([["x", "M", 0.0, 0.1], ["x", "AA", 40.0, 41.0]]))
    (d / "al_rows.phones.json").write_text(json.dumps({"phones": "M 0 1"}))
    return f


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

ALL_FAULTS = (AUDIO_FAULTS + CHECKPOINT_FAULTS + TEMPLATE_FAULTS + OVERRIDE_FAULTS + OUTPUT_FAULTS
              + RELEASE_AND_NEW_EXPORT_FAULTS + CONFIG_FAULTS + LIPSYNC_FAULTS)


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
    assert len(ids) == len(set(ids)) and len(ids) >= 185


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


def test_m4a_works_through_the_fallback(fx, tmp_path):
    from memorytalker.media.export import ffmpeg_exe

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
