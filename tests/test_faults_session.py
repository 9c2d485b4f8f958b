"""Studio fault cases on the Qt-free models (issue 12): the session and the comparison keep a
consistent state and say what they did for every bad value and every change of clip or
checkpoint. The same cases through the real window are in ``tests/gui/test_faults_gui.py``."""

from __future__ import annotations

import numpy as np
import pytest

from memorytalker.errors import OverrideError
from memorytalker.model.inference import Overrides
from memorytalker.studio.clock import TimerClock
from memorytalker.studio.compare import Comparison
from memorytalker.studio.jobs import SyncRunner
from memorytalker.studio.session import Session
from memorytalker.studio.transport import AV_OFFSET_LIMIT_MS
from memorytalker.testing import FakeTime, ManualRunner, tiny_checkpoint, uv_sphere, write_tone


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    from memorytalker.media.face import load_face_asset

    d = tmp_path_factory.mktemp("session_faults")
    face = load_face_asset()
    sphere_v, sphere_f = uv_sphere()
    return {"ckpt": tiny_checkpoint(d),                                  # 4706 vertices, 8 slots
            "four_slots": tiny_checkpoint(d, face.neutral, face.triangles, seed=1, n_slots=4,
                                          name="four", output_scale=0.001),
            "sphere": tiny_checkpoint(d, sphere_v, sphere_f, seed=1, name="sphere"),  # another mesh
            "a": write_tone(d / "a.wav", 1.0), "b": write_tone(d / "b.wav", 0.5),
            "text": (d / "t.wav", (d / "t.wav").write_text("no audio\n" * 30))[0],
            "tpl": (d / "tpl.npy", np.save(d / "tpl.npy", face.neutral + np.float32(0.002)))[0]}


@pytest.fixture
def session(assets):
    s = Session(SyncRunner(), TimerClock())
    events = []
    for ev in ("error", "status", "overrides", "template"):
        s.subscribe(ev, lambda arg, ev=ev: events.append((ev, arg)))
    s.open_checkpoint(assets["ckpt"])
    s.open_audio(assets["a"])
    assert s.result is not None
    s.events = events
    return s


def _last(events, kind):
    return [a for e, a in events if e == kind][-1]


def test_bad_style_values_are_refused_and_change_nothing(session):
    s = session
    before = s.result
    for bad in (float("nan"), float("inf"), 1e30, "abc"):
        s.set_style_scale(bad)
        assert "style scale" in _last(s.events, "error") and s.overrides == Overrides()
    for slot, w in ((3, float("nan")), (2, -1e9), (30, 1.0), (-1, 1.0)):
        s.set_slot_weight(slot, w)
        assert ("slot" in _last(s.events, "error")) and s.overrides == Overrides()
    assert s.result is before and np.all(np.isfinite(s.result.vertices))
    with pytest.raises(OverrideError):
        Overrides(slot_weights=((1, 0.5), (1, 0.7)))


def test_av_offset_nan_and_huge(session):
    s = session
    s.set_av_offset(float("nan"))
    assert s.av_offset_ms == 0.0 and "not a number" in _last(s.events, "status")
    s.set_av_offset(1e9)
    assert s.av_offset_ms == AV_OFFSET_LIMIT_MS and "out of range" in _last(s.events, "status")
    s.set_av_offset("garbage")
    assert s.av_offset_ms == AV_OFFSET_LIMIT_MS
    s.play()
    for _ in range(5):
        s.tick()                # never raises
    s.pause()


def test_seek_to_nan_is_ignored(session):
    s = session
    s.seek(7)
    for bad in (float("nan"), float("inf"), None):
        s.seek_time(bad)
        s.seek(bad)
    assert s.frame == 7


def test_negative_av_offset_starts_at_frame_zero(assets):
    """-500 ms: the face leads; playback from frame 0 shows frame 0 first (it skipped 15)."""
    now = FakeTime(50.0)
    s = Session(SyncRunner(), TimerClock(now))
    s.open_checkpoint(assets["ckpt"])
    s.open_audio(assets["a"])
    s.set_av_offset(-500)
    s.seek(0)
    s.play()
    assert s.tick() == 0
    now.t += 1 / 30 + 1e-4
    assert s.tick() == 1
    now.t += 0.5
    assert s.tick() == 16
    s.pause()


def test_loop_out_before_in_says_so(session):
    s = session
    s.set_loop_in(20)
    s.set_loop_out(5)
    assert s.loop_range == (0, 5) and "loop in moved to the first frame" in _last(s.events, "status")
    s.set_loop_in(10)
    assert "loop out moved to the last frame" in _last(s.events, "status")


@pytest.mark.slow
def test_slot_overrides_the_new_checkpoint_lacks_are_dropped(session, assets):
    s = session
    s.set_slot_weight(6, 2.0)
    s.set_slot_weight(1, 0.5)
    s.set_style_scale(1.5)
    s.open_checkpoint(assets["four_slots"])
    assert s.engine.config.n_slots == 4 and s.last_error is None
    assert s.overrides == Overrides(1.5, ((1, 0.5),))
    assert s.result.overrides == s.overrides and s.result.style_weights[1] == pytest.approx(0.5)
    assert "slot override(s) 6 dropped" in _last(s.events, "status")


@pytest.mark.slow
def test_custom_template_survives_a_checkpoint_of_the_same_mesh(session, assets):
    s = session
    s.open_template(assets["tpl"])
    tpl = s.template
    s.open_checkpoint(assets["four_slots"])
    assert s.template is tpl and s.template_path == assets["tpl"]
    np.testing.assert_allclose(s.result.template, tpl)
    s.open_checkpoint(assets["sphere"])        # another vertex count: back to the checkpoint's
    assert s.template is None and s.result.vertices.shape[1] == s.engine.config.n_vertices
    assert "using the checkpoint's template" in _last(s.events, "status")


def test_broken_file_does_not_replace_a_pending_good_one(assets):
    runner = ManualRunner()
    s = Session(runner, TimerClock())
    errors = []
    s.subscribe("error", errors.append)
    s.open_checkpoint(assets["ckpt"])
    runner.run_all()
    s.open_audio(assets["b"])              # good, still loading ...
    s.open_audio(assets["text"])           # ... then a broken one: refused at once
    assert len(errors) == 1 and "t.wav" in errors[0]
    runner.run_all()
    assert s.audio_path == assets["b"] and s.result is not None and s.n_frames == 15


@pytest.mark.slow
def test_comparison_follows_a_new_checkpoint(session, assets):
    s = session
    cmp = Comparison(s)
    notices = []
    cmp.subscribe("notice", notices.append)
    cmp.add_audio(assets["b"])
    cmp.add_overrides(Overrides(slot_weights=((6, 3.0),)))
    cmp.add_checkpoint(assets["four_slots"])
    assert [p.kind for p in cmp.panes] == ["main", "audio", "overrides", "checkpoint"]
    # another clip in the main window: the same-clip pane and the checkpoint pane follow it
    s.open_audio(assets["b"])
    assert cmp.panes[2].features is s.features and cmp.panes[2].n_frames == 15
    assert cmp.panes[3].n_frames == 15 and cmp.panes[3].audio_path == assets["b"]
    # another checkpoint (fewer slots): slot 6 dropped with a notice, the other clip re-run
    old_audio = cmp.panes[1].result
    s.open_checkpoint(assets["four_slots"])
    assert cmp.panes[2].result.overrides == Overrides() and "slot override(s) 6 dropped" in notices[-1]
    assert cmp.panes[1].engine is s.engine and cmp.panes[1].result is not old_audio
    assert not any(p.stale for p in cmp.panes)
    # another mesh in the main window: every pane keeps its own mesh; the panes of the main
    # model move to the sphere, the other checkpoint's pane stays on the face (issue 22)
    s.open_checkpoint(assets["sphere"])
    assert [p.kind for p in cmp.panes] == ["main", "audio", "overrides", "checkpoint"]
    n_v = s.engine.config.n_vertices
    assert [p.n_vertices for p in cmp.panes] == [n_v, n_v, n_v, 4706]
    assert [len(t) for t in cmp.triangles()] == [len(s.engine.triangles)] * 3 + [len(cmp.panes[3].engine.triangles)]
    assert not cmp.same_mesh(cmp.panes[0], cmp.panes[3]) and cmp.same_mesh(cmp.panes[0], cmp.panes[2])
    for (_, result), pane in zip(cmp.export_items(), cmp.panes, strict=True):     # the export renders each mesh
        assert result.vertices.shape[1] == pane.n_vertices
    cmp.close()


@pytest.mark.slow
def test_speaker_map_skips_a_bad_clip_and_reports_it(session, assets, tmp_path):
    from memorytalker.studio.speaker_map import build_speaker_map, collect_clip_features

    clips = [write_tone(tmp_path / f"{spk}_sentence0{n}.wav", 0.4 + 0.1 * n)
             for spk in ("A", "B") for n in (1, 2)]
    broken = tmp_path / "B_sentence03.wav"
    broken.write_text("not audio")
    skipped = []
    points = collect_clip_features(session.engine, tmp_path, on_skip=lambda n, m: skipped.append(m))
    assert len(points) == len(clips) and len(skipped) == 1 and "B_sentence03.wav" in skipped[0]
    assert build_speaker_map(points).speakers == ("A", "B")


def test_comparison_panes_without_a_command_say_why(session, assets):
    """Every pane of the main model, another clip or another checkpoint has its command pane
    (audio file, checkpoint, overrides); a ground-truth pane or a pane whose audio is no file
    has none, and the reason names it; run.json records every pane all the same."""
    from memorytalker.studio.compare import GroundTruthClip

    s = session
    cmp = Comparison(s)
    cmp.add_overrides(Overrides(slot_weights=((6, 3.0),)))
    cmp.add_checkpoint(assets["four_slots"])
    panes, why = cmp.export_panes()
    assert why is None and [p.audio for p in panes] == [s.audio_path] * 3
    assert [p.options.checkpoint for p in panes] == [s.engine.checkpoint_path] * 2 + [assets["four_slots"]]
    assert panes[1].options.overrides == Overrides(slot_weights=((6, 3.0),))
    r = s.result
    cmp.add_source("capture", GroundTruthClip(np.asarray(r.vertices), r.template, r.fps), kind="ground_truth",
                   audio_path=s.audio_path)
    assert cmp.export_panes() == ([], "pane 4 (capture) shows a dataset sequence's ground truth, "
                                      "which memorytalker export does not make")
    records = cmp.pane_records()
    assert [x["kind"] for x in records] == ["main", "overrides", "checkpoint", "ground_truth"]
    assert records[3]["checkpoint_sha256"] is None and records[2]["checkpoint"] == str(assets["four_slots"])
    cmp.remove(3)
    cmp.panes[1].audio_path = None                 # e.g. a live take never saved
    assert cmp.export_panes()[1] == f"pane 2 ({cmp.panes[1].name}) has no audio file"


def test_comparison_transport_refuses_bad_values_and_keeps_its_state(session, assets):
    """The comparison's own clock: a sound pane that is none or has no audio, a seek to a
    non-number, lip indices off the mesh, a pane index that is none: each is refused (an
    error or a log line) and changes nothing."""
    from memorytalker.studio.compare import GroundTruthClip

    s = session
    cmp = Comparison(s)
    errors = []
    cmp.subscribe("error", errors.append)
    r = s.result
    cmp.add_source("capture", GroundTruthClip(np.asarray(r.vertices), r.template, r.fps), kind="ground_truth")
    cmp.seek(5)
    cmp.set_sound(7)
    assert "no pane 7" in errors[-1] and cmp.sound == 0
    cmp.set_sound(1)                              # the capture has no audio
    assert "pane 2 (capture) has no audio" in errors[-1] and cmp.sound == 0
    for bad in (float("nan"), float("inf"), "x"):
        cmp.seek(bad)
    assert cmp.frame == 5 and cmp.frames() == [5, 5]
    cmp.set_lip_set(r.vertices.shape[1], lip_indices=[0, 10 ** 6])
    assert "do not fit a mesh of 4706 vertices" in errors[-1]
    cmp.remove(9)
    assert len(cmp.panes) == 2
    cmp.set_sound(None)                           # silent: allowed
    assert cmp.sound is None and cmp.audio is None
    cmp.play()
    assert cmp.playing
    cmp.remove(0)
    cmp.remove(0)                                 # no panes: the clock stops, nothing breaks
    assert cmp.panes == [] and not cmp.playing and cmp.n_frames == 0 and cmp.tick() == cmp.frame
    cmp.close()


# --------------------------------------------------------------------------------------------
# round 3 (issue 21)
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def odd_checkpoints(assets, tmp_path_factory):
    """The tiny checkpoint with float16 and with integer weights."""
    import torch
    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    d = tmp_path_factory.mktemp("odd")
    tensors = load_file(str(assets["ckpt"]))
    with safe_open(str(assets["ckpt"]), "pt") as fh:
        meta = fh.metadata()
    out = {}
    for dtype in ("float16", "int32"):
        out[dtype] = d / f"{dtype}.safetensors"
        save_file({k: v.to(getattr(torch, dtype)) if k.startswith("model.") and v.is_floating_point() else v
                   for k, v in tensors.items()}, str(out[dtype]), metadata=meta)
    return out


def test_odd_checkpoint_dtypes_in_the_studio(assets, odd_checkpoints):
    """float16 weights open (converted); integer weights are a clear error, never the
    "internal error: TypeError" the studio showed."""
    s = Session(SyncRunner(), TimerClock())
    errors = []
    s.subscribe("error", errors.append)
    s.open_checkpoint(odd_checkpoints["float16"])
    s.open_audio(assets["a"])
    assert errors == [] and s.result is not None and np.all(np.isfinite(s.result.vertices))
    s.open_checkpoint(odd_checkpoints["int32"])
    assert len(errors) == 1 and "internal error" not in errors[0]
    assert "integer weights where the model has real numbers: content_head.bias (int32)" in errors[0]
    assert s.engine.checkpoint_path == odd_checkpoints["float16"]       # the good one is kept


def test_generic_records_only_what_was_applied(session, tmp_path):
    """With the generic memory the slot weights and the scale are not applied (the output is
    the same): the npz and run.json record only "generic"."""
    import json

    from memorytalker.media.export import ExportPlan, write_exports

    s = session
    s.set_slot_weight(2, 3.0)
    s.set_style_scale(1.7)
    s.set_generic(True)
    assert s.result.overrides.generic and s.result.overrides.slot_weights == ((2, 3.0),)
    written = write_exports(ExportPlan(npz=tmp_path / "g.npz"), [s.result], engine=s.engine,
                            audio_paths=[s.audio_path], audio=None, overrides=s.result.overrides)
    with np.load(written[0]) as z:
        recorded = json.loads(str(z["overrides"]))
    run = json.loads(written[-1].read_text())
    assert recorded == run["overrides"] == {"style_scale": None, "slot_weights": {}, "generic": True, "closure": "auto"}


def _slow_stream(monkeypatch, factor: float) -> None:
    """Every push takes ``factor`` times its audio's duration: a machine too slow for the stream."""
    import time

    from memorytalker.model.streaming import StreamingEngine

    push = StreamingEngine.push

    def slow(self, samples):
        time.sleep(factor * np.asarray(samples).size / 16000)
        return push(self, samples)

    monkeypatch.setattr(StreamingEngine, "push", slow)


@pytest.mark.slow
def test_a_take_recorded_under_load_keeps_all_its_audio(assets, monkeypatch, tmp_path):
    """Record Take on a loaded machine kept 1.23 s of 2.5 s (the frames computed so far) and
    wrote nothing: it now waits for the stream's last frames, keeps the whole take and saves
    it as a WAV (the clip's path)."""
    import time

    import soundfile as sf

    from memorytalker.media.audio_input import FileSource
    from memorytalker.model.inference import Engine
    from memorytalker.model.streaming import StreamConfig
    from memorytalker.studio.live import LiveMode

    monkeypatch.setenv("MEMORYTALKER_DATA", str(tmp_path / "data"))
    engine = Engine.from_checkpoint(assets["ckpt"])
    s = Session(SyncRunner(), TimerClock(), engine=engine)
    errors = []
    s.subscribe("error", errors.append)
    wav = write_tone(tmp_path / "long.wav", 20.0)
    mode = LiveMode(s, window_s=1.0, panel_interval_s=0.0)
    _slow_stream(monkeypatch, 1.6)
    assert mode.start(FileSource(wav, realtime=True), StreamConfig(), threads=1)
    time.sleep(0.3)
    mode.start_recording()
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.5:
        mode.poll()
        time.sleep(0.01)
    computed = len(mode.run._rec_frames)            # what the old take would have kept
    take = mode.stop_recording()
    seconds = take.n_frames / take.fps
    assert computed / take.fps < 0.8 * seconds, "the stream was not behind: nothing tested"
    assert take.missing == 0 and seconds >= 2.4 and errors == []
    assert s.audio_path == take.path and take.path.parent == tmp_path / "data" / "takes"
    saved, sr = sf.read(str(take.path), dtype="float32")
    assert sr == 16000 and saved.size == take.wav.size == round(take.n_frames * 16000 / take.fps)
    assert s.result.n_frames == take.n_frames


def test_live_from_file_takes_files_over_the_offline_limit(assets, tmp_path):
    """Live from File refused files over 600 s, the limit of an offline clip: a stream
    takes an hour (an offline load still refuses)."""
    import soundfile as sf

    from memorytalker.errors import AudioError
    from memorytalker.media.audio import load_audio
    from memorytalker.media.audio_input import LIVE_FILE_MAX_SECONDS, FileSource

    path = tmp_path / "eleven_minutes.wav"
    sf.write(path, np.zeros(660 * 8000, np.int16), 8000, subtype="PCM_U8")
    src = FileSource(path, realtime=False)
    assert src.wav.size == 660 * 16000 and LIVE_FILE_MAX_SECONDS >= 3600
    with pytest.raises(AudioError, match="660.0 s of audio is longer than the limit of 600 s"):
        load_audio(path)


def test_release_import_errors_name_no_command_line_flags(tmp_path, monkeypatch):
    """The studio's import dialog showed "pass --hubert-config" and "check --dataset": the
    messages now name what to give, as the dialog's fields do."""
    from pathlib import Path

    monkeypatch.setenv("MEMORYTALKER_CACHE", str(tmp_path / "cache"))
    data = Path(__file__).parent / "data" / "release_tiny"
    s = Session(SyncRunner(), TimerClock())
    errors = []
    s.subscribe("error", errors.append)
    s.import_release(data / "vocaset" / "state_dict.pth", dataset="vocaset", template=str(data / "template.npy"))
    s.import_release(data / "vocaset" / "state_dict.pth", dataset="biwi", template=str(data / "template.npy"),
                     hubert_config=str(data / "hubert_config.json"))
    assert len(errors) == 2
    assert "give its HuBERT config (config.json)" in errors[0]
    assert "check the dataset it was trained on" in errors[1]
    assert not any(" --" in e for e in errors), errors
