"""The export plan: what one export writes (:class:`ExportPlan`), the one writer of all of it
(:func:`write_exports`, shared by ``memorytalker export`` and the studio's export dialogs, the
comparison's too), the command line that does the same (:func:`export_command`, its panes
:class:`Pane` / :func:`parse_pane`) and the command's implementation (:func:`run_export`).

The outputs are the writers' of :mod:`memorytalker.media.video` (mp4, PNG frames),
:mod:`memorytalker.media.writers` (``.npy``, OBJ/PLY, ``.npz``), :mod:`memorytalker.media.arkit`
(ARKit curves), :mod:`memorytalker.media.gltf` (``.glb``) and the ``run.json`` of
:mod:`memorytalker.media.provenance`; every destination and what the mesh must allow for each
are checked before any work, and one export's outputs are written as one set (all of them, or
none). The command's arguments are :mod:`memorytalker.commands.export`'s.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import shlex
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from memorytalker.errors import ExportError, MemoryTalkerError
from memorytalker.media import gltf, render
from memorytalker.media.arkit import arkit_face_for, arkit_format, export_arkit, parse_timecode, timecode_rate
from memorytalker.media.audio import load_audio, source_audio
from memorytalker.media.face import bundled_face_for
from memorytalker.media.provenance import pane_record, run_record, write_run_json
from memorytalker.media.video import VIDEO_SUFFIXES, check_pane_side, export_png_sequence, export_video
from memorytalker.media.writers import export_internals_npz, export_meshes, export_vertices_npy
from memorytalker.model.decode_options import add_decode_arguments, decode_argv, decode_options
from memorytalker.model.inference import implausible_motion
from memorytalker.model.vertex_track import vertex_frames
from memorytalker.utils.files import check_not_an_input, check_output_path, output_set
from memorytalker.utils.progress import NullProgress, Progress, TqdmProgress

if TYPE_CHECKING:  # pragma: no cover
    from memorytalker.media.provenance import OverridesLike
    from memorytalker.model.clip import MotionClip
    from memorytalker.model.inference import Engine, InferenceResult, Overrides

log = logging.getLogger(__name__)

__all__ = ["ExportPlan", "Pane", "parse_pane", "export_command", "shell_join", "clip_label",
           "write_exports", "run_export"]


@dataclasses.dataclass(frozen=True)
class ExportPlan:
    """What one export writes and how it renders: the ``memorytalker export`` options
    (besides the audio and the decode options) as one value, shared by the CLI and the
    studio's export dialog, which shows :func:`export_command` of it.

    ``video`` (.mp4/.mov/.mkv), ``npy`` (FaceFormer (T, 3V) vertices), ``npz`` (internals),
    ``arkit`` (52 ARKit curves: .csv in Live Link Face's layout or .json with the fit error),
    ``glb`` (glTF 2.0, audio as a .wav beside it) and ``run_json`` are files;
    ``png_dir``/``obj_dir``/``ply_dir`` folders of one file per frame. ``run_json`` None:
    beside the first output. ``width`` x ``height``: pixels per pane. ``arkit_smoothness``:
    the ARKit solve's temporal smoothness (ARKit and glTF); ``glb_basis``: the glTF morph
    targets ("auto", "arkit" or "pca").
    """

    video: Path | None = None
    png_dir: Path | None = None
    npy: Path | None = None
    obj_dir: Path | None = None
    ply_dir: Path | None = None
    npz: Path | None = None
    arkit: Path | None = None
    glb: Path | None = None
    run_json: Path | None = None
    width: int = 720
    height: int = 640
    camera: str = "front"
    labels: bool = False
    internals: bool = False
    displacement: bool = False
    flat: bool = False
    arkit_smoothness: float = 0.0
    glb_basis: str = "auto"
    arkit_timecode_start: str | None = None

    FILES = ("video", "npy", "npz", "arkit", "glb", "run_json")
    FOLDERS = ("png_dir", "obj_dir", "ply_dir")
    #: the order :func:`write_exports` writes them (the run.json goes beside the first)
    WRITE_ORDER = ("video", "png_dir", "npy", "npz", "obj_dir", "ply_dir", "arkit", "glb")

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ExportPlan:
        """The plan of parsed ``export`` arguments (``-o`` picks its format by suffix)."""
        out: Path | None = args.output
        kw: dict[str, Any] = {k: getattr(args, k) for k in ("png_dir", "npy", "obj_dir", "ply_dir",
                                                             "npz", "arkit", "glb", "run_json")}
        if out is not None:
            sfx = out.suffix.lower()
            if sfx in VIDEO_SUFFIXES:
                kw["video"] = out
            elif sfx in (".npy", ".npz", ".glb"):
                key = sfx[1:]
                if kw[key] is not None and Path(kw[key]) != out:
                    raise ExportError(f"two {sfx} outputs: -o {out} and --{key} {kw[key]}; "
                                      f"give the {sfx} file once")
                kw[key] = out
            elif sfx == "":
                if kw["png_dir"] is not None and Path(kw["png_dir"]) != Path(out):
                    raise ExportError("give the PNG folder once (-o DIR or --png-dir DIR)")
                kw["png_dir"] = out
            else:
                raise ExportError(f"cannot tell the format of {out} from its suffix {sfx!r}: use "
                                  f"{', '.join(VIDEO_SUFFIXES)}, .npy, .npz, .glb or a folder")
        return cls(**kw, width=int(args.width), height=int(args.height), camera=args.camera,
                   labels=bool(args.labels), internals=bool(args.internals),
                   displacement=bool(args.displacement), flat=bool(args.flat),
                   arkit_smoothness=float(args.arkit_smoothness), glb_basis=str(args.glb_basis),
                   arkit_timecode_start=getattr(args, "arkit_timecode_start", None))

    @property
    def renders(self) -> bool:
        """True when the plan draws frames (video or PNG)."""
        return self.video is not None or self.png_dir is not None

    def check(self) -> None:
        """Raise ExportError before any work: nothing to write, an output whose folder is
        missing or takes no file (or that is a file where a folder is wanted, and vice
        versa), one file given for two outputs, a pane size out of range."""
        if not any(getattr(self, k) is not None for k in self.FILES[:-1] + self.FOLDERS):
            raise ExportError("nothing to export: give -o OUT.mp4 (or .npy/.npz/.glb/folder) or one "
                              "of --png-dir/--npy/--obj-dir/--ply-dir/--npz/--glb/--arkit")
        if self.video is not None and self.video.suffix.lower() not in VIDEO_SUFFIXES:
            raise ExportError(f"video output {self.video} must end in one of "
                              f"{', '.join(VIDEO_SUFFIXES)}")
        if self.glb is not None and Path(self.glb).suffix.lower() != ".glb":
            raise ExportError(f"{self.glb}: a glTF binary must end in .glb")
        if self.arkit is not None:
            arkit_format(self.arkit)
        if self.arkit_timecode_start is not None:
            if self.arkit is None or arkit_format(self.arkit) != "csv":
                raise ExportError("--arkit-timecode-start sets the timecode of a Live Link Face "
                                  ".csv: give --arkit OUT.csv")
            parse_timecode(self.arkit_timecode_start, 60)    # the clip's rate: write_exports
        if not (np.isfinite(self.arkit_smoothness) and self.arkit_smoothness >= 0):
            raise ExportError(f"--arkit-smoothness must be a number >= 0, got {self.arkit_smoothness}")
        if self.renders:
            check_pane_side(self.width, "width")
            check_pane_side(self.height, "height")
        if self.glb_basis not in ("auto", "arkit", "pca"):
            raise ExportError(f"--glb-basis must be auto, arkit or pca, got {self.glb_basis!r}")
        files: set[Path] = set()
        for k in self.FILES + self.FOLDERS:   # frame folders may be shared (.png, .obj, .ply)
            p = getattr(self, k)
            if p is None:
                continue
            is_dir = k in self.FOLDERS
            check_output_path(p, is_dir=is_dir)
            key = Path(p).expanduser().resolve()
            if not is_dir and key in files:
                raise ExportError(f"{p} is given for two outputs; each file needs its own path")
            files.add(key)
        if self.run_json is None:          # the sidecar beside the first output
            first = next(getattr(self, k) for k in self.WRITE_ORDER if getattr(self, k) is not None)
            try:
                check_output_path(self.run_json_path([first]))
            except ExportError as err:
                raise ExportError(f"{err} (the run.json beside {first}; give --run-json)") from None

    def check_mesh(self, n_vertices: int, triangles: np.ndarray | None) -> None:
        """Raise ExportError before anything is written when a mesh of ``n_vertices`` (with
        ``triangles`` (F, 3), or None) cannot give one of the outputs: frames, meshes and
        glTF need the triangles, ARKit curves (and a glTF of the ARKit basis) the bundled
        head's ARKit basis."""
        needs = [flag for key, flag in (("video", "video"), ("png_dir", "PNG frames"),
                                        ("obj_dir", "OBJ meshes"), ("ply_dir", "PLY meshes"),
                                        ("glb", "glTF")) if getattr(self, key) is not None]
        if needs and triangles is None:
            raise ExportError(f"{', '.join(needs)} need(s) the mesh triangles, but the checkpoint "
                              "has none and the bundled face asset does not match its "
                              f"{n_vertices} vertices; nothing was written")
        arkit = arkit_face_for(n_vertices) is not None
        if self.arkit is not None and not arkit:
            raise ExportError(f"{self.arkit}: the mesh has {n_vertices} vertices and no ARKit basis "
                              "(only meshes with the bundled head's topology do): export a .glb "
                              "instead; nothing was written")
        if self.glb is not None and self.glb_basis == "arkit" and not arkit:
            raise ExportError(f"{self.glb}: the mesh ({n_vertices} vertices) has no ARKit basis; "
                              "use --glb-basis pca (or auto); nothing was written")

    def render_options(self) -> dict[str, Any]:
        """Keyword options of :func:`export_video` / :func:`export_png_sequence`."""
        return dict(width=self.width, height=self.height, camera=self.camera,
                    internals_strip=self.internals, scalars=self.displacement,
                    shading="flat" if self.flat else "smooth")

    def run_json_path(self, written: Sequence[str | os.PathLike]) -> Path:
        if self.run_json is not None:
            return Path(self.run_json)
        base = Path(written[0])
        return base.with_name(base.name + ".run.json") if base.suffix == "" else \
            base.with_suffix(".run.json")


_PLAN_FLAGS = (("png_dir", "--png-dir"), ("npy", "--npy"), ("obj_dir", "--obj-dir"),
               ("ply_dir", "--ply-dir"), ("npz", "--npz"), ("arkit", "--arkit"), ("glb", "--glb"),
               ("run_json", "--run-json"))


@dataclasses.dataclass(frozen=True)
class Pane:
    """One pane of a side-by-side export as the command line gives it: ``audio`` (a file)
    decoded with ``options`` (:class:`~memorytalker.model.decode_options.DecodeOptions`:
    checkpoint, template, overrides), labelled ``name`` (None: :func:`clip_label`)."""

    audio: Path
    options: Any
    name: str | None = None

    def argv(self) -> list[str]:
        """``AUDIO [decode options] [--name LABEL]``: what ``--pane`` takes (quoted as one)."""
        return [str(self.audio), *decode_argv(self.options)] + (["--name", self.name] if self.name else [])

    @property
    def label(self) -> str:
        return self.name if self.name else clip_label(self.audio, self.options.overrides)


class _PaneArgumentParser(argparse.ArgumentParser):
    """The parser of one ``--pane`` value: an error is an ExportError, not an exit."""

    def error(self, message: str):  # argparse's documented hook
        raise ExportError(message)


def parse_pane(spec: str) -> Pane:
    """The :class:`Pane` of one ``--pane 'AUDIO [OPTIONS]'`` value (shell quoting inside;
    the options of :func:`~memorytalker.model.decode_options.add_decode_arguments` without
    ``--device``, and ``--name``). Raises a MemoryTalkerError naming the value and the problem
    (no audio, an unknown option, a bad or repeated slot override)."""
    parser = _PaneArgumentParser(prog="--pane", add_help=False)
    parser.add_argument("audio", type=Path)
    add_decode_arguments(parser, device=False)
    parser.add_argument("--name", default=None)
    try:
        args = parser.parse_args(shlex.split(spec))
        return Pane(args.audio, decode_options(args), args.name)
    except ValueError as err:                  # shlex: an unclosed quote
        raise ExportError(f"--pane {spec!r}: {err}") from None
    except MemoryTalkerError as err:
        raise ExportError(f"--pane {spec!r}: {err}") from None


def export_command(plan: ExportPlan, audio: str | os.PathLike, options: Any,
                   compare: Sequence[str | os.PathLike] = (), *, panes: Sequence[Pane] = (),
                   sound: int = 1, name: str | None = None) -> list[str]:
    """The ``memorytalker export`` command line (argv, first item ``memorytalker``) that
    writes what ``plan`` writes for ``audio`` (+ ``compare`` clips side by side, decoded the
    same way, then ``panes`` with their own options) with the
    :class:`~memorytalker.model.decode_options.DecodeOptions` ``options`` (checkpoint,
    template, overrides); ``sound``: the pane (1-based, 0: none) whose audio is the sound
    track; ``name``: the first pane's label. :func:`shell_join` it to show it; parsing it
    back gives the same plan, options and panes."""
    cmd = ["memorytalker", "export", str(audio)]
    if plan.video is not None:
        cmd += ["-o", str(plan.video)]
    for key, flag in _PLAN_FLAGS:
        if getattr(plan, key) is not None:
            cmd += [flag, str(getattr(plan, key))]
    if compare:
        cmd += ["--compare", *[str(c) for c in compare]]
    cmd += decode_argv(options)
    if name:
        cmd += ["--name", str(name)]
    for pane in panes:
        cmd += ["--pane", shlex.join(pane.argv())]
    if sound != 1:
        cmd += ["--sound", str(int(sound))]
    if (plan.arkit is not None or plan.glb is not None) and plan.arkit_smoothness:
        cmd += ["--arkit-smoothness", repr(float(plan.arkit_smoothness))]
    if plan.arkit_timecode_start is not None:
        cmd += ["--arkit-timecode-start", plan.arkit_timecode_start]
    if plan.glb is not None and plan.glb_basis != "auto":
        cmd += ["--glb-basis", plan.glb_basis]
    if plan.renders:
        cmd += ["--width", str(plan.width), "--height", str(plan.height), "--camera", plan.camera]
        cmd += [flag for flag, on in (("--labels", plan.labels), ("--internals", plan.internals),
                                      ("--displacement", plan.displacement), ("--flat", plan.flat))
                if on]
    return cmd


def shell_join(argv: Sequence[str]) -> str:
    """``argv`` as one shell command line (what ``shlex.split`` reads back): like
    ``shlex.join``, but an argument holding single quotes and nothing else the shell expands
    in double quotes (a ``--pane`` with a quoted ``--name``) is written in double quotes,
    which reads better than ``'"'"'``."""
    out = []
    for a in map(str, argv):
        quoted = shlex.quote(a)
        if quoted != a and "'" in a and not any(c in a for c in '"\\$`!'):
            quoted = f'"{a}"'
        out.append(quoted)
    return " ".join(out)


def clip_label(audio: str | os.PathLike, overrides: Overrides | None) -> str:
    """The label of a clip's pane: the audio's stem, plus "generic" or "style xS"."""
    parts = [Path(audio).stem]
    if overrides is not None and overrides.generic:
        parts.append("generic")
    elif overrides is not None and overrides.style_scale is not None:
        parts.append(f"style x{overrides.style_scale:g}")
    return "  ".join(parts)


def _engine_triangles(engine: Engine | None, n_vertices: int) -> np.ndarray | None:
    tri = getattr(engine, "triangles", None)
    if tri is not None:
        return np.asarray(tri)
    asset = bundled_face_for(n_vertices)  # the checkpoint has no triangles: the asset's
    return None if asset is None else np.asarray(asset.triangles)


@output_set()        # each call: its outputs as one set
def write_exports(plan: ExportPlan, results: Sequence[MotionClip], *, engine: Engine | None,
                  audio_paths: Sequence[str | os.PathLike | None], audio: np.ndarray | None,
                  overrides: OverridesLike, template_path: str | os.PathLike | None = None,
                  labels: Sequence[str] | None = None, command: str = "export",
                  progress_factory: Callable[[], Progress] | None = None,
                  triangles: np.ndarray | list[np.ndarray | None] | None = None,
                  panes: Sequence[Mapping[str, Any]] | None = None,
                  sound_path: str | os.PathLike | None = None, **extra: Any) -> list[Path]:
    """Write everything ``plan`` asks for from already decoded ``results`` (1-4 clips; files
    other than video/PNG take the first): the one writer of ``memorytalker export`` and the
    studio's export dialogs. ``audio`` ((N,) float32 16 kHz) is the sound track the model
    heard; ``sound_path`` the file it came from, whose own sound (rate, channels) the video
    and the .wav beside a .glb carry when it holds that clip
    (:func:`~memorytalker.media.audio.source_audio`; else ``audio`` is used); ``labels``
    the pane labels (when ``plan.labels``); ``triangles`` (F, 3) default to the engine's (or
    the bundled face's), or a list with one per clip (side by side, each clip on its own
    mesh); ``panes``: a :func:`pane_record` per clip of a side-by-side export.
    Returns the written paths, the run.json last (its ``extra`` gets ``command``, the plan's
    render options, ``panes`` and ``extra``). The outputs are written as one set
    (:func:`~memorytalker.utils.files.output_set`): all of them, or (an error) none; what the
    mesh must allow for each (:meth:`ExportPlan.check_mesh`) is checked before any is made."""
    make_progress = progress_factory or NullProgress
    plan.check()
    first = results[0]
    if plan.arkit_timecode_start is not None:         # its frames at the clip's rate
        parse_timecode(plan.arkit_timecode_start, timecode_rate(float(first.fps)))
    source = source_audio(sound_path, audio) if (plan.video is not None or plan.glb is not None) \
        else None
    track_audio = {"audio_path": source} if source is not None else {"audio": audio}
    n_v = int(vertex_frames(first).shape[1])
    if triangles is None:
        triangles = _engine_triangles(engine, n_v)
    # the files that take the first clip
    first_tri = triangles[0] if isinstance(triangles, (list, tuple)) else triangles
    plan.check_mesh(n_v, first_tri)          # every output feasible before any is written
    opts = plan.render_options()
    if plan.internals:
        opts["slot_labels"] = getattr(engine, "slot_labels", None)
    shown = list(labels) if plan.labels and labels else None
    written: list[Path] = []

    def need_triangles(what: str, tri: Any = first_tri) -> Any:
        if tri is None or (isinstance(tri, (list, tuple)) and any(t is None for t in tri)):
            raise ExportError(f"{what} needs the mesh triangles, but the checkpoint has none "
                              "and the bundled face asset does not match its vertex count")
        return tri

    if plan.video is not None:
        written.append(export_video(list(results), plan.video, need_triangles("video export", triangles),
                                    **track_audio, labels=shown, progress=make_progress(), **opts))
    if plan.png_dir is not None:
        written.append(export_png_sequence(list(results), plan.png_dir, need_triangles("PNG export", triangles),
                                           labels=shown, progress=make_progress(), **opts))
    if plan.npy is not None:
        written.append(export_vertices_npy(first, plan.npy))
    if plan.npz is not None:
        # a clip without internals (a ground truth) is refused there
        written.append(export_internals_npz(cast("InferenceResult", first), plan.npz,
                                            slot_labels=getattr(engine, "slot_labels", None)))
    for folder, fmt in ((plan.obj_dir, "obj"), (plan.ply_dir, "ply")):
        if folder is not None:
            written.append(export_meshes(first, folder, fmt, need_triangles(f"{fmt.upper()} export"),
                                         progress=make_progress()))
    fits: dict[str, Any] = {}
    fit = None
    if plan.arkit is not None:
        track = audio_paths[0] if audio_paths and audio_paths[0] is not None else None
        fit = export_arkit(first, plan.arkit, smoothness=plan.arkit_smoothness,
                           timecode_start=plan.arkit_timecode_start,
                           track_path=None if track is None or not Path(track).is_file()
                           else Path(track).resolve())
        fits["arkit"] = {"path": str(plan.arkit), **fit.report()}
        written.append(Path(plan.arkit))
    if plan.glb is not None:
        first_audio = audio_paths[0] if audio_paths else None
        report = gltf.export_glb(first, plan.glb, need_triangles("glTF export"), **track_audio,
                                 basis=plan.glb_basis, smoothness=plan.arkit_smoothness, fit=fit,
                                 extras={"audio": None if first_audio is None else str(first_audio),
                                         "checkpoint_sha256": getattr(engine, "checkpoint_sha256", None)})
        fits["glb"] = {"path": str(report.path), "audio": str(report.audio_path), "basis": report.kind,
                       "targets": report.n_targets, "keyframes": report.n_keyframes,
                       "error_mm": dict(report.error_mm)}
        written.append(Path(report.path))
        if report.audio_path is not None:          # its sound, beside it
            written.append(Path(report.audio_path))
    run_json = plan.run_json_path(written)
    written.append(write_run_json(run_json, **run_record(
        engine=engine, audio_paths=list(audio_paths), overrides=overrides, fps=float(first.fps),
        command=command, outputs=written, template_path=template_path, camera=plan.camera,
        width=plan.width, height=plan.height, labels=plan.labels, internals=plan.internals,
        displacement=plan.displacement, n_frames=[int(r.n_frames) for r in results], **fits,
        **({"panes": [dict(p) for p in panes]} if panes else {}), **extra)))
    log.info("exported %s", ", ".join(str(w) for w in written))
    return written


def run_export(args: argparse.Namespace,
               engine_factory: Callable[[Path | None], Any] | None = None, *,
               progress_factory: Callable[[], Progress] | None = None) -> int:
    """Run ``memorytalker export`` with parsed ``args``; returns the exit status (0).

    ``engine_factory(checkpoint_path_or_None)`` returns an :class:`memorytalker.model.inference.
    Engine` (default ``Engine.from_checkpoint``, checked against the overrides; one per
    checkpoint); the command's ``--template`` and overrides apply to its audio and the
    ``--compare`` clips, each ``--pane`` has its own; every output path is checked before the
    model runs. Raises MemoryTalkerError subclasses for bad input (the CLI prints them, exit 2).
    """
    plan = ExportPlan.from_args(args)
    options = decode_options(args)
    panes = ([Pane(Path(args.audio), options, args.name)] + [Pane(Path(a), options) for a in args.compare]
             + [parse_pane(spec) for spec in args.pane])
    if len(panes) > 4:
        raise ExportError(f"at most 4 clips side by side, got {len(panes)}")
    if not 0 <= args.sound <= len(panes):
        raise ExportError(f"--sound {args.sound}: give a pane from 1 to {len(panes)} (0: no sound)")
    plan.check()                      # every destination before the (slow) inference
    check_not_an_input([getattr(plan, k) for k in plan.FILES],
                       {"an audio clip": [p.audio for p in panes],
                        "the checkpoint": [p.options.checkpoint for p in panes],
                        "the template": [p.options.template for p in panes]})
    if plan.renders:
        # probe off-screen GL (a subprocess, ~1 s) and import pyvista while the model runs
        def warm_up() -> None:
            if render.offscreen_available():
                import pyvista.plotting  # noqa: F401  (~1 s of imports, off the critical path)

        warm = threading.Thread(target=warm_up, name="gl-probe", daemon=True)
        warm.start()
    else:
        warm = None
    engines: dict[str | None, Any] = {}

    def engine_for(pane: Pane) -> Any:
        ckpt = pane.options.checkpoint
        key = None if ckpt is None else str(ckpt)
        if key not in engines:
            engines[key] = pane.options.load_engine() if engine_factory is None else engine_factory(ckpt)
        engine = engines[key]
        engine.check_overrides(pane.options.overrides)
        return engine

    used = [engine_for(p) for p in panes]     # each pane on its own model's mesh
    n_v = int(used[0].config.n_vertices)
    plan.check_mesh(n_v, _engine_triangles(used[0], n_v))   # before the (slow) inference
    templates = [p.options.load_template(e) for p, e in zip(panes, used, strict=True)]
    waves: dict[Path, np.ndarray] = {}
    results = []
    for pane, engine, template in zip(panes, used, templates, strict=False):
        if pane.audio not in waves:
            waves[pane.audio] = load_audio(pane.audio)
        log.info("inferring %s", pane.audio)
        results.append(engine.infer(waves[pane.audio], pane.options.overrides, template=template))
        warning = implausible_motion(results[-1])
        if warning:
            log.warning("%s: %s", pane.audio, warning)
    if warm is not None:  # a fast model finishes first: rendering must not see a half-imported pyvista
        warm.join()
    sound = panes[args.sound - 1] if args.sound else None
    records = [pane_record(name=p.label, kind="decoded", engine=e, audio_path=p.audio,
                           overrides=p.options.overrides, template_path=p.options.template)
               for p, e in zip(panes, used, strict=True)] if len(panes) > 1 else None
    meshes = [_engine_triangles(e, int(e.config.n_vertices)) for e in used]
    write_exports(plan, results, engine=used[0], audio_paths=[p.audio for p in panes],
                  triangles=meshes if len(panes) > 1 else meshes[0],
                  audio=None if sound is None else waves[sound.audio], overrides=options.overrides,
                  template_path=options.template, labels=[p.label for p in panes], command="export",
                  progress_factory=progress_factory or (lambda: TqdmProgress()), panes=records,
                  sound_path=None if sound is None else sound.audio,
                  sound=None if sound is None else str(sound.audio))
    return 0
