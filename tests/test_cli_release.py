"""``memorytalker import-release`` and the ``--device`` option of the commands, end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from memorytalker.cli import main

DATA = Path(__file__).parent / "data" / "release_tiny"
PTH = DATA / "vocaset" / "state_dict.pth"
HUB = DATA / "hubert_config.json"


def _obj_template(tmp_path: Path) -> Path:
    """The tiny template as an OBJ with faces (its convex hull: the ellipsoid is convex enough)."""
    from scipy.spatial import ConvexHull

    v = np.load(DATA / "template.npy")
    faces = ConvexHull(v).simplices
    path = tmp_path / "face.obj"
    path.write_text("".join(f"v {x:.7f} {y:.7f} {z:.7f}\n" for x, y, z in v) +
                    "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces))
    return path


@pytest.mark.numerics
@pytest.mark.slow
def test_import_then_infer_and_export(tmp_path, capsys):
    from memorytalker.model.checkpoint import load_checkpoint

    out = tmp_path / "voca.safetensors"
    obj = _obj_template(tmp_path)
    assert main(["import-release", str(PTH), "-o", str(out), "--dataset", "vocaset", "--template", str(obj),
                 "--hubert-config", str(HUB)]) == 0
    assert "release stage-2 vocaset model, 100 vertices, 156 tensors" in capsys.readouterr().out
    ck = load_checkpoint(out)
    assert ck.triangles is not None and ck.triangles.shape[1] == 3 and ck.config.variant == "release"
    wav = DATA / "clip_2s.wav"
    assert main(["infer", str(wav), "--checkpoint", str(out), "-o", str(tmp_path / "o.npz"), "--device", "cpu"]) == 0
    z = np.load(tmp_path / "o.npz")
    ref = np.load(DATA / "vocaset" / "ref_2s.npz")
    # the very release numbers through the CLI (the template from the OBJ is the same vertices to 1e-7)
    np.testing.assert_allclose(z["vertices"].reshape(59, -1), ref["vertices"], atol=5e-6)
    mp4 = tmp_path / "o.mp4"
    assert main(["export", str(wav), "--checkpoint", str(out), "-o", str(mp4), "--npy", str(tmp_path / "o.npy"),
                 "--width", "160", "--height", "144"]) == 0
    assert mp4.stat().st_size > 1000 and np.load(tmp_path / "o.npy").shape == (59, 300)


def test_import_errors_exit_2_with_one_line(tmp_path, capsys):
    out = tmp_path / "x.safetensors"
    tpl = str(DATA / "template.npy")
    cases = [
        (["--dataset", "vocaset", "--template", tpl], "attention heads"),  # no --hubert-config: 96 wide
        (["--dataset", "biwi", "--template", tpl, "--hubert-config", str(HUB)], "PPE.pe has period 30"),
        (["--dataset", "vocaset", "--template", f"{DATA / 'templates.pkl'}:NOBODY", "--hubert-config", str(HUB)],
         "no subject 'NOBODY'"),
        (["--dataset", "vocaset", "--template", tpl, "--stage", "1", "--hubert-config", str(HUB)], "stage 1 given"),
    ]
    for extra, msg in cases:
        assert main(["import-release", str(PTH), "-o", str(out), *extra]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1 and "Traceback" not in err, err
        assert not out.exists()
    assert main(["import-release", str(PTH), "-o", str(tmp_path / "x.pt"), "--dataset", "vocaset",
                 "--template", tpl, "--hubert-config", str(HUB)]) == 2
    assert ".safetensors" in capsys.readouterr().err


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the no-GPU message")
def test_device_cuda_without_gpu_is_a_clear_error(tmp_path, capsys):
    wav = str(DATA / "clip_2s.wav")
    for argv in (["infer", wav, "-o", str(tmp_path / "o.npz"), "--device", "cuda"],
                 ["export", wav, "-o", str(tmp_path / "o.mp4"), "--device", "cuda"],
                 ["train", "--stage", "1", "--device", "cuda"],
                 ["eval", "--checkpoint", "x.safetensors", "--data", str(tmp_path), "--device", "cuda"]):
        assert main(argv) == 2, argv
        assert "--device cuda: no CUDA GPU" in capsys.readouterr().err
    assert not (tmp_path / "o.npz").exists() and not (tmp_path / "o.mp4").exists()


@pytest.mark.slow
def test_eval_opens_an_imported_release_checkpoint(tmp_path):
    from memorytalker.testing import tiny_faceformer_corpus

    out = tmp_path / "voca.safetensors"
    assert main(["import-release", str(PTH), "-o", str(out), "--dataset", "vocaset", "--template",
                 str(DATA / "template.npy"), "--hubert-config", str(HUB)]) == 0
    corpus = tiny_faceformer_corpus(tmp_path / "corpus", n_vertices=100)
    table = tmp_path / "t.json"
    assert main(["eval", "--checkpoint", str(out), "--name", "release", "--data", str(corpus), "--kind", "vocaset",
                 "--split", "test", "--lip-indices", str(corpus / "lips.npy"), "--upper-face-indices",
                 str(corpus / "lips.npy"), "--json", str(table), "--no-progress", "--device", "cpu"]) == 0
    row = json.loads(table.read_text())["rows"]["release"]
    assert row["n_sequences"] == 2 and row["mode"] == "stylised" and row["lve"] > 0 and "fdd" in row
