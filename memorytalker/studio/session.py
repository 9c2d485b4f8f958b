"""The Qt-free session model of MemoryTalker Studio: clip loading and decoding over a transport.

A :class:`Session` holds everything the debugger shows: the
:class:`~memorytalker.model.inference.Engine`, the audio clip (``audio`` (N,) float32 at 16 kHz),
the neutral ``template`` it decodes onto ((V, 3) metres; None = the checkpoint's), the cached
:class:`~memorytalker.model.inference.ClipFeatures`, the
:class:`~memorytalker.model.inference.Overrides` and the current
:class:`~memorytalker.model.inference.InferenceResult`. The playhead and playback commands come
from its base :class:`~memorytalker.studio.transport.Transport`. Every user command is one
method; widgets observe it through :meth:`Session.subscribe`.

Heavy work (loading audio, a checkpoint, a template, ``Engine.encode``/``decode``) goes through
a runner (:mod:`memorytalker.studio.jobs`), so this module never imports Qt. Each kind of job is
a :class:`~memorytalker.studio.jobs.LatestJob`: the latest request wins, a superseded job's
result is dropped, and override decodes coalesce (at most one runs; only the latest requested
overrides are applied). The engine is never changed by a job: the template lives in the
session and is passed to every ``Engine.decode``.

Events (``subscribe(name, callback)``; callbacks get the listed argument), besides the
transport's (``frame``, ``playing``, ``loop``, ``speed``, ``offset``, ``mode``, ``status``):

============  ===========================================================================
``engine``    the Engine (a checkpoint was loaded)
``template``  the template path (or None)
``audio``     the audio path
``result``    the new InferenceResult
``overrides`` the new Overrides
``reference`` the result of the same clip and template with no overrides (what the model
              predicts), for "override vs predicted" views; the current result itself when
              there are no overrides
``slot``      the selected memory slot (int): the Style panel and the slot inspector show it
``busy``      (busy: bool, label: str)
``error``     the user-facing message (str); nothing loaded before is lost
============  ===========================================================================
"""

from __future__ import annotations

import logging
import time
import traceback
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from memorytalker.errors import MemoryTalkerError, TemplateError
from memorytalker.media.audio import SAMPLE_RATE, AudioFileInfo, load_audio, probe_audio, validate_waveform
from memorytalker.media.face import load_template_file
from memorytalker.model.inference import ClipFeatures, Engine, InferenceResult, Overrides, implausible_motion
from memorytalker.model.release_import import import_release_cached
from memorytalker.studio.clock import Clock
from memorytalker.studio.jobs import LatestJob, Runner, SyncRunner
from memorytalker.studio.transport import TRANSPORT_EVENTS, Transport

log = logging.getLogger(__name__)

__all__ = ["Session", "EVENTS"]

PREFETCH_CHUNKS = 3      # chunks computed ahead of the playhead (6 s at 2 s per chunk)

#: (N,) float32 audio at 16 kHz, a (V, 3) float32 template in metres.
Audio = npt.NDArray[np.float32]
Template = npt.NDArray[np.float32]
#: One step of a clip's encoding: its features so far and their decode.
Step = tuple[ClipFeatures, InferenceResult]
#: What opening a checkpoint reports and returns: (engine, features, result, template) of the
#: clip (features and result None without a clip).
_Opened = tuple[Engine, ClipFeatures | None, InferenceResult | None, Template | None]
#: What opening an audio file reports and returns: (audio, features, result).
_Loaded = tuple[Audio, ClipFeatures | None, InferenceResult | None]

EVENTS = ("engine", "template", "audio", "result", "overrides", "reference", "slot", "busy",
          "error") + TRANSPORT_EVENTS


class Session(Transport):
    """The state and commands of one debugging session (see the module docstring).

    Args:
        runner: where loading/encoding/decoding runs (default :class:`SyncRunner`).
        clock: playback clock; default: the audio device, or a silent timer.
        engine: an already loaded Engine (optional).
    """

    EVENT_NAMES = EVENTS

    def __init__(self, runner: Runner | None = None, clock: Clock | None = None,
                 engine: Engine | None = None) -> None:
        super().__init__(clock)
        self.runner: Runner = runner or SyncRunner()
        self.engine: Engine | None = engine
        self.audio: Audio | None = None               # (N,) float32 at 16 kHz
        self.audio_path: Path | None = None
        self.audio_info: AudioFileInfo | None = None  # of the file (None: unknown)
        self.template: Template | None = None         # (V, 3) decoded onto; None: the engine's
        self.template_path: Path | None = None
        self.features: ClipFeatures | None = None     # of the current clip
        self.overrides = Overrides()
        self.result: InferenceResult | None = None
        self.reference: InferenceResult | None = None   # the same clip with no overrides
        # (features, template) the reference was decoded from
        self._reference_key: tuple[ClipFeatures | None, Template | None] | None = None
        self.slot = 0                                 # the selected memory slot
        self.motion_warning: str | None = None        # implausible_motion() of the result
        # (engine, features) the motion was checked on
        self._motion_key: tuple[Engine | None, ClipFeatures | None] = (None, None)
        self.last_error: str | None = None
        self.device: str | None = None                 # where engines load: "cpu" (None) | "cuda"
        self.timings: dict[str, float] = {}
        self._busy = 0
        self._checkpoint_job = LatestJob(self.runner)
        self._audio_job = LatestJob(self.runner)
        self._encode_job = LatestJob(self.runner)
        self._template_job = LatestJob(self.runner)
        self._decode_job = LatestJob(self.runner, coalesce=True)
        self._reference_job = LatestJob(self.runner)
        self._prefetch_job = LatestJob(self.runner, coalesce=True)

    # -- derived -----------------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return self.result.n_frames if self.result is not None else 0

    @property
    def fps(self) -> float:
        if self.result is not None:
            return float(self.result.fps)
        if self.engine is not None:
            return float(self.engine.config.fps)
        return 30.0

    @property
    def decode_pending(self) -> bool:
        """True while an override decode is running or queued."""
        return self._decode_job.busy

    @property
    def encode_pending(self) -> bool:
        """True while a clip (or checkpoint) is still being loaded or encoded; with a long
        clip ``result`` then holds its first frames (``features.total_frames`` in all)."""
        return self._audio_job.busy or self._encode_job.busy or self._checkpoint_job.busy

    # -- the frames near the playhead ----------------------------------------------------------
    def _set_frame(self, frame: int, force: bool = False) -> None:
        super()._set_frame(frame, force)
        self._prefetch()

    def _prefetch(self) -> None:
        """Keep the vertices at and ahead of the playhead computed, in a worker: a result's
        vertices are made chunk by chunk when first read (``model.vertex_track``), and the
        3D view should not have to wait for them."""
        track: Any = getattr(self.result, "vertices", None)   # a VertexTrack, or frames made already
        if not hasattr(track, "prefetch"):
            return
        frame = self.frame
        ahead = min(frame + track.chunk_frames, track.n_frames - 1)
        if track.is_cached(frame) and track.is_cached(ahead):
            return
        self._prefetch_job.submit(lambda: track.prefetch(frame, ahead=PREFETCH_CHUNKS), lambda n: None,
                                  lambda err: self._fail(err, "computing the frames"),
                                  label="prefetch")

    def status_text(self) -> str:
        """One line for the status bar: model, backbone, timings."""
        parts = []
        if self.engine is None:
            parts.append("no model")
        else:
            e = self.engine
            name = Path(e.checkpoint_path).name if e.checkpoint_path else "model"
            parts.append(f"{name} ({e.config.backbone.name}, {e.config.n_slots} slots, "
                         f"{e.config.n_vertices} vertices)")
        if self.audio is not None:
            fmt = f", {self.audio_info.describe()}" if self.audio_info is not None else ""
            parts.append(f"{self.audio_path.name if self.audio_path else 'audio'} "
                         f"{self.audio.size / SAMPLE_RATE:.2f} s{fmt}")
        t = dict(self.timings)
        if t:
            parts.append("  ".join(f"{k} {v * 1000:.0f} ms" for k, v in t.items()))
        parts.append(f"clock: {self.clock.name}")
        return " | ".join(parts)

    # -- jobs, busy and errors ---------------------------------------------------------------
    def _submit(self, job: LatestJob, label: str, fn: Callable[..., Any],
                done: Callable[[Any], None], what: str, *, progressive: bool = False) -> None:
        """Run ``fn`` as the latest job of its kind; ``busy`` while it runs, ``error`` on failure.

        ``progressive``: ``fn(report)`` may report partial values (a long clip's first frames)
        before it returns; each goes to ``done`` like the final one."""
        self._set_busy(+1, label)
        job.submit(fn, done, lambda err: self._fail(err, what), label=label,
                   on_settled=lambda: self._set_busy(-1), on_progress=done if progressive else None)

    @staticmethod
    def _encode_steps(engine: Engine, wav: Audio, template: Template | None, overrides: Overrides,
                      report: Callable[[Step], bool], at_frame: int = 0) -> Step | None:
        """Worker side of every clip load: ``Engine.encode_progressive`` + ``decode`` of each
        step (the chunk of ``at_frame`` computed). Reports ``(feats, result)`` of the first
        frames while the rest encodes; returns the whole clip's, or None when superseded."""
        for feats in engine.encode_progressive(wav):
            result = engine.decode(feats, overrides, template=template,
                                   at_frame=min(int(at_frame), feats.n_frames - 1))
            if feats.complete:
                return feats, result
            if not report((feats, result)):
                return None
        return None

    def _set_busy(self, delta: int, label: str = "") -> None:
        self._busy = max(0, self._busy + delta)
        self.emit("busy", (self._busy > 0, label))

    def report(self, err: BaseException, what: str) -> None:
        """Emit ``error`` for a failure of ``what`` outside the session's own jobs (live mode)."""
        self._fail(err, what)

    def _fail(self, err: BaseException, what: str) -> None:
        if isinstance(err, MemoryTalkerError):
            msg = str(err)
            log.warning("%s failed: %s", what, msg)
        else:
            msg = f"{what} failed with an internal error: {type(err).__name__}: {err}"
            log.error("%s failed:\n%s", what, "".join(traceback.format_exception(err)))
        self.last_error = msg
        self.emit("error", msg)

    # -- clip loading ------------------------------------------------------------------------
    def open_checkpoint(self, path: str | Path | None) -> None:
        """Load a checkpoint (None: the bundled default) and its backbone; re-run the current
        clip with it. A custom template stays when it fits the new model's vertex count (else
        the checkpoint's is used); slot overrides the new model does not have are dropped.
        Both say so in a ``status`` message. On failure emits ``error`` and keeps the previous
        engine."""
        self._open_engine(lambda: Engine.from_checkpoint(path, device=self.device),
                          f"loading checkpoint {path or 'default'}")

    def import_release(self, path: str | Path, *, dataset: str, template: str | Path,
                       stage: str = "auto", hubert_config: str | Path | None = None) -> None:
        """Open a checkpoint of the authors' release code (``.pth``): converted in the worker by
        :func:`memorytalker.model.release_import.import_release` into the import cache
        (:func:`memorytalker.paths.imported_checkpoint`, reused when the same file, dataset,
        template and options come again), then opened like any checkpoint. Errors (a
        misfitting file, template or dataset) are emitted as ``error``; nothing changes."""
        def make() -> Engine:
            out = import_release_cached(path, dataset=dataset, template=template, stage=stage,
                                        hubert_config=hubert_config)
            return Engine.from_checkpoint(out, device=self.device)

        self._open_engine(make, f"importing release checkpoint {Path(path).name}")

    def _open_engine(self, make: Callable[[], Engine], what: str) -> None:
        """Run ``make() -> Engine`` in the worker, then swap it in (see :meth:`open_checkpoint`)."""
        wav, overrides, frame = self.audio, self.overrides, self.frame
        template, template_path = self.template, self.template_path

        def job(report: Callable[[_Opened], bool]) -> _Opened | None:
            engine = make()
            _ = engine.backbone          # load + check the backbone now, not at first play
            tpl = template               # a custom template stays when the mesh fits
            if tpl is not None and tpl.shape != (engine.config.n_vertices, 3):
                tpl = None
            if wav is None:
                return engine, None, None, tpl
            fitted = overrides.fitted(engine.config.n_slots)[0]
            steps = self._encode_steps(engine, wav, tpl, fitted,
                                       lambda step: report((engine, *step, tpl)), frame)
            return None if steps is None else (engine, *steps, tpl)

        def done(value: _Opened) -> None:
            engine, feats, result, tpl = value
            first = engine is not self.engine      # later steps of a long clip: same engine
            notes = []
            if first:
                self.pause()
                self.engine = engine
                if template is not None and tpl is None:
                    notes.append(f"the template {Path(template_path).name if template_path else ''} "
                                 f"has {len(template)} vertices, this model "
                                 f"{engine.config.n_vertices}: using the checkpoint's template")
                self.template, self.template_path = (tpl, template_path) if tpl is not None else (None, None)
                before = self.overrides            # (the user may have changed them meanwhile)
                self.overrides, dropped = before.fitted(engine.config.n_slots)
                if dropped:
                    notes.append(f"slot override(s) {', '.join(map(str, dropped))} dropped: this "
                                 f"model has slots 0..{engine.config.n_slots - 1}")
                    self.emit("overrides", self.overrides)
                self._decode_job.drop()
                self.features = None
                self.emit("engine", engine)
                self.emit("template", self.template_path)
            if self.audio is not None:
                if result is not None and wav is self.audio:
                    self._encode_job.drop()    # supersedes any pending re-encode
                    self._apply_clip(self.audio, self.audio_path, feats, result, keep_frame=True,
                                     template=tpl)
                elif first:                    # the clip changed while loading
                    self._checkpoint_job.drop()
                    self._reencode()
            if first:
                self.emit("status", "; ".join([f"loaded {engine.checkpoint_path}"] + notes))
                for note in notes:
                    log.warning("%s", note)

        self._submit(self._checkpoint_job, what, job, done, "opening the checkpoint", progressive=True)

    def open_audio(self, path: str | Path) -> None:
        """Load an audio file (any rate/format load_audio reads), encode and decode it.

        On failure emits ``error`` and keeps the previous clip and result."""
        path = Path(path)
        try:            # the header checks (ms) first: a broken file never replaces a pending one
            info = probe_audio(path)          # the file's own format (None: read by librosa)
        except MemoryTalkerError as err:
            self._fail(err, f"opening {path.name}")
            return
        engine, template, overrides = self.engine, self.template, self.overrides

        def job(report: Callable[[_Loaded], bool]) -> _Loaded | None:
            wav = load_audio(path)
            if engine is None:
                return wav, None, None
            steps = self._encode_steps(engine, wav, template, overrides,
                                       lambda step: report((wav, *step)))
            return None if steps is None else (wav, *steps)

        def done(value: _Loaded) -> None:
            wav, feats, result = value
            if wav is self.audio:              # a later step of this clip's encoding
                if engine is self.engine and template is self.template:
                    self._apply_clip(wav, path, feats, result, keep_frame=True, template=template)
                return
            self._encode_job.drop()            # supersedes any pending re-encode
            self.stop()
            self.audio_info = info
            if engine is not self.engine or template is not self.template:
                # the checkpoint or template changed meanwhile: redo with them
                self._audio_job.drop()
                self.audio, self.audio_path = wav, path
                self.features, self.result = None, None
                self.loop_in, self.loop_out = 0, None
                self.emit("audio", path)
                self._reencode()
                return
            self._apply_clip(wav, path, feats, result, keep_frame=False, template=template)
            if engine is None:
                self.emit("status", "audio loaded; open a checkpoint to animate it")

        self._submit(self._audio_job, f"loading {path.name}", job, done, f"opening {path.name}",
                     progressive=True)

    def open_template(self, path: str | Path) -> None:
        """Decode onto another neutral template (.npy/.obj/.ply) from now on; re-decodes the
        clip. On failure (unreadable, wrong vertex count) emits ``error`` and keeps the old one."""
        path = Path(path)
        engine = self.engine
        if engine is None:
            self._fail(TemplateError(f"{path}: open a checkpoint before a template"), "opening the template")
            return
        feats, overrides, frame = self.features, self.overrides, self.frame

        def job() -> tuple[Template, InferenceResult | None]:
            tpl = engine.check_template(load_template_file(path), name=str(path))
            return tpl, (engine.decode(feats, overrides, template=tpl, at_frame=min(frame, feats.n_frames - 1))
                         if feats is not None else None)

        def done(value: tuple[Template, InferenceResult | None]) -> None:
            tpl, result = value
            if engine is not self.engine:
                return
            self.template, self.template_path = tpl, path
            self._decode_job.drop()
            self.emit("template", path)
            if result is not None and feats is self.features:
                self._set_result(result, keep_frame=True)
                if result.overrides != self.overrides:
                    self._request_decode()
            else:
                self._request_decode()
            self.emit("status", f"template {path.name}")

        self._submit(self._template_job, f"loading template {path.name}", job, done,
                     f"opening the template {path.name}")

    def load_wav(self, wav: np.ndarray, name: str = "audio", sr: int = SAMPLE_RATE) -> None:
        """Use in-memory audio (validated like a file) as the clip."""
        try:
            wav = validate_waveform(wav, sr, name=name)
        except MemoryTalkerError as err:
            self._fail(err, name)
            return
        self.stop()
        self.audio, self.audio_path, self.audio_info = wav, Path(name), None
        self.emit("audio", self.audio_path)
        self._reencode()

    def show_window(self, wav: Audio, result: InferenceResult, name: str = "live") -> None:
        """Show a clip made elsewhere, e.g. the last seconds of a live stream (``wav`` (N,)
        float32 16 kHz and its ``result``), with the playhead on its last frame. There are no
        cached features: override decodes do nothing (a live stream applies them itself)."""
        self.pause()
        self._decode_job.drop()
        self.features = None
        self.audio, self.audio_path, self.audio_info = wav, Path(name), None
        self.reference, self._reference_key = None, None    # no prediction apart from it
        self.loop_in, self.loop_out = 0, None
        self.emit("audio", self.audio_path)
        self.result = result
        self.timings = {k: float(v) for k, v in result.timings.items()}
        self.emit("result", result)
        self._set_frame(result.n_frames - 1, force=True)

    def open_take(self, wav: Audio, result: InferenceResult, name: str = "live take") -> None:
        """Make a recorded take the current clip: its audio and the frames that were shown.
        Its features are encoded in the background, so overrides (which then decode the take
        offline), comparisons and the slot inspector work on it as on any clip."""
        self.stop()
        self._apply_clip(wav, Path(name), None, result, keep_frame=False)
        engine = self.engine
        if engine is None:
            return

        def done(feats: ClipFeatures) -> None:
            if engine is self.engine and self.audio is wav:
                self.features = feats

        self._submit(self._encode_job, f"encoding {name}", lambda: engine.encode(wav), done,
                     f"encoding {name}")

    def _reencode(self) -> None:
        engine, wav, template, overrides = self.engine, self.audio, self.template, self.overrides
        if engine is None or wav is None:
            return

        first = [True]

        def done(value: Step) -> None:
            if engine is not self.engine:
                return
            feats, result = value
            self._apply_clip(self.audio, self.audio_path, feats, result, keep_frame=not first[0],
                             template=template)
            first[0] = False

        self._submit(self._encode_job, "encoding",
                     lambda report: self._encode_steps(engine, wav, template, overrides, report),
                     done, "encoding the audio", progressive=True)

    def _apply_clip(self, wav: Audio | None, path: Path | None, feats: ClipFeatures | None,
                    result: InferenceResult | None, keep_frame: bool, template: Template | None = None) -> None:
        """Make ``feats``/``result`` (decoded onto ``template``) the current clip."""
        new_audio = wav is not self.audio
        self.audio, self.audio_path = wav, path
        self.features = feats
        self._decode_job.drop()                # decodes of the previous clip are stale
        if new_audio:
            self.loop_in, self.loop_out = 0, None
            self.emit("audio", path)
        if result is not None:
            self._set_result(result, keep_frame=keep_frame)
        if result is not None and (result.overrides != self.overrides or template is not self.template):
            self._request_decode()   # the overrides or the template changed while loading
        self.last_error = None

    def _set_result(self, result: InferenceResult, keep_frame: bool = True) -> None:
        self.result = result
        self.timings = {k: float(v) for k, v in result.timings.items()}
        self._check_motion(result)
        self.emit("result", result)
        self._update_reference(result)
        self.emit("loop", (self.loop, *self.loop_range))
        frame = min(self.frame, result.n_frames - 1) if keep_frame else 0
        self._set_frame(frame, force=True)

    def _check_motion(self, result: InferenceResult, msg: str | None | Literal[False] = False) -> None:
        """Warn once per clip and checkpoint when the model's motion is implausible (``msg``:
        :func:`~memorytalker.model.inference.implausible_motion` of ``result`` when a worker
        has computed it already; False: compute it here)."""
        if msg is False:
            msg = implausible_motion(result, at_frame=min(self.frame, result.n_frames - 1))
        key = (self.engine, self.features)
        same = all(a is b for a, b in zip(key, self._motion_key, strict=False))
        if msg is not None and (self.motion_warning is None or not same):
            log.warning("%s", msg)
        self.motion_warning, self._motion_key = msg, key

    def _update_reference(self, result: InferenceResult) -> None:
        """Keep :attr:`reference` (this clip and template, no overrides) in step with ``result``."""
        if result.overrides == Overrides():
            self._reference_job.drop()
            self._set_reference(result, (self.features, self.template))
            return
        key = (self.features, self.template)
        if self.reference is not None and self._reference_key is not None \
                and all(a is b for a, b in zip(self._reference_key, key, strict=False)):
            return                                   # still the prediction of this clip
        engine, feats, template = self.engine, self.features, self.template
        if engine is None or feats is None:
            return

        def done(ref_result: InferenceResult) -> None:
            if feats is self.features and template is self.template and engine is self.engine:
                self._set_reference(ref_result, (feats, template))

        self._reference_job.submit(lambda: engine.decode(feats, Overrides(), template=template),
                                   done, lambda err: self._fail(err, "decoding the prediction"),
                                   label="reference")

    def _set_reference(self, result: InferenceResult, key: tuple[ClipFeatures | None, Template | None]) -> None:
        self._reference_key = key
        self.reference = result
        self.emit("reference", result)

    def select_slot(self, slot: int) -> None:
        """Select memory slot ``slot`` (the Style panel and the slot inspector follow)."""
        n = self.engine.config.n_slots if self.engine is not None else None
        slot = int(slot)
        if n is not None and not 0 <= slot < n:
            self._fail(MemoryTalkerError(f"slot {slot} is out of range 0..{n - 1}"), "selecting a slot")
            return
        if slot != self.slot:
            self.slot = slot
            self.emit("slot", slot)

    # -- decoding with the overrides ---------------------------------------------------------
    def set_overrides(self, overrides: Overrides) -> None:
        """Replace all overrides and re-decode (only ``Engine.decode``) in the runner."""
        if overrides == self.overrides:
            return
        self.overrides = overrides
        self.emit("overrides", overrides)
        self._request_decode()

    def set_style_scale(self, scale: float | None) -> None:
        """Override the predicted style scale (None: use the prediction). A value that is not
        a finite number in range emits ``error`` and changes nothing."""
        try:
            overrides = replace(self.overrides, style_scale=scale)
        except MemoryTalkerError as err:
            self._fail(err, "setting the style scale")
            return
        self.set_overrides(overrides)

    def set_slot_weight(self, slot: int, weight: float | None) -> None:
        """Override the style weight of one slot (None: remove that override). A slot the model
        does not have, or a weight that is not a finite number in range, emits ``error``."""
        try:
            overrides = self.overrides.with_slot(slot, weight)
            if self.engine is not None:
                self.engine.check_overrides(overrides)
        except MemoryTalkerError as err:
            self._fail(err, "setting a slot weight")
            return
        self.set_overrides(overrides)

    def set_generic(self, generic: bool) -> None:
        """Use the generic (stage-1) memory without stylisation, or go back."""
        self.set_overrides(replace(self.overrides, generic=bool(generic)))

    def set_closure(self, on: bool) -> None:
        """Switch the decode's bilabial closure step (:mod:`memorytalker.model.closure`) on
        ("auto": where the checkpoint has it) or off."""
        self.set_overrides(replace(self.overrides, closure="auto" if on else "off"))

    def reset_overrides(self) -> None:
        self.set_overrides(Overrides())

    def _request_decode(self) -> None:
        """Decode the current clip with the current overrides and template (latest wins)."""
        if self.engine is None or self.features is None:
            return
        engine, feats, overrides, template = self.engine, self.features, self.overrides, self.template
        t0 = time.perf_counter()

        def decode() -> tuple[InferenceResult, str | None]:   # worker: the playhead's chunk and the motion check
            result = engine.decode(feats, overrides, template=template, at_frame=frame)
            return result, implausible_motion(result, at_frame=frame)

        def done(decoded: tuple[InferenceResult, str | None]) -> None:
            result, motion = decoded
            self.timings = {k: float(v) for k, v in result.timings.items()}
            self.timings["override"] = time.perf_counter() - t0
            self.result = result
            self._check_motion(result, motion)
            self.emit("result", result)
            self._update_reference(result)
            self._set_frame(min(self.frame, result.n_frames - 1), force=True)

        frame = min(self.frame, feats.n_frames - 1)
        self._decode_job.submit(decode, done,
                                lambda err: self._fail(err, "decoding with the overrides"),
                                label="decode")
