"""The committed head asset (assets/face/head.npz) and memorytalker.media.face."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from memorytalker.errors import TemplateError
from memorytalker.media.face import FaceAsset, lip_gap, load_face_asset, load_template_file
from memorytalker.paths import default_face_asset
from tests.helpers import load_script

MM = 1e-3


def weights(face: FaceAsset, **named: float) -> np.ndarray:
    w = np.zeros(face.n_blendshapes, dtype=np.float32)
    for name, value in named.items():
        w[face.blendshape_index(name)] = value
    return w


def test_file_small_and_hashed(face: FaceAsset) -> None:
    path = default_face_asset()
    assert path.stat().st_size < 1_000_000
    assert face.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert face.path == path


def test_shapes_and_dtypes(face: FaceAsset) -> None:
    v = face.n_vertices
    assert v > 1000
    assert face.neutral.shape == (v, 3) and face.neutral.dtype == np.float32
    assert face.triangles.ndim == 2 and face.triangles.shape[1] == 3
    assert face.triangles.dtype == np.int32
    assert face.blendshapes.shape == (52, v, 3) and face.blendshapes.dtype == np.float32
    assert face.part_labels.shape == (v,) and face.part_labels.dtype == np.uint8
    assert face.part_names == ("skin", "mouth_cavity", "teeth", "tongue", "eyes")
    assert set(np.unique(face.part_labels)) == set(range(5))
    k = len(face.identity_names)
    assert 4 <= k <= 8
    assert face.identity_deltas.shape == (k, v, 3) and face.identity_deltas.dtype == np.float32
    assert face.lip_indices.dtype == np.int64 and face.upper_face_indices.dtype == np.int64
    assert face.lip_gap_pairs.ndim == 2 and face.lip_gap_pairs.shape[1] == 2


def test_arrays_read_only(face: FaceAsset) -> None:
    for arr in (face.neutral, face.triangles, face.blendshapes, face.identity_deltas, face.lip_indices):
        with pytest.raises(ValueError):
            arr[0] = 0
    with pytest.raises(AttributeError):
        face.neutral = face.neutral  # type: ignore[misc]  # frozen


def test_metres_head_sized(face: FaceAsset) -> None:
    extent = face.neutral.max(axis=0) - face.neutral.min(axis=0)
    assert np.all(extent > 0.12) and np.all(extent < 0.35)  # a head, in metres
    # the jaw opens by a few centimetres at most
    assert 0.02 < np.abs(face.blendshapes[face.blendshape_index("jawOpen")]).max() < 0.06


def test_triangles_valid_and_manifold(face: FaceAsset) -> None:
    t = face.triangles
    assert t.min() >= 0 and t.max() < face.n_vertices
    assert np.all((t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2]))
    assert len(np.unique(t)) == face.n_vertices  # compact: no unused vertex
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert counts.max() <= 2


def test_arkit_names(face: FaceAsset) -> None:
    names = face.blendshape_names
    assert len(names) == 52 and len(set(names)) == 52
    for n in ("jawOpen", "mouthClose", "mouthFunnel", "mouthPucker", "mouthSmileLeft",
              "mouthStretchRight", "mouthPressLeft", "eyeBlinkLeft", "tongueOut", "browInnerUp"):
        assert n in names
    with pytest.raises(TemplateError, match="jawOpen"):
        face.blendshape_index("jawOpenn")


def test_vertex_sets(face: FaceAsset) -> None:
    lips, upper = face.lip_indices, face.upper_face_indices
    assert len(lips) > 50 and len(upper) > 200
    assert len(np.unique(lips)) == len(lips) and len(np.unique(upper)) == len(upper)
    assert np.intersect1d(lips, upper).size == 0
    for idx in (lips, upper, face.lip_gap_pairs.ravel()):
        assert idx.min() >= 0 and idx.max() < face.n_vertices
    # the upper face lies above the lips; the lip-gap pairs are lip vertices on the midline
    assert face.neutral[upper, 1].mean() > face.neutral[lips, 1].mean() + 0.02
    assert np.isin(face.lip_gap_pairs, lips).all()
    assert np.abs(face.neutral[face.lip_gap_pairs.ravel(), 0]).max() < 1e-3


def test_jaw_open_opens_lips(face: FaceAsset) -> None:
    neutral = face.lip_gap(face.neutral)[0]
    assert abs(neutral) < 1.5 * MM  # lips closed at rest
    half = face.lip_gap(face.blend(weights(face, jawOpen=0.5)))[0]
    full = face.lip_gap(face.blend(weights(face, jawOpen=1.0)))[0]
    assert half - neutral > 5 * MM
    assert full > half


@pytest.mark.parametrize("w", [0.5, 1.0])
def test_jaw_open_with_mouth_close_seals(face: FaceAsset, w: float) -> None:
    verts = face.blend(weights(face, jawOpen=w, mouthClose=w))
    assert abs(face.lip_gap(verts)[0]) < 1 * MM


def test_mouth_close_alone_is_clamped(face: FaceAsset) -> None:
    alone = face.blend(weights(face, mouthClose=1.0))[0]
    np.testing.assert_allclose(alone, face.neutral, atol=1e-7)
    # partial clamp: mouthClose 0.8 with jawOpen 0.3 acts as 0.3/0.3
    a = face.blend(weights(face, jawOpen=0.3, mouthClose=0.8))[0]
    b = face.blend(weights(face, jawOpen=0.3, mouthClose=0.3))[0]
    np.testing.assert_allclose(a, b, atol=1e-7)
    # the clamp is what prevents the fold: the raw delta would invert the lips
    raw = face.neutral + face.blendshapes[face.blendshape_index("mouthClose")]
    assert face.lip_gap(raw)[0] < -10 * MM


def test_blend_shapes_and_linearity(face: FaceAsset) -> None:
    w = np.zeros((3, 52), dtype=np.float32)
    w[1, face.blendshape_index("mouthSmileLeft")] = 1.0
    w[2, face.blendshape_index("mouthSmileLeft")] = 0.5
    out = face.blend(w)
    assert out.shape == (3, face.n_vertices, 3) and out.dtype == np.float32
    np.testing.assert_allclose(out[0], face.neutral)
    np.testing.assert_allclose(out[2] - out[0], 0.5 * (out[1] - out[0]), atol=1e-6)
    assert face.blend(w[1]).shape == (1, face.n_vertices, 3)
    tpl = face.template({"gender": 1.0})
    np.testing.assert_allclose(face.blend(w, template=tpl)[0], tpl)
    with pytest.raises(TemplateError):
        face.blend(np.zeros((2, 51)))
    with pytest.raises(TemplateError):
        face.blend(w, template=np.zeros((10, 3)))


def test_left_is_plus_x(face: FaceAsset) -> None:
    smile = face.blendshapes[face.blendshape_index("mouthSmileLeft")]
    moved = np.linalg.norm(smile, axis=1) > 1 * MM
    assert face.neutral[moved, 0].mean() > 0.01


def test_blink_and_brows_do_not_move_mouth_interior(face: FaceAsset) -> None:
    inner = np.isin(face.part_labels, [face.part_names.index(p) for p in ("mouth_cavity", "teeth", "tongue")])
    for name in face.blendshape_names:
        if name.startswith(("eye", "brow", "cheekSquint")):
            assert np.abs(face.blendshapes[face.blendshape_index(name)][inner]).max() == 0.0, name
    blink = face.blendshapes[face.blendshape_index("eyeBlinkLeft")]
    assert np.abs(blink).max() > 5 * MM  # but it does close the eye
    teeth = face.part_mask("teeth")
    for name in face.blendshape_names:
        if not name.startswith("jaw"):
            assert np.abs(face.blendshapes[face.blendshape_index(name)][teeth]).max() == 0.0, name


def test_identity_templates(face: FaceAsset) -> None:
    assert "gender" in face.identity_names
    np.testing.assert_array_equal(face.template({}), face.neutral)
    for name in face.identity_names:
        tpl = face.template({name: 1.0})
        assert tpl.shape == face.neutral.shape and tpl.dtype == np.float32
        assert np.abs(tpl - face.neutral).max() > 1 * MM, name
        # identities keep the bilabial seal
        w = weights(face, jawOpen=1.0, mouthClose=1.0)
        assert abs(face.lip_gap(face.blend(w, template=tpl))[0]) < 1 * MM, name
    mixed = face.template({"gender": 0.5, "lip_fullness": -0.5})
    expect = face.neutral + 0.5 * face.identity_deltas[face.identity_names.index("gender")] \
        - 0.5 * face.identity_deltas[face.identity_names.index("lip_fullness")]
    np.testing.assert_allclose(mixed, expect, atol=1e-7)


def test_unknown_identity_coefficient(face: FaceAsset) -> None:
    with pytest.raises(TemplateError) as err:
        face.template({"gendr": 1.0})
    assert "gendr" in str(err.value) and "gender" in str(err.value)


def test_lip_gap_helper(face: FaceAsset) -> None:
    v = face.blend(np.stack([weights(face), weights(face, jawOpen=1.0)]))
    gaps = lip_gap(v, face)
    assert gaps.shape == (2,)
    np.testing.assert_allclose(gaps, face.lip_gap(v))
    with pytest.raises(TemplateError):
        face.lip_gap(np.zeros((2, 5, 3)))


def test_load_errors(tmp_path) -> None:
    with pytest.raises(TemplateError, match="not found"):
        load_face_asset(tmp_path / "nope.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(TemplateError, match="bad.npz"):
        load_face_asset(bad)
    with np.load(default_face_asset()) as z:
        data = {k: z[k] for k in z.files if k != "lip_gap_pairs"}
    partial = tmp_path / "partial.npz"
    np.savez(partial, **data)
    with pytest.raises(TemplateError) as err:
        load_face_asset(partial)
    assert "partial.npz" in str(err.value) and "lip_gap_pairs" in str(err.value)


def test_load_template_file_round_trip(face: FaceAsset, tmp_path) -> None:
    tpl = face.template({"age": 0.7})
    npy = tmp_path / "t.npy"
    np.save(npy, tpl)
    np.testing.assert_array_equal(load_template_file(npy), tpl)
    np.save(tmp_path / "flat.npy", tpl.reshape(-1))
    np.testing.assert_array_equal(load_template_file(tmp_path / "flat.npy"), tpl)
    obj = tmp_path / "t.obj"
    with obj.open("w") as fh:
        fh.write("# test\n")
        for x, y, z in tpl:
            fh.write(f"v {x:.9g} {y:.9g} {z:.9g}\n")
        for a, b, c in face.triangles[:10] + 1:
            fh.write(f"f {a} {b} {c}\n")
    np.testing.assert_allclose(load_template_file(obj), tpl, atol=1e-7)
    with pytest.raises(TemplateError, match="not found"):
        load_template_file(tmp_path / "missing.obj")
    txt = tmp_path / "t.txt"
    txt.write_text("1 2 3\n")
    with pytest.raises(TemplateError, match="unsupported"):
        load_template_file(txt)
    np.save(tmp_path / "bad.npy", np.zeros((5, 2)))
    with pytest.raises(TemplateError, match="bad.npy"):
        load_template_file(tmp_path / "bad.npy")


ANNY_WHEEL = Path("/tmp/anny/anny-0.6.2-py3-none-any.whl")


@pytest.mark.slow
@pytest.mark.skipif(not ANNY_WHEEL.is_file(), reason="anny wheel not downloaded")
def test_build_is_deterministic(tmp_path) -> None:
    mod = load_script("build_face_asset")
    out = tmp_path / "head.npz"
    assert mod.main(["--wheel", str(ANNY_WHEEL), "--out", str(out)]) == 0
    assert out.read_bytes() == default_face_asset().read_bytes()


def test_face_regions_name_every_vertex(face: FaceAsset) -> None:
    from memorytalker.media.face import REGION_NAMES, face_regions

    r = face_regions(face.neutral)
    assert r.labels.shape == (face.n_vertices,) and r.names == REGION_NAMES
    names = np.asarray(r.names)[r.labels]
    # the asset's own parts and lips keep their names
    assert set(names[face.part_mask("teeth")]) == {"teeth"}
    assert set(names[face.lip_indices]) <= {"upper lip", "lower lip", "mouth corners"}
    up, low = face.lip_gap_pairs[0]
    assert r.name_of(up) == "upper lip" and r.name_of(low) == "lower lip"
    # geometry: the chin is below the mouth, the forehead above the eyes, near the midline
    mouth_y = face.neutral[face.lip_indices, 1].mean()
    chin = face.neutral[names == "chin"]
    assert len(chin) > 20 and np.all(chin[:, 1] < mouth_y)
    assert np.all(face.neutral[names == "forehead", 1] > face.neutral[face.part_mask("eyes"), 1].max())
    for region in ("nose", "cheeks", "jaw", "eyelids and brows"):
        assert (names == region).sum() > 20, region
    # another mesh: position only, same names
    other = face_regions(face.neutral[::3] * 1.1)
    assert set(np.asarray(other.names)[other.labels]) <= set(REGION_NAMES)
    assert (np.asarray(other.names)[other.labels] == "upper lip").any()
    with pytest.raises(TemplateError):
        face_regions(np.zeros((4, 2)))
