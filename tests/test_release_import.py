"""Release checkpoints: import, numerical equivalence with the release's own tensors, errors.

The reference tensors in ``tests/data/release_tiny`` were computed by the authors' release
code (see its README). Every case is imported with ``import_release``, opened with the ordinary
Engine and run; every array the release stored must agree within
``1e-6 + 1e-5 * max|ref|`` (float32).
"""

from __future__ import annotations

import hashlib
import json
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest
import torch

from memorytalker.errors import CheckpointError, TemplateError
from memorytalker.model.release_import import import_release, infer_hubert_config, read_release_state_dict
from memorytalker.model.release_reference import check_case

pytestmark = pytest.mark.numerics   # against tensors the release code computed and stored

DATA = Path(__file__).parent / "data" / "release_tiny"
HUBERT_CONFIG = DATA / "hubert_config.json"


def _release_tree(tmp: Path) -> Path:
    """tests/data/release_tiny with biwi/state_dict.pth rebuilt: the VOCASET file's tensors
    with the release's own BIWI ``PPE.pe`` table (``biwi/PPE.pe.npy``), checked tensor by
    tensor against the original file's sha256 (stored bytes on both sides, so exact)."""
    root = tmp / "release_tiny"
    root.mkdir()
    for item in DATA.iterdir():
        (root / item.name).symlink_to(item)
    (root / "biwi").unlink()
    (root / "biwi").mkdir()
    (root / "biwi" / "ref_2s.npz").symlink_to(DATA / "biwi" / "ref_2s.npz")
    sd = torch.load(DATA / "vocaset" / "state_dict.pth", weights_only=True)
    sd["PPE.pe"] = torch.from_numpy(np.load(DATA / "biwi" / "PPE.pe.npy"))
    want = json.loads((DATA / "biwi" / "tensors_sha256.json").read_text())["tensors"]
    got = {k: hashlib.sha256(v.contiguous().numpy().tobytes()).hexdigest() for k, v in sd.items()}
    assert list(got) == list(want) and got == want  # exactly the original file's tensors
    torch.save(sd, root / "biwi" / "state_dict.pth")
    return root


def test_periodic_positional_encoding_matches_the_release_table():
    """The project's PPE table against the release's stored one (period 25, BIWI): equal up
    to the last bits of sin/cos, which differ between CPUs' vector code paths."""
    from memorytalker.model.decoder import PeriodicPositionalEncoding

    stored = np.load(DATA / "biwi" / "PPE.pe.npy")
    ours = PeriodicPositionalEncoding(stored.shape[-1], 25).table(stored.shape[1])[None].numpy()
    np.testing.assert_allclose(ours, stored, rtol=0, atol=1e-6)


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    torch.set_num_threads(min(2, torch.get_num_threads()))
    return _release_tree(tmp_path_factory.mktemp("ref"))


@pytest.mark.parametrize("case,dataset", [("vocaset", "vocaset"), ("vocaset_stage1", "vocaset"), ("biwi", "biwi")])
def test_imported_release_matches_the_release_tensors(tree, case, dataset, tmp_path):
    results = check_case(tree / case, dataset, hubert_config=HUBERT_CONFIG, work=tmp_path)
    assert list(results) == ["2s"]
    checks = results["2s"]
    names = {c.name for c in checks}
    assert {"hubert_conv", "hubert_hidden", "txt_logits", "K_txt", "f_m_key", "decoded", "vertices"} <= names
    assert ("w_s" in names) == (case != "vocaset_stage1") and ("M_m" in names) == (case == "vocaset_stage1")
    bad = [f"{c.name}: {c.max_abs_err:.3g} > {c.bound:.3g} (shape {c.shape})" for c in checks if not c.ok]
    assert not bad, bad


def test_imported_checkpoint_is_an_ordinary_checkpoint(tmp_path):
    from memorytalker.media.face import load_template_file
    from memorytalker.model.checkpoint import load_checkpoint
    from memorytalker.model.inference import Engine, Overrides

    out = tmp_path / "voca.safetensors"
    tpl = load_template_file(f"{DATA / 'templates.pkl'}:SUBJ")
    rep = import_release(DATA / "vocaset" / "state_dict.pth", out, dataset="vocaset", template=tpl,
                         hubert_config=HUBERT_CONFIG)
    assert rep.stage == 2 and rep.n_vertices == 100 and rep.n_tensors == 156
    ck = load_checkpoint(out)
    assert ck.config.variant == "release" and ck.info["stage"] == 2
    assert ck.info["source"]["format"] == "memorytalker-release"
    assert ck.config.backbone.hubert["hidden_size"] == 96 and ck.config.period == 30
    engine = Engine.from_checkpoint(out)
    assert engine.slot_labels[:2] == ["slot 0", "slot 1"]
    rng = np.random.default_rng(0)
    wav = (0.1 * rng.standard_normal(48000)).astype(np.float32)
    r = engine.infer(wav)
    assert r.n_frames == 89 and r.fps == 30.0  # the release's rule: int(T50 / 50 * 30), T50 = 149
    assert np.isfinite(r.vertices).all()
    # overrides re-decode on the cached content, as for any checkpoint
    clip = engine.encode(wav)
    g = engine.decode(clip, Overrides(generic=True))
    np.testing.assert_allclose(g.retrieved, g.key_address @ g.generic_memory, atol=1e-5)


def test_biwi_frame_rule_and_stage1_identity_style(tree, tmp_path):
    from memorytalker.model.inference import Engine

    out = tmp_path / "biwi.safetensors"
    import_release(tree / "biwi" / "state_dict.pth", out, dataset="biwi",
                   template=np.load(DATA / "template.npy"), hubert_config=HUBERT_CONFIG)
    e = Engine.from_checkpoint(out)
    r = e.infer(np.random.default_rng(1).standard_normal(48000).astype(np.float32) * 0.1)
    assert r.fps == 25.0 and r.n_frames == 74  # T50 = 149 -> 148 -> 74
    assert r.key_address.shape == (74, 32)

    out1 = tmp_path / "s1.safetensors"
    rep = import_release(DATA / "vocaset_stage1" / "state_dict.pth", out1, dataset="vocaset",
                         template=np.load(DATA / "template.npy"), hubert_config=HUBERT_CONFIG)
    assert rep.stage == 1
    r1 = Engine.from_checkpoint(out1).infer(np.random.default_rng(2).standard_normal(32000).astype(np.float32))
    assert np.all(r1.style_weights == 1.0) and r1.predicted_style_scale == 1.0


def test_wrappers_prefixes_and_old_weight_norm_names_are_accepted(tmp_path):
    sd = torch.load(DATA / "vocaset_stage1" / "state_dict.pth", weights_only=True)
    old = OrderedDict()
    for k, v in sd.items():
        k = k.replace("parametrizations.weight.original0", "weight_g")
        k = k.replace("parametrizations.weight.original1", "weight_v")
        old["module." + k] = v
    for i, obj in enumerate([{"state_dict": old}, {"model": sd, "epoch": 3}, old]):
        p = tmp_path / f"w{i}.pth"
        torch.save(obj, p)
        got = read_release_state_dict(p)
        assert len(got) == len(sd)
        out = tmp_path / f"w{i}.safetensors"
        import_release(p, out, dataset="vocaset", template=np.load(DATA / "template.npy"), hubert_config=HUBERT_CONFIG)
        assert out.exists()


class _Evil:
    def __reduce__(self):
        return (Path.touch, (Path(_EVIL_FLAG),))


_EVIL_FLAG = "/tmp/memorytalker-release-import-ran-code"


def _expect_error(tmp_path, match, src, **kw):
    out = tmp_path / "out.safetensors"
    kw.setdefault("template", np.load(DATA / "template.npy"))
    kw.setdefault("dataset", "vocaset")
    kw.setdefault("hubert_config", HUBERT_CONFIG)
    with pytest.raises((CheckpointError, TemplateError), match=match) as err:
        import_release(src, out, **kw)
    assert not out.exists() and not list(tmp_path.glob("*.tmp"))
    assert "\n" not in str(err.value)
    return str(err.value)


def test_errors_name_the_problem_and_write_nothing(tmp_path):
    stage1 = DATA / "vocaset_stage1" / "state_dict.pth"
    sd = torch.load(stage1, weights_only=True)

    Path(_EVIL_FLAG).unlink(missing_ok=True)
    evil = tmp_path / "evil.pth"
    torch.save({"state_dict": sd, "payload": _Evil()}, evil)
    _expect_error(tmp_path, "refused: it refers to .*could run code .nothing was run", evil)
    assert not Path(_EVIL_FLAG).exists()  # nothing ran

    def variant(name, edit):
        d = OrderedDict(sd)
        edit(d)
        p = tmp_path / f"{name}.pth"
        torch.save(d, p)
        return p

    msg = _expect_error(tmp_path, "missing E_aud.lm_head.bias",
                        variant("nobias", lambda d: d.pop("E_aud.lm_head.bias")))
    assert "stage-1" in msg
    _expect_error(tmp_path, "unexpected extra.thing",
                  variant("extra", lambda d: d.__setitem__("extra.thing", torch.zeros(1))))
    _expect_error(tmp_path, r"shape mismatch txt_proj.weight: checkpoint \(96, 31\) vs model \(96, 32\)",
                  variant("shape", lambda d: d.__setitem__("txt_proj.weight", torch.zeros(96, 31))))
    _expect_error(tmp_path, "older naming.*a2t_model.*not supported",
                  variant("old", lambda d: d.__setitem__("a2t_model.lm_head.weight", torch.zeros(32, 96))))
    _expect_error(tmp_path, "stage 2 given.*no style_encoder", stage1, stage="2")
    _expect_error(tmp_path, "stage 1 given.*stage-2", DATA / "vocaset" / "state_dict.pth", stage="1")
    _expect_error(tmp_path, "PPE.pe has period 30, but this dataset uses 25", stage1, dataset="biwi")
    _expect_error(tmp_path, r"template has shape \(99, 3\)", stage1, template=np.zeros((99, 3), np.float32))
    _expect_error(tmp_path, "attention heads of a 96-wide HuBERT.*give its HuBERT config", stage1, hubert_config=None)
    _expect_error(tmp_path, "not a readable torch checkpoint", DATA / "template.npy")
    _expect_error(tmp_path, "no such file", tmp_path / "missing.pth")
    (tmp_path / "bad.json").write_text("{")
    _expect_error(tmp_path, "HuBERT config.*not a JSON", stage1, hubert_config=tmp_path / "bad.json")
    # an existing output survives a failed import
    keep = tmp_path / "out.safetensors"
    keep.write_bytes(b"old")
    with pytest.raises(CheckpointError):
        import_release(tmp_path / "missing.pth", keep, dataset="vocaset", template=np.load(DATA / "template.npy"))
    assert keep.read_bytes() == b"old"


def test_hubert_size_is_inferred_from_the_shapes():
    """A 128-wide HuBERT (2 heads of 64): every size read back from a release-named state dict."""
    from transformers import HubertConfig, HubertModel

    cfg = HubertConfig(hidden_size=128, num_hidden_layers=3, num_attention_heads=2, intermediate_size=256,
                       conv_dim=(24,) * 7, num_conv_pos_embeddings=32, num_conv_pos_embedding_groups=8, vocab_size=32)
    torch.manual_seed(0)
    state = {f"E_aud.hubert.{k}": v for k, v in HubertModel(cfg).state_dict().items()}
    state["E_aud.lm_head.weight"] = torch.zeros(32, 128)
    got = infer_hubert_config(state)
    for key in ("hidden_size", "num_hidden_layers", "num_attention_heads", "intermediate_size", "conv_dim",
                "conv_kernel", "conv_stride", "num_conv_pos_embeddings", "num_conv_pos_embedding_groups",
                "vocab_size", "feat_extract_norm", "do_stable_layer_norm", "conv_bias"):
        assert got[key] == cfg.to_dict()[key], key
    state.pop("E_aud.hubert.feature_extractor.conv_layers.3.conv.weight")
    with pytest.raises(CheckpointError, match="layer indices"):
        infer_hubert_config(state)


def test_release_state_dict_gives_back_the_release_names_and_tensors(tmp_path):
    from memorytalker.model.checkpoint import build_model, load_checkpoint
    from memorytalker.model.release_import import release_state_dict

    sd = torch.load(DATA / "vocaset" / "state_dict.pth", weights_only=True)
    out = tmp_path / "v.safetensors"
    import_release(DATA / "vocaset" / "state_dict.pth", out, dataset="vocaset",
                   template=np.load(DATA / "template.npy"), hubert_config=HUBERT_CONFIG)
    back = release_state_dict(build_model(load_checkpoint(out)))
    assert set(back) == set(sd)  # e.g. style_encoder.to_style_emb.*, not audio_encoder.to_slots.*
    for k, v in sd.items():
        assert torch.equal(back[k], v) or (k == "PPE.pe" and torch.allclose(back[k], v, atol=1e-6)), k


def test_bench_baseline_is_the_release_forward(tmp_path):
    """bench/release_baseline.py (the speed benchmark's same-run baseline) computes the release's
    vertices, and the engine's float32 pass agrees with it."""
    import sys

    from memorytalker.media.audio import load_audio
    from memorytalker.model.inference import Engine

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from release_baseline import ReleaseForward

    sd = torch.load(DATA / "vocaset" / "state_dict.pth", weights_only=True)
    ref = np.load(DATA / "vocaset" / "ref_2s.npz")
    baseline = ReleaseForward(sd, json.loads(HUBERT_CONFIG.read_text()), ref["template"])
    wav = load_audio(DATA / "clip_2s.wav")
    vertices, stages = baseline(wav)
    r = ref["vertices"]
    assert vertices.shape == (r.shape[0], r.shape[1] // 3, 3)
    assert np.abs(vertices.reshape(r.shape) - r).max() <= 1e-6 + 1e-5 * np.abs(r).max()
    assert set(stages) == {"backbone", "content", "style", "decode"}

    out = tmp_path / "v.safetensors"
    import_release(DATA / "vocaset" / "state_dict.pth", out, dataset="vocaset",
                   template=ref["template"].reshape(-1, 3), hubert_config=HUBERT_CONFIG)
    ours = np.asarray(Engine.from_checkpoint(out).infer(wav).vertices)
    assert np.abs(ours - vertices).max() <= 1e-6 + 1e-5 * np.abs(r).max()
