"""Eye checks of the synthetic corpus: lip opening of three speakers, and a mouth frame strip.

    VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow python scripts/plot_synth.py \
        --corpus /tmp/synth_default --out docs

Writes ``synth_lip_opening.png`` (lip gap in mm against time, phone labels marked, bilabials
shaded, the same sentence by three speakers of low/mid/high style amplitude) and
``synth_frames.png`` (rendered mouth close-ups across a word with a bilabial), and prints the
lip gap on sealed bilabial frames against open vowels over the whole corpus.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from memorytalker.media.face import load_face_asset
from memorytalker.phonetics.phones import BILABIALS, PHONES, frame_phone_labels
from memorytalker.phonetics.visemes import seal_mask


def load(corpus: Path):
    meta = json.loads((corpus / "metadata.json").read_text())
    with open(corpus / "templates.pkl", "rb") as fh:
        templates = pickle.load(fh, encoding="latin-1")
    return meta, templates


def utt(meta, uid):
    return next(u for u in meta["utterances"] if u["id"] == uid)


def plot_lip_opening(corpus: Path, out: Path, speakers: list[str], sentence: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    meta, templates = load(corpus)
    face = load_face_asset()
    if not speakers:  # the lowest, middle and highest style amplitude among those who say it
        who = sorted({u["speaker"] for u in meta["utterances"] if u["sentence"] == sentence},
                     key=lambda k: meta["speakers"][k]["style"]["amplitude"])
        speakers = [who[0], who[len(who) // 2], who[-1]] if len(who) >= 3 else who
    fig, axes = plt.subplots(len(speakers), 1, figsize=(10, 2.3 * len(speakers)), sharex=True,
                             sharey=True)
    for ax, spk in zip(axes, speakers, strict=True):
        u = utt(meta, f"{spk}_sentence{sentence:02d}")
        w = np.load(corpus / "arkit" / f"{u['id']}.npy")
        gap = face.lip_gap(face.blend(w, templates[spk])) * 1000
        t = (np.arange(len(gap)) + 0.5) / meta["fps"]
        for p, s, e in u["phones"]:
            if p in BILABIALS:
                ax.axvspan(s, e, color="tab:red", alpha=0.18, lw=0)
            ax.axvline(s, color="0.85", lw=0.5)
            if p != "sil":
                ax.text(0.5 * (s + e), 1.0, p, transform=ax.get_xaxis_transform(), ha="center",
                        va="bottom", fontsize=6.5, color="tab:red" if p in BILABIALS else "0.25")
        ax.plot(t, gap, color="tab:blue", lw=1.4, marker=".", ms=3)
        st = meta["speakers"][spk]
        sty = st["style"]
        ax.set_title(f"{spk} ({st['engine']} {st['voice']}, loudness knob {st['amplitude']:g}): "
                     f"style amplitude {sty['amplitude']:.2f}, protrusion {sty['protrusion']:+.2f}, "
                     f"smoothness {sty['smoothness']:.2f}", fontsize=8, pad=11)
        ax.axhline(0, color="k", lw=0.6)
        ax.set_ylabel("lip gap (mm)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[-1].set_xlabel("time (s); red bands: /p b m/", fontsize=8)
    fig.suptitle(f"sentence {sentence}: \"{u['text']}\"", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


def render_strip(corpus: Path, out: Path, uid: str, t0: float, t1: float, n_max: int = 9) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pyvista as pv

    pv.OFF_SCREEN = True
    pv.global_theme.multi_samples = 0
    meta, templates = load(corpus)
    face = load_face_asset()
    u = utt(meta, uid)
    spk = u["speaker"]
    w = np.load(corpus / "arkit" / f"{uid}.npy")
    fps = meta["fps"]
    frames = [k for k in range(len(w)) if t0 <= (k + 0.5) / fps <= t1][:n_max]
    verts = face.blend(w[frames], templates[spk])
    gaps = face.lip_gap(verts) * 1000
    labels = frame_phone_labels([tuple(p) for p in u["phones"]], len(w), fps)
    sealed = seal_mask([tuple(p) for p in u["phones"]], len(w), fps,
                       meta["speakers"][spk]["style"]["lead_s"])
    faces = np.hstack([np.full((len(face.triangles), 1), 3), face.triangles]).ravel()
    lips = face.neutral[face.lip_indices]
    centre = lips.mean(axis=0)
    pl = pv.Plotter(off_screen=True, window_size=(260, 220))
    mesh = pv.PolyData(verts[0].astype(np.float64), faces)
    palette = {"skin": (217, 163, 140), "mouth_cavity": (95, 25, 30), "teeth": (240, 236, 220),
               "tongue": (190, 80, 90), "eyes": (250, 250, 250)}
    rgb = np.array([palette.get(n, (128, 128, 128)) for n in face.part_names], np.uint8)
    mesh.point_data["rgb"] = rgb[face.part_labels]
    pl.add_mesh(mesh, scalars="rgb", rgb=True, smooth_shading=True, specular=0.2)
    pl.set_background("white")
    pl.camera.focal_point = centre
    pl.camera.position = centre + np.array([0.02, 0.005, 0.13])
    pl.camera.up = (0, 1, 0)
    pl.camera.view_angle = 30
    images = []
    for i in range(len(frames)):
        mesh.points = verts[i].astype(np.float64)
        pl.render()
        images.append(pl.screenshot(return_img=True))
    pl.close()
    fig, axes = plt.subplots(1, len(images), figsize=(1.25 * len(images), 1.75))
    for ax, img, k, g in zip(axes, images, frames, gaps, strict=False):
        ax.imshow(img)
        ax.set_axis_off()
        tag = " seal" if sealed[k] else ""
        ax.set_title(f"f{k} /{PHONES[labels[k]]}/{tag}\n{g:.1f} mm", fontsize=6.5,
                     color="tab:red" if PHONES[labels[k]] in BILABIALS else "k")
    fig.suptitle(f"{uid}: \"{u['text']}\" ({t0:.2f}-{t1:.2f} s, 30 fps)", fontsize=7)
    fig.tight_layout(pad=0.2, rect=(0, 0, 1, 0.9))
    fig.savefig(out, dpi=110)
    plt.close(fig)


def seal_report(corpus: Path) -> dict[str, float]:
    """Lip gap (mm) on sealed bilabial frames vs open-vowel frames over the whole corpus."""
    meta, templates = load(corpus)
    face = load_face_asset()
    seal, vowel, sil = [], [], []
    for u in meta["utterances"]:
        spk = u["speaker"]
        phones = [tuple(p) for p in u["phones"]]
        w = np.load(corpus / "arkit" / f"{u['id']}.npy")
        gap = face.lip_gap(face.blend(w, templates[spk])) * 1000
        m = seal_mask(phones, len(w), meta["fps"], meta["speakers"][spk]["style"]["lead_s"])
        lab = np.array(PHONES)[frame_phone_labels(phones, len(w), meta["fps"])]
        seal.append(gap[m])
        vowel.append(gap[np.isin(lab, ["aa", "ae", "ah", "ay", "aw"])])
        sil.append(gap[lab == "sil"])
    s, v, q = np.concatenate(seal), np.concatenate(vowel), np.concatenate(sil)
    return {"seal_frames": int(len(s)), "seal_mean_mm": float(s.mean()),
            "seal_abs_max_mm": float(np.abs(s).max()), "open_vowel_frames": int(len(v)),
            "open_vowel_mean_mm": float(v.mean()), "open_vowel_p10_mm": float(np.percentile(v, 10)),
            "open_vowel_max_mm": float(v.max()), "sil_mean_mm": float(q.mean())}


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--corpus", type=Path, default=Path("/tmp/synth_default"))
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "docs")
    ap.add_argument("--sentence", type=int, default=1)
    ap.add_argument("--speakers", default="", help="speakers (default: three who say --sentence, "
                    "lowest / middle / highest style amplitude)")
    ap.add_argument("--strip", default="S001_sentence01", help="utterance of the frame strip")
    ap.add_argument("--strip-word", default="0:0.45", help="time range 'a:b' in seconds")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    plot_lip_opening(args.corpus, args.out / "synth_lip_opening.png",
                     [x for x in args.speakers.split(",") if x],
                     args.sentence)
    a, b = (float(x) for x in args.strip_word.split(":"))
    render_strip(args.corpus, args.out / "synth_frames.png", args.strip, a, b)
    print(json.dumps(seal_report(args.corpus), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
