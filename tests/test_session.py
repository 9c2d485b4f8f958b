"""The Qt-free session model: commands, events, errors keep state, overrides decode only."""

from __future__ import annotations

import numpy as np
import pytest

from memorytalker.media.audio import n_frames_for
from memorytalker.studio.clock import Clock, TimerClock
from memorytalker.studio.jobs import SyncRunner, ThreadRunner
from memorytalker.studio.session import EVENTS, Session
from memorytalker.testing import FakeTime, ManualRunner
from tests.helpers import write_tone

SR = 16000


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    from memorytalker.testing import tiny_checkpoint

    d = tmp_path_factory.mktemp("session")
    ckpt = tiny_checkpoint(d / "model")
    a = write_tone(d / "a.wav", 1.0, 220.0)
    b = write_tone(d / "b.wav", 0.5, 220.0)
    empty = d / "empty.wav"
    empty.write_bytes(b"")
    text = d / "text.wav"
    text.write_text("this is not audio\n" * 20)
    bad_ckpt = d / "bad.safetensors"
    bad_ckpt.write_text("not a checkpoint")
    bad_tpl = d / "bad_template.npy"
    np.save(bad_tpl, np.zeros((10, 3), np.float32))
    return {"ckpt": ckpt, "a": a, "b": b, "empty": empty, "text": text, "bad_ckpt": bad_ckpt,
            "bad_tpl": bad_tpl, "dir": d}


def _recorder(session):
    log = []
    for ev in EVENTS:
        session.subscribe(ev, lambda arg, ev=ev: log.append((ev, arg)))
    return log


@pytest.fixture(scope="module")
def engine(assets):
    from memorytalker.model.inference import Engine

    return Engine.from_checkpoint(assets["ckpt"])


@pytest.fixture
def loaded(assets, engine):
    clock = TimerClock(FakeTime())
    s = Session(SyncRunner(), clock, engine=engine)
    s.open_audio(assets["a"])
    assert s.last_error is None
    return s, clock._now


def test_open_emits_events_and_result_shapes(assets):
    s = Session(SyncRunner(), TimerClock())
    log = _recorder(s)
    s.open_checkpoint(assets["ckpt"])
    s.open_audio(assets["a"])
    names = [e for e, _ in log]
    assert names.index("engine") < names.index("audio") < names.index("result")
    assert "error" not in names
    r = s.result
    assert r.n_frames == n_frames_for(SR, 30.0) == 30
    assert r.vertices.shape == (30, s.engine.config.n_vertices, 3)
    assert s.features.n_frames == 30 and s.frame == 0
    assert "no model" not in s.status_text() and "tiny.safetensors" in s.status_text()
    with pytest.raises(ValueError):
        s.subscribe("no-such-event", print)


def test_audio_without_engine_then_checkpoint(assets):
    s = Session(SyncRunner(), TimerClock())
    s.open_audio(assets["a"])
    assert s.audio is not None and s.result is None
    s.open_checkpoint(assets["ckpt"])     # re-encodes the clip with the new engine
    assert s.result is not None and s.result.n_frames == 30


def test_overrides_decode_only(loaded):
    s, _ = loaded
    calls = {"encode": 0, "decode": 0}
    enc, dec = s.engine.encode, s.engine.decode

    def count_encode(*a, **k):
        calls["encode"] += 1
        return enc(*a, **k)

    def count_decode(*a, **k):
        calls["decode"] += 1
        return dec(*a, **k)

    s.engine.encode, s.engine.decode = count_encode, count_decode
    base = s.result
    s.set_style_scale(2.0)
    assert s.result.style_scale == pytest.approx(2.0)
    assert s.result.overrides.style_scale == 2.0
    assert not np.allclose(s.result.vertices, base.vertices)
    s.set_slot_weight(3, 0.25)
    assert s.result.style_weights[3] == pytest.approx(0.25)
    assert s.result.overrides.slot_weights == ((3, 0.25),)
    s.set_slot_weight(3, None)
    assert s.result.overrides.slot_weights == ()
    s.set_generic(True)
    assert s.result.overrides.generic and np.allclose(s.result.style_weights, 1.0)
    s.reset_overrides()
    assert s.result.overrides == base.overrides
    np.testing.assert_allclose(s.result.vertices, base.vertices, atol=1e-6)
    assert calls == {"encode": 0, "decode": 5}
    s.set_style_scale(None)               # unchanged overrides: no decode at all
    assert calls["decode"] == 5


def test_failed_opens_keep_everything(loaded, assets):
    s, _ = loaded
    log = _recorder(s)
    engine, audio, result, path = s.engine, s.audio, s.result, s.audio_path
    template = s.engine.template.copy()
    s.seek(7)
    for bad in (assets["empty"], assets["text"], assets["dir"] / "missing.wav"):
        s.open_audio(bad)
        assert s.last_error and str(bad.name) in s.last_error
    s.open_checkpoint(assets["bad_ckpt"])
    s.open_template(assets["bad_tpl"])
    errors = [a for e, a in log if e == "error"]
    assert len(errors) == 5
    assert "empty" in errors[0] and "(10, 3)" in errors[4]
    assert s.engine is engine and s.audio is audio and s.result is result
    assert s.audio_path == path and s.frame == 7 and s.template_path is None
    np.testing.assert_array_equal(s.engine.template, template)
    # still fully working afterwards
    s.set_style_scale(1.5)
    assert s.result.style_scale == pytest.approx(1.5)


def test_template_changes_vertices(loaded, assets):
    s, _ = loaded
    tpl = s.engine.template + np.float32(0.01)
    p = assets["dir"] / "shifted.npy"
    np.save(p, tpl)
    before = s.result.vertices.copy()
    engine_template = s.engine.template.copy()
    s.open_template(p)
    assert s.template_path == p and s.last_error is None
    np.testing.assert_allclose(s.result.vertices, before + 0.01, atol=1e-5)
    # the session keeps the template and passes it to every decode; the engine is unchanged
    np.testing.assert_array_equal(s.engine.template, engine_template)
    np.testing.assert_allclose(s.template, tpl)
    s.set_style_scale(1.5)
    np.testing.assert_allclose(s.result.template, tpl)


def test_transport_with_fake_clock(loaded):
    s, now = loaded
    log = _recorder(s)
    s.play()
    assert s.playing
    now.t += 0.5
    assert s.tick() == 15
    s.pause()
    now.t += 1.0
    assert s.tick() == 15 and not s.playing
    s.step(1)
    assert s.frame == 16
    s.step(-20)
    assert s.frame == 0
    s.step(100)
    assert s.frame == 29
    s.seek_time(0.5)
    assert s.frame == 15
    s.home()
    assert s.frame == 0
    s.end()
    assert s.frame == 29
    s.toggle_play()          # at the end: restarts from 0
    assert s.playing and s.frame == 0
    now.t += 5.0
    s.tick()                 # past the end without loop: stops at the last frame
    assert not s.playing and s.frame == 29
    s.stop()
    assert s.frame == 0
    frames = [a for e, a in log if e == "frame"]
    assert frames[:2] == [15, 16]
    assert ("playing", True) in log and ("playing", False) in log


def test_loop_speed_and_offset(loaded):
    s, now = loaded
    s.set_loop(True)
    s.seek(10)
    s.set_loop_in()
    s.seek(19)
    s.set_loop_out()
    assert s.loop_range == (10, 19)
    s.seek(25)
    s.play()                 # outside the loop: starts at loop in
    assert s.frame == 10
    now.t += 0.2
    assert s.tick() == 16
    now.t += 0.2             # frame 22 > 19: wraps to 10
    assert s.tick() == 10
    now.t += 0.1
    assert s.tick() == 13
    s.pause()
    s.set_loop(False)
    s.set_speed(0.5)         # silent stepping at half speed
    s.seek(0)
    s.play()
    now.t += 0.4
    assert s.tick() == 6
    s.pause()
    s.set_speed(1.0)
    s.set_av_offset(100.0)   # the face lags the audio by 100 ms = 3 frames
    s.seek(0)
    s.play()
    now.t += 0.5
    assert s.tick() == 15
    s.pause()
    with pytest.raises(ValueError):
        s.set_speed(0)


def test_every_frame_mode_never_skips(loaded):
    s, now = loaded
    modes = []
    s.subscribe("mode", modes.append)
    s.set_every_frame(True)
    s.play()
    for expected in (1, 2, 3):
        now.t += 1.0          # the renderer fell far behind: still one frame per tick
        assert s.tick() == expected
    now.t += 0.01             # not yet time for the next frame
    assert s.tick() == 3
    now.t += 1 / 30
    assert s.tick() == 4
    s.pause()
    s.set_every_frame(False)
    assert modes == [True, False]


def test_override_requests_coalesce(assets):
    runner = ManualRunner()
    s = Session(runner, TimerClock())
    s.open_checkpoint(assets["ckpt"])
    runner.run_all()
    s.open_audio(assets["a"])
    runner.run_all()
    results = []
    s.subscribe("result", results.append)
    s.set_style_scale(1.0)
    s.set_style_scale(2.0)
    s.set_style_scale(3.0)
    assert len(runner.jobs) == 1 and s.decode_pending      # one decode in flight
    runner.run()             # the 1.0 decode finishes: shown (the newest finished), 3.0 starts
    assert [r.style_scale for r in results] == [pytest.approx(1.0)] and len(runner.jobs) == 1
    assert s.decode_pending
    runner.run()
    assert [r.style_scale for r in results] == [pytest.approx(1.0), pytest.approx(3.0)]
    assert not s.decode_pending and s.result.overrides.style_scale == 3.0


def test_stale_audio_load_is_dropped(assets):
    runner = ManualRunner()
    s = Session(runner, TimerClock())
    s.open_checkpoint(assets["ckpt"])
    runner.run_all()
    s.open_audio(assets["a"])
    s.open_audio(assets["b"])
    runner.run(1)            # b (0.5 s) finishes first
    runner.run(0)            # then the older a: dropped
    assert s.audio_path == assets["b"] and s.result.n_frames == 15


def test_audio_device_failure_falls_back_to_silent(loaded):
    class BrokenAudio(Clock):
        name = "broken device"
        audible = True

        def start(self, wav, sr, at_s, speed=1.0):
            raise OSError("device vanished")

        def stop(self):
            pass

        def position(self):
            return 0.0

    s, _ = loaded
    fresh = Session(SyncRunner(), BrokenAudio())
    statuses = []
    fresh.subscribe("status", statuses.append)
    fresh.engine, fresh.audio, fresh.features, fresh.result = s.engine, s.audio, s.features, s.result
    fresh.play()
    assert fresh.playing and not fresh.clock.audible
    assert any("silent" in m for m in statuses)
    fresh.close()


def test_thread_runner_delivers(assets):
    import threading

    delivered = []
    done = threading.Event()

    def deliver(fn):
        fn()
        done.set()

    r = ThreadRunner(deliver)
    r.submit(lambda: 41 + 1, delivered.append, delivered.append)
    assert done.wait(5)
    assert delivered == [42]


def test_listener_exception_does_not_break_session(loaded):
    s, _ = loaded

    def boom(_):
        raise RuntimeError("broken view")

    s.subscribe("frame", boom)
    seen = []
    s.subscribe("frame", seen.append)
    s.step(2)
    assert s.frame == 2 and seen == [2]


def test_audio_clock_runs_on_alsa_null_device(tmp_path):
    """The sounddevice path (stream + callback) on an ALSA null sink, in a subprocess so the
    PortAudio configuration does not leak; the null sink is not paced, so the clock must
    fall back to the wall clock instead of racing ahead."""
    import subprocess
    import sys

    from memorytalker.testing import alsa_null_env

    env = alsa_null_env(tmp_path)
    if env is None:
        pytest.skip("no ALSA configuration on this machine")
    code = (
        "import time, numpy as np\n"
        "from memorytalker.studio.clock import AudioClock\n"
        "try:\n    c = AudioClock()\nexcept Exception as e:\n    print('SKIP', e); raise SystemExit(0)\n"
        "c.start(np.zeros(16000, np.float32), 16000, 0.25)\n"
        "t0 = time.monotonic(); time.sleep(0.3)\n"
        "a = time.monotonic() - t0; p = c.position(); b = time.monotonic() - t0\n"
        "c.stop(); q = c.position()\n"
        "print('POS', p, a, b, q)\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    if out.stdout.startswith("SKIP"):
        pytest.skip(out.stdout.strip())
    # the wall-clock time around the reading brackets it (however long the machine stalled)
    _, p, a, b, q = out.stdout.split()
    assert 0.25 + float(a) - 0.15 <= float(p) <= 0.25 + float(b) + 0.15
    assert float(q) >= float(p) - 1e-6     # stopped: holds its position


def test_latest_job_wins_and_coalesces():
    """The one "latest job wins" helper behind every kind of session job."""
    from memorytalker.studio.jobs import LatestJob

    runner = ManualRunner()
    got, settled = [], []
    job = LatestJob(runner)
    for v in (1, 2):
        job.submit(lambda v=v: v, got.append, got.append, on_settled=lambda: settled.append(1))
    assert job.busy and len(runner.jobs) == 2
    runner.run(1)                                  # the latest finishes first: applied
    runner.run(0)                                  # the older one: dropped, but settled
    assert got == [2] and len(settled) == 2 and not job.busy
    job.submit(lambda: 3, got.append, got.append)
    job.drop()                                     # e.g. a new clip: its result is unwanted
    runner.run_all()
    assert got == [2]

    co = LatestJob(runner, coalesce=True)
    out = []
    for v in (10, 11, 12):
        co.submit(lambda v=v: v, out.append, out.append)
    assert len(runner.jobs) == 1 and co.busy      # one in flight, 11 replaced by 12
    runner.run()                                   # 10 finishes: shown meanwhile, 12 starts
    assert out == [10] and len(runner.jobs) == 1
    runner.run()
    assert out == [10, 12] and not co.busy
    co.submit(lambda: 1 / 0, out.append, lambda e: out.append(type(e).__name__))
    runner.run()
    assert out == [10, 12, "ZeroDivisionError"]
    co.submit(lambda: 20, out.append, out.append)
    co.submit(lambda: 21, out.append, out.append)
    co.drop()                                      # a new clip: neither result is wanted
    runner.run_all()
    assert out == [10, 12, "ZeroDivisionError"] and not co.busy
    co.submit(lambda: 1 / 0, out.append, lambda e: out.append("error"))
    co.submit(lambda: 31, out.append, out.append)
    runner.run_all()                               # a superseded job's error is not shown
    assert out[-1:] == [31] and "error" not in out


def test_comparison_model_without_qt(loaded, assets):
    """The comparison model is Qt-free: panes play on the comparison's own clock (as long as
    the longest pane, the shorter ones ended), follow the main clip, and may use any mesh."""
    from memorytalker.model.inference import Overrides
    from memorytalker.studio.compare import Comparison, GroundTruthClip

    s, _ = loaded
    now = FakeTime()
    cmp = Comparison(s, clock=TimerClock(now))
    events = []
    for ev in Comparison.EVENT_NAMES:
        cmp.subscribe(ev, lambda arg, ev=ev: events.append((ev, arg)))
    assert [p.kind for p in cmp.panes] == ["main"] and cmp.panes[0].result is s.result
    cmp.add_audio(assets["b"])                     # 0.5 s: 15 frames
    cmp.add_overrides(Overrides(style_scale=2.0))
    assert [p.kind for p in cmp.panes] == ["main", "audio", "overrides"] and cmp.idle
    assert cmp.n_frames == 30 and cmp.sound == 0 and cmp.audio is s.audio
    cmp.seek(20)
    assert cmp.frames() == [20, 14, 20] and cmp.panes[1].ended and not cmp.panes[2].ended
    s.seek(3)                                      # the main window's playhead is not the clock
    assert cmp.frame == 20 and cmp.frames() == [20, 14, 20]
    assert cmp.panes[2].result.style_scale == pytest.approx(2.0)
    assert [n for n, _ in cmp.export_items()] == [p.name for p in cmp.panes]
    # its own transport: play on its clock to its end, the sound of the chosen pane
    cmp.set_sound(1)
    assert cmp.audio is cmp.panes[1].audio and ("sound", 1) in events
    cmp.seek(0)
    cmp.play()
    now.t += 0.4
    assert cmp.tick() == 12 and cmp.frames() == [12, 12, 12] and not cmp.panes[1].ended
    now.t += 5.0
    assert cmp.tick() == 29 and not cmp.playing    # stopped at the longest pane's end
    cmp.step(-1)
    assert cmp.frame == 28
    # a mesh of another topology is a pane on its own mesh
    small = GroundTruthClip(np.zeros((5, 12, 3), np.float32), np.zeros((12, 3), np.float32), 30.0)
    assert cmp.add_source("small", small, kind="ground_truth") is True
    assert cmp.panes[3].n_vertices == 12 and cmp.panes[3].triangles is None and cmp.panes[3].ended
    cmp.remove(3)
    cmp.add_audio(assets["a"])
    assert len(cmp.panes) == 4
    cmp.add_audio(assets["a"])                     # full: at most four panes
    assert len(cmp.panes) == 4 and "at most 4" in events[-1][1]
    # a new main clip: the main pane follows, the same-clip pane is re-decoded on it
    s.open_audio(assets["b"])
    assert cmp.panes[0].result is s.result and cmp.panes[2].features is s.features
    assert cmp.panes[2].n_frames == s.n_frames == 15
    cmp.remove(3)
    assert len(cmp.panes) == 3 and ("removed", 3) in events
    # the main pane may go (and come back): the other panes stay on the clock
    cmp.remove(0)
    assert [p.kind for p in cmp.panes] == ["audio", "overrides"] and cmp.main_removed
    s.open_audio(assets["a"])                      # not re-added; the same-clip pane follows
    assert [p.kind for p in cmp.panes] == ["audio", "overrides"] and cmp.panes[1].n_frames == 30
    assert cmp.add_main() and [p.kind for p in cmp.panes] == ["main", "audio", "overrides"]
    assert cmp.add_main() is False and "shown already" in events[-1][1]
    cmp.close()


def test_reference_is_the_prediction_decoded_once_per_clip(loaded, assets, engine):
    from memorytalker.model.inference import Overrides

    s, _ = loaded
    log = _recorder(s)
    first = s.result
    assert s.reference is first                            # no overrides: the result itself
    calls = []
    dec = engine.decode

    def counting(feats, overrides=Overrides(), **kw):
        calls.append(overrides)
        return dec(feats, overrides, **kw)

    engine.decode = counting
    try:
        s.set_style_scale(0.5)
        s.set_style_scale(2.0)
        assert s.reference is first                        # kept: same clip and template
        assert calls == [Overrides(style_scale=0.5), Overrides(style_scale=2.0)]
        s.open_audio(assets["b"])                          # a new clip with the overrides on
        assert s.result.overrides.style_scale == 2.0
        ref = s.reference
        assert ref is not s.result and ref.overrides == Overrides()
        assert calls[-1] == Overrides()                    # its prediction decoded once
        np.testing.assert_allclose(ref.vertices, dec(s.features, Overrides()).vertices, atol=1e-6)
        s.set_slot_weight(1, 0.2)
        assert s.reference is ref and calls.count(Overrides()) == 1
        s.reset_overrides()
        assert s.reference is s.result
    finally:
        del engine.decode
    assert ("reference", ref) in log


def test_selected_slot_and_the_files_own_format(loaded, tmp_path):
    import soundfile as sf

    s, _ = loaded
    log = _recorder(s)
    s.select_slot(3)
    s.select_slot(3)                                       # no change, no event
    assert s.slot == 3 and [a for e, a in log if e == "slot"] == [3]
    s.select_slot(99)
    assert s.slot == 3 and "out of range" in s.last_error
    st = tmp_path / "st.wav"
    t = np.arange(int(0.5 * 48000)) / 48000
    sf.write(st, np.stack([np.sin(2 * np.pi * 200 * t)] * 2, axis=1).astype(np.float32) * 0.3, 48000)
    s.open_audio(st)
    assert s.audio_info.sample_rate == 48000 and s.audio_info.channels == 2
    assert "st.wav 0.50 s, 48 kHz stereo -> 16 kHz mono" in s.status_text()
    s.load_wav(np.zeros(1600, np.float32), "in memory")
    assert s.audio_info is None and "in memory 0.10 s" in s.status_text()


def test_implausible_motion_warns_once(assets, tmp_path, caplog):
    import logging

    from memorytalker.model.inference import Engine, implausible_motion
    from memorytalker.testing import tiny_checkpoint

    wild = Engine.from_checkpoint(tiny_checkpoint(tmp_path / "wild", output_scale=0.5))
    s = Session(SyncRunner(), TimerClock(), engine=wild)
    with caplog.at_level(logging.WARNING, logger="memorytalker.studio.session"):
        s.open_audio(assets["a"])
        s.set_style_scale(1.5)
    assert s.motion_warning is not None and "implausible motion" in s.motion_warning
    assert sum("implausible motion" in r.getMessage() for r in caplog.records) == 1
    # the decode worker checked the new result (the overrides') around the playhead
    assert s.result.overrides.style_scale == 1.5
    assert s.motion_warning == implausible_motion(s.result, at_frame=s.frame)
    calm = Session(SyncRunner(), TimerClock(),
                   engine=Engine.from_checkpoint(tiny_checkpoint(tmp_path / "calm", output_scale=0.0003)))
    calm.open_audio(assets["a"])
    assert calm.motion_warning is None
