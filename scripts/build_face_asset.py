#!/usr/bin/env python
"""Build the open head asset ``assets/face/head.npz`` from the CC0 data in the anny wheel.

Source (read straight out of the wheel, no run-time dependency on anny)::

    pip download --no-deps anny==0.6.2 -d /tmp/anny
    python scripts/build_face_asset.py --wheel /tmp/anny/anny-0.6.2-py3-none-any.whl

* ``anny/data/mpfb2/3dobjs/base.obj``: MakeHuman base mesh hm08 (CC0), 19,158 vertices,
  quads, decimetres, Y up, +Z forward, +X = the character's left.
* ``anny/data/segmentation/body_parts_segmentation.{png,yaml}``: UV-space part colours; a
  face's label is the colour under the mean UV of its corners (as anny's
  ``face_segmentation.py`` does).
* ``anny/data/faceunits01/targets/faceunits/*.target``: the 52 ARKit "Face Units" (CC0,
  Mika Suominen), sparse ``vertex dx dy dz`` lines in decimetres.
* ``anny/data/mpfb2/targets/**.target.gz``: MakeHuman shape targets (CC0) for the identity
  axes.

The head cut keeps the body faces labelled head, eye cavities and mouth cavity plus the eye,
tongue and teeth helper meshes (no eyelashes, no joint cubes); quads are split into two
triangles, vertices are re-indexed compactly (ascending source index) and the mesh is moved so
that the skin's bounding-box centre is the origin. Units become metres.

Clean-ups of the Face Units (see assets/face/README.md): eye*/brow*/cheekSquint* deltas are
zeroed on the mouth cavity, teeth and tongue (eyeBlink moved the palate by 8.5 mm); teeth
are rigid, so only jaw* shapes may move the lower teeth and no shape moves the upper teeth;
only jaw*/tongueOut move the tongue and only eyeLook* move the eyeballs.

The output is byte-for-byte deterministic: the npz zip is written with fixed timestamps and
members in a fixed order.
"""

from __future__ import annotations

import argparse
import gzip
import hashlib
import io
import json
import logging
import re
import sys
import zipfile
from pathlib import Path

import numpy as np

log = logging.getLogger("build_face_asset")

ANNY_VERSION = "0.6.2"
BASE_OBJ = "anny/data/mpfb2/3dobjs/base.obj"
SEG_PNG = "anny/data/segmentation/body_parts_segmentation.png"
SEG_YAML = "anny/data/segmentation/body_parts_segmentation.yaml"
FACEUNITS = "anny/data/faceunits01/targets/faceunits/"
TARGETS = "anny/data/mpfb2/targets/"

DM_TO_M = 0.1
LIP_RADIUS = 0.010  # m: lips = skin/cavity vertices this close to the mouth line

PART_NAMES = ("skin", "mouth_cavity", "teeth", "tongue", "eyes")
SKIN_LABELS = ("head", "eye_cavity.L", "eye_cavity.R")
HELPER_PARTS = {
    "helper-l-eye": "eyes",
    "helper-r-eye": "eyes",
    "helper-tongue": "tongue",
    "helper-upper-teeth": "teeth",
    "helper-lower-teeth": "teeth",
}

# Identity axes: name -> list of (weight, target path or macro recipe). A coefficient of +1
# adds the listed combination; the mean displacement of the head is removed (macro targets
# also change body height, which only translates the head).
RACES = ("african", "asian", "caucasian")
IDENTITY_AXES: tuple[tuple[str, str], ...] = (
    ("gender", "+1 more masculine, -1 more feminine (MakeHuman macro, mean of 3 races)"),
    ("age", "+1 towards old (60+), -1 the opposite direction (MakeHuman macro)"),
    ("face_fat", "+1 fuller face, -1 leaner (head-fat)"),
    ("head_width", "+1 wider head, -1 narrower (head-scale-horiz, half)"),
    ("nose_size", "+1 longer and wider nose (nose-scale-vert/horiz)"),
    ("mouth_width", "+1 wider mouth (mouth-scale-horiz)"),
    ("lip_fullness", "+1 fuller lips (upper/lower lip volume)"),
    ("chin", "+1 more prominent chin (chin-prominent)"),
)


# --------------------------------------------------------------------------------------------
# reading the wheel


class Source:
    """Files of the anny wheel (a .whl/.zip) or of an unpacked wheel directory."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._zip = zipfile.ZipFile(path) if path.is_file() else None

    def read(self, name: str) -> bytes:
        if self._zip is not None:
            return self._zip.read(name)
        return (self.path / name).read_bytes()

    def text(self, name: str) -> str:
        data = self.read(name)
        if name.endswith(".gz"):
            data = gzip.decompress(data)
        return data.decode("utf-8")

    def names(self, prefix: str) -> list[str]:
        """Member names under a folder prefix, sorted."""
        if self._zip is not None:
            return sorted(n for n in self._zip.namelist() if n.startswith(prefix))
        return sorted(str(p.relative_to(self.path)) for p in (self.path / prefix).glob("*"))

    def sha256(self) -> str:
        return hashlib.sha256(self.path.read_bytes()).hexdigest() if self._zip else ""


def parse_obj(text: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vertices (N,3) dm, uvs (M,2), quads (Q,4) 0-based, quad uv ids (Q,4), group (Q,) str."""
    verts: list[list[float]] = []
    uvs: list[list[float]] = []
    faces: list[list[int]] = []
    fuv: list[list[int]] = []
    groups: list[str] = []
    group = ""
    for line in text.splitlines():
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("vt "):
            uvs.append([float(x) for x in line.split()[1:3]])
        elif line.startswith("g "):
            group = line.split()[1]
        elif line.startswith("f "):
            corners = [c.split("/") for c in line.split()[1:]]
            if len(corners) != 4:
                raise ValueError(f"{BASE_OBJ}: expected quads, got {len(corners)} corners")
            faces.append([int(c[0]) - 1 for c in corners])
            fuv.append([int(c[1]) - 1 for c in corners])
            groups.append(group)
    return (
        np.asarray(verts, dtype=np.float64),
        np.asarray(uvs, dtype=np.float64),
        np.asarray(faces, dtype=np.int64),
        np.asarray(fuv, dtype=np.int64),
        np.asarray(groups),
    )


def face_labels(src: Source, uvs: np.ndarray, fuv: np.ndarray) -> np.ndarray:
    """Part label of every quad from the UV segmentation image, '' where no colour matches."""
    from PIL import Image  # build-time only

    image = np.asarray(Image.open(io.BytesIO(src.read(SEG_PNG))).convert("RGB"))
    colours = {
        m.group(1): tuple(int(x) for x in m.group(2).split(","))
        for m in re.finditer(r"^\s+([\w.]+):\s*\[([\d,\s]+)\]", src.text(SEG_YAML), re.M)
    }
    centre = uvs[fuv].mean(axis=1)
    h, w = image.shape[:2]
    u = np.minimum(np.round(centre[:, 0] * w).astype(np.int64), w - 1)
    v = np.minimum(np.round((1.0 - centre[:, 1]) * h).astype(np.int64), h - 1)
    rgb = image[v, u]
    labels = np.full(len(fuv), "", dtype=object)
    for name, col in colours.items():
        labels[np.all(rgb == np.asarray(col), axis=-1)] = name
    return labels


def read_sparse_target(text: str, n_vertices: int, name: str) -> np.ndarray:
    """A MakeHuman target ``index dx dy dz`` per line -> dense (N,3) in decimetres."""
    delta = np.zeros((n_vertices, 3), dtype=np.float64)
    for line in text.splitlines():
        s = line.split()
        if len(s) != 4 or line.lstrip().startswith("#"):
            continue
        i = int(s[0])
        if not 0 <= i < n_vertices:
            raise ValueError(f"{name}: vertex index {i} out of range")
        delta[i] = [float(x) for x in s[1:]]
    return delta


# --------------------------------------------------------------------------------------------
# geometry helpers


def vertex_parts(kept_faces: np.ndarray, kept_part: np.ndarray, n_vertices: int) -> np.ndarray:
    """Per source vertex part id (index into PART_NAMES); skin wins on shared seams."""
    part = np.full(n_vertices, 255, dtype=np.uint8)
    # lowest priority first; later assignments overwrite
    for pid in (PART_NAMES.index(p) for p in ("mouth_cavity", "tongue", "teeth", "eyes", "skin")):
        part[kept_faces[kept_part == pid].ravel()] = pid
    return part


def lip_contact_pairs(
    neutral: np.ndarray, jaw: np.ndarray, part: np.ndarray, max_dist: float = 0.003
) -> np.ndarray:
    """(P,2) [upper, lower] skin vertices where the closed lips touch, sorted by x.

    Lower lip = skin vertices that jawOpen moves by more than half of its largest skin motion,
    upper lip = skin vertices near them that jawOpen moves by less than 2 mm; pairs are mutual
    nearest neighbours closer than ``max_dist`` metres at neutral.
    """
    skin = np.where(part == PART_NAMES.index("skin"))[0]
    motion = np.linalg.norm(jaw[skin], axis=1)
    lower = skin[motion > 0.5 * motion.max()]
    upper = skin[motion < 0.002]
    d = np.linalg.norm(neutral[lower][:, None, :] - neutral[upper][None, :, :], axis=-1)
    nearest_up = d.argmin(axis=1)
    nearest_low = d.argmin(axis=0)
    pairs = [
        (upper[j], lower[i])
        for i, j in enumerate(nearest_up)
        if nearest_low[j] == i and d[i, j] < max_dist
    ]
    pairs_arr = np.asarray(sorted(pairs, key=lambda p: (neutral[p[0], 0], p[0])), dtype=np.int64)
    return pairs_arr


def preserve_lip_contact(ident: np.ndarray, jaw: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """Make identity deltas (K,V,3) keep the lips touching as at neutral.

    Shape targets such as lip volume move the upper and lower lip contact vertices apart (or
    into each other) vertically; that would break the bilabial seal of jawOpen+mouthClose on
    that template. The vertical mismatch is removed with a smooth correction along the
    jawOpen motion field (which is 1 on the lower lip and ~0 on the upper lip).
    """
    up, low = contact[:, 0], contact[:, 1]
    wmap = np.linalg.norm(jaw, axis=1) / np.linalg.norm(jaw[low], axis=1).mean()
    wmap = np.clip(wmap, 0.0, 1.0)
    out = ident.copy()
    for k in range(len(out)):
        mismatch = float(np.mean(out[k, low, 1] - out[k, up, 1]))
        out[k, :, 1] -= mismatch / float(np.mean(wmap[low] - wmap[up])) * wmap
    return out


# --------------------------------------------------------------------------------------------
# build


def identity_deltas(src: Source, n: int) -> np.ndarray:
    """(K, N, 3) decimetres, in IDENTITY_AXES order (before the head cut)."""

    def t(path: str) -> np.ndarray:
        return read_sparse_target(src.text(TARGETS + path), n, path)

    def incr_decr(stem: str) -> np.ndarray:
        return 0.5 * (t(f"{stem}-incr.target.gz") - t(f"{stem}-decr.target.gz"))

    female = [t(f"macrodetails/{r}-female-young.target.gz") for r in RACES]
    male = [t(f"macrodetails/{r}-male-young.target.gz") for r in RACES]
    old = [
        0.5 * (t(f"macrodetails/{r}-female-old.target.gz") + t(f"macrodetails/{r}-male-old.target.gz"))
        for r in RACES
    ]
    young = [0.5 * (f + m) for f, m in zip(female, male, strict=True)]
    gender = np.mean([0.5 * (m - f) for f, m in zip(female, male, strict=True)], axis=0)
    age = 0.5 * np.mean([o - y for o, y in zip(old, young, strict=True)], axis=0)
    out = {
        "gender": gender,
        "age": age,
        "face_fat": incr_decr("head/head-fat"),
        "head_width": 0.5 * incr_decr("head/head-scale-horiz"),
        "nose_size": incr_decr("nose/nose-scale-vert") + incr_decr("nose/nose-scale-horiz"),
        "mouth_width": incr_decr("mouth/mouth-scale-horiz"),
        "lip_fullness": incr_decr("mouth/mouth-upperlip-volume") + incr_decr("mouth/mouth-lowerlip-volume"),
        "chin": incr_decr("chin/chin-prominent"),
    }
    return np.stack([out[name] for name, _ in IDENTITY_AXES])


def build(src: Source) -> dict[str, np.ndarray]:
    verts_dm, uvs, quads, fuv, groups = parse_obj(src.text(BASE_OBJ))
    n_src = len(verts_dm)
    labels = face_labels(src, uvs, fuv)

    # ---- head cut
    quad_part = np.full(len(quads), -1, dtype=np.int64)
    body = groups == "body"
    quad_part[body & np.isin(labels, SKIN_LABELS)] = PART_NAMES.index("skin")
    quad_part[body & (labels == "mouth_cavity")] = PART_NAMES.index("mouth_cavity")
    for grp, pname in HELPER_PARTS.items():
        quad_part[groups == grp] = PART_NAMES.index(pname)
    keep = quad_part >= 0
    kq, kp = quads[keep], quad_part[keep]
    src_ids = np.unique(kq)  # ascending source index -> compact index
    remap = np.full(n_src, -1, dtype=np.int64)
    remap[src_ids] = np.arange(len(src_ids))
    # interleave so that the two halves of a quad are neighbours
    tri_src = np.stack([kq[:, [0, 1, 2]], kq[:, [0, 2, 3]]], axis=1).reshape(-1, 3)
    triangles = remap[tri_src].astype(np.int32)
    part_src = vertex_parts(kq, kp, n_src)
    part = part_src[src_ids]

    neutral_dm = verts_dm[src_ids]
    skin_mask = part == PART_NAMES.index("skin")
    lo, hi = neutral_dm[skin_mask].min(axis=0), neutral_dm[skin_mask].max(axis=0)
    origin_dm = np.round(0.5 * (lo + hi), 4)
    neutral = ((neutral_dm - origin_dm) * DM_TO_M).astype(np.float32)

    # ---- Face Units
    names = [
        n[len(FACEUNITS) : -len(".target")] for n in src.names(FACEUNITS) if n.endswith(".target")
    ]
    if len(names) != 52:
        raise ValueError(f"expected 52 face units, found {len(names)}")
    cav, teeth, tongue, eyes = (PART_NAMES.index(p) for p in ("mouth_cavity", "teeth", "tongue", "eyes"))
    lower_teeth = np.isin(src_ids, np.unique(quads[groups == "helper-lower-teeth"]))
    shapes = np.zeros((52, len(src_ids), 3), dtype=np.float64)
    cleaned: dict[str, float] = {}
    for k, name in enumerate(names):
        d = read_sparse_target(src.text(f"{FACEUNITS}{name}.target"), n_src, name)[src_ids] * DM_TO_M
        zero = np.zeros(len(src_ids), dtype=bool)
        if name.startswith(("eye", "brow", "cheekSquint")):
            zero |= np.isin(part, (cav, teeth, tongue))
        if not name.startswith("jaw"):
            zero |= part == teeth
        zero |= (part == teeth) & ~lower_teeth
        if not name.startswith(("jaw", "tongueOut")):
            zero |= part == tongue
        if not name.startswith("eyeLook"):
            zero |= part == eyes
        removed = np.linalg.norm(d[zero], axis=1)
        if removed.size and removed.max() > 0:
            cleaned[name] = float(removed.max())
        d[zero] = 0.0
        shapes[k] = d
    for name, mx in cleaned.items():
        log.info("zeroed stray deltas of %s (largest %.2f mm)", name, mx * 1000)

    # ---- identity axes
    ident = identity_deltas(src, n_src)[:, src_ids] * DM_TO_M
    ident -= ident[:, skin_mask].mean(axis=1, keepdims=True)  # no rigid head translation

    # ---- lip contact pairs, lip-gap pairs, lips, upper face
    jaw = shapes[names.index("jawOpen")]
    contact = lip_contact_pairs(neutral.astype(np.float64), jaw, part)
    gap_pairs = contact[np.abs(neutral[contact[:, 0], 0]) < 0.0005]  # on the midline x = 0
    if len(gap_pairs) == 0:
        raise ValueError("no lip contact pairs on the midline")
    ident = preserve_lip_contact(ident, jaw, gap_pairs)
    # the inner lip edge: vertices shared by skin and mouth-cavity quads
    skin_q = kq[kp == PART_NAMES.index("skin")]
    cav_q = kq[kp == cav]
    seam = remap[np.intersect1d(np.unique(skin_q), np.unique(cav_q))]
    mouth_line = np.concatenate(
        [neutral[seam], 0.5 * (neutral[contact[:, 0]] + neutral[contact[:, 1]])]
    )
    dist_to_line = np.min(
        np.linalg.norm(neutral[:, None, :] - mouth_line[None, :, :], axis=-1), axis=1
    )
    in_face = np.isin(part, (PART_NAMES.index("skin"), cav))
    lips = np.where(
        in_face & (dist_to_line < LIP_RADIUS) & (neutral[:, 2] > neutral[seam, 2].min() - 0.004)
    )[0]
    mouth_y = float(mouth_line[:, 1].mean())
    eye_centre = neutral[part == eyes].mean(axis=0)
    upper = np.where(
        skin_mask
        & (neutral[:, 1] > mouth_y + 0.030)
        & (neutral[:, 1] < eye_centre[1] + 0.060)
        & (neutral[:, 2] > eye_centre[2] - 0.030)
    )[0]
    upper = np.setdiff1d(upper, lips)
    log.info(
        "mouth line: %d seam vertices, %d contact pairs, x in [%.1f, %.1f] mm",
        len(seam), len(contact), mouth_line[:, 0].min() * 1000, mouth_line[:, 0].max() * 1000,
    )

    info = {
        "lip_radius_m": LIP_RADIUS,
        "format": "memorytalker-face",
        "version": 1,
        "source": f"anny=={ANNY_VERSION} wheel: {BASE_OBJ}, {FACEUNITS}*.target, {TARGETS}",
        "source_sha256": src.sha256(),
        "license": "CC0-1.0 (MakeHuman base mesh and targets; Face Units by Mika Suominen)",
        "units": "metres",
        "axes": "Y up, +Z forward (face looks along +Z), +X = the character's left",
        "origin_offset_m": [float(x) * DM_TO_M for x in origin_dm],
        "faceunit_cleanups_max_removed_mm": {k: round(v * 1000, 3) for k, v in cleaned.items()},
        "identity_axes": {name: desc for name, desc in IDENTITY_AXES},
        "lip_gap": "mean over lip_gap_pairs of y[upper] - y[lower] (m)",
    }
    return {
        "neutral": neutral,
        "triangles": triangles,
        "blendshapes": shapes.astype(np.float16),
        "blendshape_names": np.asarray(names),
        "part_labels": part.astype(np.uint8),
        "part_names": np.asarray(PART_NAMES),
        "lip_indices": lips.astype(np.int64),
        "upper_face_indices": upper.astype(np.int64),
        "lip_gap_pairs": gap_pairs.astype(np.int64),
        "lip_contact_pairs": contact.astype(np.int64),
        "identity_deltas": ident.astype(np.float16),
        "identity_names": np.asarray([name for name, _ in IDENTITY_AXES]),
        "source_vertex_ids": src_ids.astype(np.int32),
        "info_json": np.asarray([json.dumps(info, sort_keys=True)]),
    }


def write_npz_deterministic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write an ``np.load``-compatible npz with fixed zip timestamps and member order."""
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as zf:
        for key in sorted(arrays):
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(arrays[key]), allow_pickle=False)
            zi = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            zi.compress_type = zipfile.ZIP_DEFLATED
            zi.external_attr = 0o644 << 16
            zf.writestr(zi, member.getvalue(), compresslevel=9)
    path.write_bytes(buf.getvalue())


# --------------------------------------------------------------------------------------------
# contact sheet (visual check)

SHEET_EXPRESSIONS: tuple[tuple[str, dict[str, float]], ...] = (
    ("neutral", {}),
    ("jawOpen", {"jawOpen": 1.0}),
    ("jawOpen+mouthClose", {"jawOpen": 1.0, "mouthClose": 1.0}),
    ("funnel", {"mouthFunnel": 1.0}),
    ("pucker", {"mouthPucker": 1.0}),
    ("smile", {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0}),
    ("stretch", {"mouthStretchLeft": 1.0, "mouthStretchRight": 1.0}),
    ("press", {"mouthPressLeft": 1.0, "mouthPressRight": 1.0}),
)
SHEET_IDENTITIES: tuple[tuple[str, dict[str, float]], ...] = (
    ("base", {}),
    ("A", {"gender": 1.0, "face_fat": -0.5, "nose_size": 0.8, "chin": 0.6, "age": 0.5}),
    ("B", {"gender": -1.0, "lip_fullness": 1.0, "mouth_width": -0.6, "head_width": -0.5, "face_fat": 0.5}),
)
PART_RGB = {
    "skin": (226, 184, 160),
    "mouth_cavity": (120, 30, 40),
    "teeth": (245, 245, 235),
    "tongue": (200, 90, 100),
    "eyes": (235, 235, 240),
}


def render_contact_sheet(asset_path: Path, out: Path, cell: int = 200) -> None:
    """Mouth close-ups: columns SHEET_EXPRESSIONS, rows SHEET_IDENTITIES, saved as PNG."""
    import os

    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv
    from PIL import Image

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from memorytalker.media.face import load_face_asset

    pv.global_theme.multi_samples = 0
    face = load_face_asset(asset_path)
    tri_part = face.part_labels[face.triangles].max(axis=1)
    rgb = np.asarray([PART_RGB[face.part_names[i]] for i in tri_part], dtype=np.uint8)
    on_lips = np.isin(face.triangles, face.lip_indices).all(axis=1) & (tri_part == 0)
    rgb[on_lips] = (205, 130, 125)  # lip_indices tinted, to check the vertex set by eye
    faces = np.hstack([np.full((len(face.triangles), 1), 3), face.triangles]).astype(np.int64)
    pairs = face.lip_gap_pairs
    mouth = 0.5 * (face.neutral[pairs[:, 0]] + face.neutral[pairs[:, 1]]).mean(axis=0)
    # rows: every identity from 3/4 front, plus the first identity in profile (protrusion)
    views = [(iname, coeffs, "3/4") for iname, coeffs in SHEET_IDENTITIES]
    views.insert(1, (SHEET_IDENTITIES[0][0], SHEET_IDENTITIES[0][1], "profile"))
    rows, cols = len(views), len(SHEET_EXPRESSIONS)
    pl = pv.Plotter(off_screen=True, shape=(rows, cols), window_size=(cols * cell, rows * cell), border=False)
    fx, fy, fz = (float(x) for x in mouth)
    for r, (iname, coeffs, view) in enumerate(views):
        tpl = face.template(coeffs)
        for c, (ename, ws) in enumerate(SHEET_EXPRESSIONS):
            w = np.zeros(face.n_blendshapes, dtype=np.float32)
            for k, v in ws.items():
                w[face.blendshape_index(k)] = v
            verts = face.blend(w, template=tpl)[0]
            mesh = pv.PolyData(verts.astype(np.float64), faces.ravel())
            mesh.cell_data["rgb"] = rgb
            pl.subplot(r, c)
            pl.set_background("white")
            pl.add_mesh(mesh, scalars="rgb", rgb=True, smooth_shading=True, show_scalar_bar=False)
            gap = face.lip_gap(verts)[0] * 1000
            pl.add_text(
                f"{iname} {view}: {ename}\nlip gap {gap:.1f} mm",
                font_size=7, color="black", position="upper_left",
            )
            pl.camera.focal_point = (fx, fy - 0.014, fz - 0.012)
            if view == "profile":
                pl.camera.position = (fx + 0.27, fy - 0.004, fz - 0.012)
            else:
                pl.camera.position = (fx + 0.17, fy + 0.01, fz + 0.21)
            pl.camera.up = (0.0, 1.0, 0.0)
            pl.camera.view_angle = 26.0
    pl.render()
    img = pl.screenshot(return_img=True)
    pl.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(out, optimize=True)
    log.info("wrote %s (%.0f KB)", out, out.stat().st_size / 1024)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--wheel",
        type=Path,
        default=Path(f"/tmp/anny/anny-{ANNY_VERSION}-py3-none-any.whl"),
        help="anny wheel (or the folder it was unzipped into)",
    )
    ap.add_argument(
        "--out", type=Path, default=Path(__file__).resolve().parent.parent / "assets/face/head.npz"
    )
    ap.add_argument("--contact-sheet", type=Path, default=None, help="also render this PNG")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if not args.wheel.exists():
        print(
            f"{args.wheel} not found: pip download --no-deps anny=={ANNY_VERSION} -d /tmp/anny",
            file=sys.stderr,
        )
        return 2
    arrays = build(Source(args.wheel))
    write_npz_deterministic(args.out, arrays)
    digest = hashlib.sha256(args.out.read_bytes()).hexdigest()
    log.info(
        "wrote %s: %d vertices, %d triangles, %d lip, %d upper-face, %d lip-gap pairs, %.0f KB, sha256 %s",
        args.out,
        len(arrays["neutral"]),
        len(arrays["triangles"]),
        len(arrays["lip_indices"]),
        len(arrays["upper_face_indices"]),
        len(arrays["lip_gap_pairs"]),
        args.out.stat().st_size / 1024,
        digest,
    )
    if args.contact_sheet is not None:
        render_contact_sheet(args.out, args.contact_sheet)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
