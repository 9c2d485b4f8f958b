"""Engine + checkpoint: the trace comes from the very pass that made the vertices."""

import numpy as np
import pytest
import soundfile as sf
import torch

from memorytalker.errors import CheckpointError, TemplateError
from memorytalker.model.checkpoint import load_checkpoint, save_checkpoint
from memorytalker.model.inference import Engine, Overrides
from memorytalker.testing import tiny_checkpoint
from tests.helpers import tone


@pytest.fixture(scope="module")
def engine(tiny_ckpt):
    return Engine.from_checkpoint(tiny_ckpt)


@pytest.fixture(scope="module")
def speech():
    return tone(1.0, 180.0, noise=0.01, seed=0)


def test_result_fields_and_trace_consistency(engine, speech):
    r = engine.infer(speech)
    n, c, v = engine.config.n_slots, engine.config.channels, engine.config.n_vertices
    assert r.n_frames == 30 and r.fps == 30.0
    assert r.vertices.shape == (30, v, 3) and r.key_address.shape == (30, n)
    assert r.retrieved.shape == (30, c) and r.stylised_memory.shape == (n, c)
    assert not r.vertices.flags.writeable
    np.testing.assert_allclose(r.key_address.sum(1), 1, atol=1e-5)
    # the trace is the pass's own: retrieved = K @ diag(w) M, w = sigmoid(f_s) * scale
    np.testing.assert_allclose(r.stylised_memory, r.style_weights[:, None] * r.generic_memory, atol=1e-6)
    np.testing.assert_allclose(r.retrieved, r.key_address @ r.stylised_memory, atol=1e-5)
    sig = 1 / (1 + np.exp(-r.style_features))
    np.testing.assert_allclose(r.style_weights, sig * r.predicted_style_scale, rtol=1e-5)
    assert r.value_address is None


def test_overrides_rerun_only_decode(engine, speech, monkeypatch):
    clip = engine.encode(speech)
    base = engine.decode(clip)
    calls = []
    monkeypatch.setattr(engine.backbone, "hidden_states", lambda *a: calls.append(1))
    scaled = engine.decode(clip, Overrides(style_scale=base.predicted_style_scale * 4 + 1))
    assert calls == []  # no backbone pass for an override
    assert scaled.style_scale != base.style_scale
    assert not np.allclose(scaled.vertices, base.vertices)
    generic = engine.decode(clip, Overrides(generic=True))
    assert np.all(generic.style_weights == 1) and generic.style_scale == 1.0
    np.testing.assert_allclose(generic.retrieved, generic.generic_retrieved, atol=1e-6)
    slot = engine.decode(clip, Overrides().with_slot(2, 5.0))
    assert slot.style_weights[2] == 5.0
    np.testing.assert_allclose(np.delete(slot.style_weights, 2), np.delete(base.style_weights, 2), rtol=1e-6)
    with pytest.raises(ValueError, match="out of range"):
        engine.decode(clip, Overrides(slot_weights=((99, 1.0),)))


def test_value_address_with_ground_truth(engine, speech):
    gt = np.repeat(engine.template[None], 30, axis=0) + 0.001
    r = engine.infer(speech, gt_vertices=gt)
    assert r.value_address.shape == (30, engine.config.n_slots)
    np.testing.assert_allclose(r.value_address.sum(1), 1, atol=1e-5)


def test_long_clip_runs(engine):
    wav = (0.1 * np.sin(np.arange(16000 * 45) * 0.05)).astype(np.float32)  # 45 s > release's 21 s
    r = engine.infer(wav)
    assert r.n_frames == 1350 and np.all(np.isfinite(r.vertices))


def test_template_checks(engine):
    with pytest.raises(TemplateError, match=r"shape \(10, 3\)"):
        engine.check_template(np.zeros((10, 3)))
    bad = engine.template.copy()
    bad[0, 0] = np.nan
    with pytest.raises(TemplateError, match="NaN"):
        engine.check_template(bad)


def test_checkpoint_mismatches_are_named(tiny_ckpt, tmp_path):
    from memorytalker.model.checkpoint import build_model

    c = load_checkpoint(tiny_ckpt)
    model = build_model(c)
    # wrong vertex count between config and template
    with pytest.raises(CheckpointError, match="template has shape"):
        p = tmp_path / "t.safetensors"
        save_checkpoint(p, model, np.zeros((7, 3), np.float32))
        load_checkpoint(p)
    # weights that do not fit the config
    c.state_dict["memory.memory"] = torch.zeros(3, 3)
    with pytest.raises(CheckpointError, match="memory.memory: checkpoint \\(3, 3\\)"):
        build_model(c)
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00" * 64)
    with pytest.raises(CheckpointError, match="not a safetensors checkpoint"):
        load_checkpoint(junk)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.safetensors")


def test_checkpoint_version_and_foreign_file(tmp_path):
    from safetensors.torch import save_file

    p = tmp_path / "foreign.safetensors"
    save_file({"x": torch.zeros(1)}, str(p), metadata={"format": "something-else"})
    with pytest.raises(CheckpointError, match="not a MemoryTalker checkpoint"):
        load_checkpoint(p)
    save_file({"x": torch.zeros(1)}, str(p), metadata={"format": "memorytalker-checkpoint",
                                                         "format_version": "99"})
    with pytest.raises(CheckpointError, match="version 99 is not supported"):
        load_checkpoint(p)


def test_backbone_mismatch_is_named(tiny_ckpt, tmp_path):
    from memorytalker.backbones import load_backbone
    from memorytalker.config import BackboneConfig
    from memorytalker.testing import tiny_hubert_dir

    other = load_backbone(BackboneConfig(name="hubert", path=str(tiny_hubert_dir(tmp_path / "h", hidden=64))))
    engine = Engine.from_checkpoint(tiny_ckpt, backbone=other)
    with pytest.raises(CheckpointError, match="expects 32-d features from backbone .*gives 64-d"):
        engine.encode(np.zeros(1600, np.float32))


def test_cli_infer_writes_every_trace_field(tiny_ckpt, tmp_path, speech):
    from memorytalker.cli import main

    wav = tmp_path / "a.wav"
    sf.write(wav, speech, 16000)
    out = tmp_path / "out.npz"
    assert main(["infer", str(wav), "--checkpoint", str(tiny_ckpt), "--style-scale", "2.5", "-o", str(out)]) == 0
    z = np.load(out)
    for key in ("vertices", "template", "fps", "content_logits", "key_address", "style_features",
                "style_weights", "style_scale", "stylised_memory", "retrieved"):
        assert key in z.files, key
    assert float(z["style_scale"]) == 2.5 and z["vertices"].shape[0] == 30
    # bad input: a clear message and exit code 2, no traceback
    bad = tmp_path / "bad.wav"
    bad.write_text("nope")
    assert main(["infer", str(bad), "--checkpoint", str(tiny_ckpt), "-o", str(tmp_path / "x.npz")]) == 2


def test_style_weight_rule_is_the_engines(engine, speech):
    """One rule: Engine.style_weights gives what decode uses, generic = ones at scale 1."""
    clip = engine.encode(speech)
    w, scale = engine.style_weights(clip, Overrides(style_scale=2.0, slot_weights=((1, 0.25),)))
    r = engine.decode(clip, Overrides(style_scale=2.0, slot_weights=((1, 0.25),)))
    np.testing.assert_allclose(r.style_weights, w.numpy(), rtol=1e-6)
    assert scale == r.style_scale == 2.0 and float(w[1]) == 0.25
    w_pred, s_pred = engine.style_weights(clip)
    np.testing.assert_allclose(w_pred.numpy(), r.predicted_style_weights, rtol=1e-6)
    assert s_pred == pytest.approx(r.predicted_style_scale)
    w_gen, s_gen = engine.style_weights(clip, Overrides(generic=True))
    assert s_gen == 1.0 and np.all(w_gen.numpy() == 1.0)
    np.testing.assert_array_equal(engine.decode(clip, Overrides(generic=True)).style_weights, w_gen.numpy())
    from memorytalker.errors import SlotError

    with pytest.raises(SlotError, match="out of range"):
        engine.style_weights(clip, Overrides(slot_weights=((engine.config.n_slots, 1.0),)))


def _cli_npz(tmp_path, name, *extra):
    from memorytalker.cli import main

    out = tmp_path / f"{name}.npz"
    return main(list(extra) + ["-o", str(out)]), out


@pytest.mark.parametrize("command", ["infer", "export"])
def test_decode_arguments_mean_the_same_for_infer_and_export(tiny_ckpt, engine, tmp_path, speech, command):
    """--template and --slot are applied by every command that decodes; one npz layout."""
    wav = tmp_path / "a.wav"
    sf.write(wav, speech, 16000)
    tpl = tmp_path / "shifted.npy"
    np.save(tpl, engine.template + np.float32(0.02))
    rc, out = _cli_npz(tmp_path, command, command, str(wav), "--checkpoint", str(tiny_ckpt),
                       "--template", str(tpl), "--slot", "2=0.5", "--slot", "0=1.5")
    assert rc == 0
    from memorytalker.media.audio import load_audio

    ref = engine.infer(load_audio(wav), Overrides(slot_weights=((0, 1.5), (2, 0.5))),
                       template=engine.template + np.float32(0.02))
    with np.load(out, allow_pickle=False) as z:
        assert list(z["slot_labels"]) == engine.slot_labels
        assert float(z["style_weights"][2]) == 0.5 and float(z["style_weights"][0]) == 1.5
        np.testing.assert_allclose(z["style_weights"], ref.style_weights, rtol=1e-6)
        if command == "infer":   # infer also holds the animation
            np.testing.assert_allclose(z["template"], engine.template + 0.02, atol=1e-7)
            np.testing.assert_allclose(z["vertices"], ref.vertices, atol=1e-6)
    np.testing.assert_array_equal(engine.template, engine.checkpoint.template)  # never mutated


@pytest.mark.parametrize("command", ["infer", "export"])
@pytest.mark.parametrize("bad", [["--slot", "x=1"], ["--slot", "3"], ["--slot", "1=nan"],
                                 ["--slot", "999=1"], ["--style-scale", "inf"],
                                 ["--template", "missing.npy"]])
def test_bad_decode_arguments_exit_2_and_write_nothing(tiny_ckpt, tmp_path, speech, command, bad, capsys):
    wav = tmp_path / "a.wav"
    sf.write(wav, speech, 16000)
    if bad[0] == "--template":
        bad = ["--template", str(tmp_path / bad[1])]
    rc, out = _cli_npz(tmp_path, command, command, str(wav), "--checkpoint", str(tiny_ckpt), *bad)
    err = capsys.readouterr().err
    assert rc == 2 and not out.exists() and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("memorytalker: error:")   # one line (after
    assert list(tmp_path.iterdir()) == [wav]                                   # transformers' bar)


def test_implausible_motion_is_named(engine, speech):
    from dataclasses import replace

    from memorytalker.model.inference import PLAUSIBLE_MOTION_MM, implausible_motion, max_displacement_mm

    r = engine.infer(speech)
    top = max_displacement_mm(r.vertices, r.template)
    expected = float(np.linalg.norm(r.vertices - r.template[None], axis=-1).max()) * 1000
    assert top == pytest.approx(expected, rel=1e-5)
    # the random tiny model moves its whole head: the skull rule names it
    assert top <= PLAUSIBLE_MOTION_MM and "forehead" in implausible_motion(r)
    far = np.repeat(r.template[None], 5, axis=0)
    far[3, 10, 1] += 0.121                                  # one vertex 121 mm off
    msg = implausible_motion(replace(r, vertices=far))
    assert implausible_motion(replace(r, vertices=far[:3])) is None   # still: plausible
    assert msg is not None and "121 mm" in msg and "50 mm" in msg
    from memorytalker.media.face import face_regions

    regions = face_regions(r.template)
    forehead = int(np.flatnonzero(regions.labels == regions.names.index("forehead"))[0])
    chin = int(np.flatnonzero(regions.labels == regions.names.index("chin"))[0])
    head = np.repeat(r.template[None], 4, axis=0)
    head[2, chin, 1] -= 0.030                               # a wide-open jaw: fine
    assert implausible_motion(replace(r, vertices=head)) is None
    head[1, forehead, 2] += 0.020                           # the forehead 20 mm off: not
    msg = implausible_motion(replace(r, vertices=head))
    assert msg is not None and "forehead" in msg and "20 mm" in msg and "10 mm" in msg
    far[4, 0, 0] = np.nan
    assert "non-finite" in implausible_motion(replace(r, vertices=far))
    # long clips: only the first frames are looked at
    assert max_displacement_mm(far, r.template, max_frames=3) == 0.0
    assert max_displacement_mm(far[:0], r.template) == 0.0


def test_checkpoint_facts_for_people(engine, tiny_ckpt):
    facts = dict(engine.describe())
    assert facts["file"] == str(tiny_ckpt) and facts["sha256"] == engine.checkpoint_sha256
    assert facts["variant"].startswith(engine.config.variant)
    assert facts["memory"] == f"{engine.config.n_slots} slots x {engine.config.channels} channels"
    assert facts["validation LVE"] == "not recorded"        # the tiny model was never trained
    from memorytalker.model.checkpoint import checkpoint_facts

    ck = engine.checkpoint
    trained = type(ck)(ck.config, {}, ck.template, ck.triangles,
                       {"stage": 2, "epoch": 3, "train_config": {"epochs": 10}, "data": "data/synth",
                        "val": {"val_lve": 1.466e-05, "val_mse": 2.66e-07}, "train_seconds": 280.0},
                       ck.path, ck.sha256)
    f = dict(checkpoint_facts(trained))
    assert f["stage"].startswith("2 (animating") and f["epochs"] == "saved after epoch 4 of 10"
    assert f["validation LVE"].startswith("1.466e-05 m^2") and f["training data"] == "data/synth"
    assert f["training time"].startswith("4.7 min")


def test_a_slot_given_twice_is_refused_by_every_command(capsys):
    """``--slot 3=1 --slot 3=2`` used to decode with 3=2 without a word: the one parser of
    slot overrides (infer, export, the studio) refuses it, naming the slot and both items."""
    from memorytalker.errors import MemoryTalkerError
    from memorytalker.model.decode_options import parse_slot_weights
    from memorytalker_studio.main import main as studio_main

    assert parse_slot_weights(["7=2", "3=0.5"]) == ((3, 0.5), (7, 2.0))
    for items, again in ((["3=1", "3=2"], "'3=2'"), (["3=1", "4=1", " 3=1"], "' 3=1'")):
        with pytest.raises(MemoryTalkerError, match=f"--slot {again}: slot .*3 is already given "
                                                    r"\(--slot 3=1\); give each slot once"):
            parse_slot_weights(items)
    assert studio_main(["--slot", "3=1", "--slot", "3=2", "--screenshot", "x.png"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("memorytalker-studio: error: --slot '3=2': slot 3 is already given (--slot 3=1); "
                   "give each slot once")


def test_memory_skip_checkpoint_decodes_like_the_model(tmp_path, speech):
    """The engine's windowed offsets go through the same head input as MemoryTalker.decode."""
    ck = tiny_checkpoint(tmp_path, model_options={"memory_skip": True, "scale_gain": "log"})
    engine = Engine.from_checkpoint(ck)
    assert engine.config.memory_skip and engine.config.scale_gain == "log"
    clip = engine.encode(speech)
    r = engine.decode(clip)
    with torch.inference_mode():
        w = engine.model.style_weights(clip.style)
        want = engine.model.decode(clip.content, w).offsets[0].numpy() + r.template[None]
    np.testing.assert_allclose(np.asarray(r.vertices), want, atol=1e-6)
    with torch.inference_mode():
        assert r.predicted_style_scale == pytest.approx(float(engine.model.scale_of(clip.style.features)[0]))


def test_a_checkpoint_written_before_the_decoder_options_decodes_as_before(tmp_path, tiny_ckpt, engine, speech):
    """Checkpoints from before model.memory_skip / model.scale_gain have neither key in their
    config: they load as the plain head and the linear scale, vertex for vertex."""
    import json as _json

    from safetensors import safe_open
    from safetensors.torch import save_file

    with safe_open(str(tiny_ckpt), "pt") as fh:
        meta = dict(fh.metadata())
        tensors = {k: fh.get_tensor(k) for k in fh.keys()}
    cfg = _json.loads(meta["model_config"])
    assert cfg.pop("memory_skip") is False and cfg.pop("scale_gain") == "linear"
    meta["model_config"] = _json.dumps(cfg)
    old = tmp_path / "old.safetensors"
    save_file(tensors, str(old), metadata=meta)
    before = Engine.from_checkpoint(old)
    assert before.model.memory_skip is None and before.config.scale_gain == "linear"
    np.testing.assert_array_equal(np.asarray(before.infer(speech).vertices), np.asarray(engine.infer(speech).vertices))
