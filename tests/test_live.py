"""Live input sources (file-fed, microphone) and the Qt-free live run (worker, stats, takes)."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import soundfile as sf

from memorytalker.errors import AudioError, AudioInputError
from memorytalker.media.audio import n_frames_for
from memorytalker.media.audio_input import BLOCK, FileSource, MicrophoneSource, input_devices
from memorytalker.model.inference import Engine, Overrides
from memorytalker.model.streaming import StreamConfig, stream_wav
from memorytalker.studio.live import LiveRun
from memorytalker.testing import alsa_null_env
from tests.helpers import tone


@pytest.fixture(scope="module")
def engine(tiny_ckpt):
    return Engine.from_checkpoint(tiny_ckpt)


@pytest.fixture(scope="module")
def speech():
    return tone(1.5, 160.0, env_hz=2.0, noise=0.01, seed=4)


class FakeClock:
    def __init__(self):
        self.now = 100.0
        self.slept = []

    def __call__(self):
        return self.now

    def sleep(self, s):
        self.slept.append(s)
        self.now += s


def test_file_source_paced_like_a_microphone(tmp_path, speech):
    path = tmp_path / "a.wav"
    sf.write(path, speech, 16000)
    clock = FakeClock()
    src = FileSource(path, block=800, realtime=True, clock=clock, sleep=clock.sleep)
    src.start()
    first = src.read()
    assert first.start == 0 and first.samples.shape == (800,)
    assert clock.now == pytest.approx(100.05) and first.t_end == pytest.approx(100.05)
    assert src.read(timeout=0.01) is None and not src.finished     # not due yet
    blocks = [first]
    while (b := src.read()) is not None:
        blocks.append(b)
    assert src.finished and sum(b.samples.size for b in blocks) == speech.size
    assert [b.start for b in blocks] == list(range(0, speech.size, 800))
    assert blocks[-1].t_end == pytest.approx(100.0 + speech.size / 16000)
    np.testing.assert_allclose(np.concatenate([b.samples for b in blocks]), speech, atol=1e-4)


def test_file_source_fast_and_looping(speech):
    fast = FileSource(speech, realtime=False)
    with fast:
        n = 0
        while fast.read() is not None:
            n += 1
    assert n == -(-speech.size // BLOCK)
    loop = FileSource(speech[:1000], block=300, realtime=False, loop=True)
    loop.start()
    got = np.concatenate([loop.read().samples for _ in range(10)])
    np.testing.assert_array_equal(got[:1000], got[1000:2000])
    assert not loop.finished
    loop.stop()
    assert loop.finished and loop.read() is None


def test_file_source_errors(tmp_path):
    with pytest.raises(AudioError, match="no such file"):
        FileSource(tmp_path / "missing.wav")
    with pytest.raises(AudioError, match="NaN"):
        FileSource(np.array([0.0, np.nan], np.float32))
    with pytest.raises(AudioInputError, match="block"):
        FileSource(np.zeros(100, np.float32), block=0)


def test_no_input_device_is_a_clear_error():
    if input_devices():
        pytest.skip("this machine has an audio input device")
    with pytest.raises(AudioInputError, match="no audio input device"):
        MicrophoneSource()
    with pytest.raises(AudioInputError, match="no audio input device"):
        MicrophoneSource(device=3)


def test_microphone_on_alsa_null_device(tmp_path):
    """The sounddevice capture path (InputStream + callback + blocks) on an ALSA null
    source, in a subprocess so the PortAudio configuration does not leak. The null device
    delivers silence and is not paced in real time, and a real-time device delivers a large
    burst whenever the process was descheduled: so no timing is checked, only what the source
    promises: blocks of 320 samples in order, numbered by their first sample, and every gap
    between two blocks read accounted for by blocks the full queue dropped."""
    env = alsa_null_env(tmp_path)
    if env is None:
        pytest.skip("no ALSA configuration on this machine")
    code = (
        "import json\n"
        "from memorytalker.media.audio_input import MicrophoneSource, input_devices\n"
        "from memorytalker.errors import AudioInputError\n"
        "try:\n    mic = MicrophoneSource(block=320)\n"
        "except AudioInputError as e:\n    print('SKIP', e); raise SystemExit(0)\n"
        "mic.start()\nblocks = [mic.read(timeout=2.0) for _ in range(5)]\nmic.stop()\n"
        "ok = [b for b in blocks if b is not None]\n"
        "print(json.dumps({'sizes': [b.samples.shape[0] for b in ok], 'starts': [b.start for b in ok],"
        " 'dropped': mic.dropped, 'finished': mic.finished, 'devices': len(input_devices())}))\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    if out.stdout.startswith("SKIP"):
        pytest.skip(out.stdout.strip())
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(got["sizes"]) == 5 and set(got["sizes"]) == {320}, got
    starts = got["starts"]
    assert all(s % 320 == 0 for s in starts), got
    steps = [b - a for a, b in zip(starts, starts[1:], strict=False)]
    assert all(st >= 320 for st in steps), got              # in order, none read twice
    assert sum(st // 320 - 1 for st in steps) <= got["dropped"], got   # gaps = dropped blocks
    assert got["finished"] and got["devices"] >= 1, got


def test_live_run_streams_a_file(engine, speech):
    got, ended = [], []
    done = threading.Event()

    def end(reason):
        ended.append(reason)
        done.set()

    run = LiveRun(engine, FileSource(speech, realtime=False), StreamConfig(), on_frame=got.append,
                  on_end=end, history=20, threads=1)
    run.start()
    assert done.wait(60)
    assert ended == [None] and not run.running
    assert [f.index for f in got] == list(range(n_frames_for(speech.size)))
    np.testing.assert_allclose(np.stack([f.vertices for f in got]),          # 1 vs 2 threads
                               np.stack([f.vertices for f in stream_wav(engine, speech)]), atol=1e-6)
    assert len(run.history) == 20 and run.history[-1] is got[-1]
    s = run.stats.summary()
    assert s["frames"] == len(got) and s["compute_s"]["p50"] > 0
    assert all(lat >= 0 for lat in run.stats.latency)


def test_live_run_catches_up_when_behind(engine, speech):
    """A source that delivers faster than real time (here: at once) is a stream that fell
    behind: catch_up_frames makes several frames per backbone pass instead of drifting (the
    live config also drops the late ones: next test; here every frame is made)."""
    from memorytalker.studio.live import LIVE_CONFIG

    got = []
    config = StreamConfig(catch_up_frames=LIVE_CONFIG.catch_up_frames)
    run = LiveRun(engine, FileSource(speech, realtime=False), config, on_frame=got.append, threads=1)
    assert run.config.catch_up_frames > 1
    run.start()
    assert run.wait(60)
    assert [f.index for f in got] == list(range(n_frames_for(speech.size)))
    assert max(f.timings["frames"] for f in got) > 1
    passes = len({id(f.timings) for f in got})
    assert passes < 0.5 * len(got)


def test_a_stream_that_falls_behind_drops_the_late_frames(engine, speech):
    """StreamingEngine with drop_behind_s: 1.5 s of audio at once (the frames fell 1.5 s
    behind) makes only the newest catch_up_frames and names the rest dropped; audio in
    20 ms blocks (real time) drops nothing. Amounts of audio, no clock."""
    from memorytalker.model.streaming import StreamingEngine

    s = StreamingEngine(engine, StreamConfig(catch_up_frames=4, drop_behind_s=0.5))
    made = [f.index for f in s.push(speech)]
    last = made[-1]
    assert s.window_end(last) <= speech.size < s.window_end(last + 1)   # the newest ready
    assert made == list(range(last - 3, last + 1)) and last > 30
    assert s.dropped == [(0, last - 3)] and s.n_dropped == last - 3
    assert s.ready_frames() == 0
    before = s.n_dropped
    for _ in range(25):                                    # then in real time: none dropped
        frames = s.push(np.zeros(320, np.float32))
        assert len(frames) <= 1
    assert s.n_dropped == before and s.next_frame > last + 1
    with pytest.raises(Exception, match="drop_behind_s"):
        StreamConfig(drop_behind_s=0.0)


@pytest.mark.parametrize("stall_s", [0.0, 0.8])
def test_a_stalled_consumer_drops_frames_and_the_take_keeps_every_frame(engine, speech, stall_s):
    """A paced source on a fake clock; at frame 15 the consumer stalls ``stall_s`` (the clock
    jumps, as on a loaded machine): the blocks due meanwhile come in at once and the live
    config drops the frames that fell behind instead of drifting; the run says how far behind
    it was, the take still has every frame (a dropped one holds the frame before it) and the
    whole run's audio is kept. Without a stall nothing is dropped."""
    from memorytalker.studio.live import LIVE_CONFIG

    clock = FakeClock()
    got = []

    def on_frame(f):
        got.append(f)
        if f.index == 15 and stall_s:
            clock.now += stall_s

    run = LiveRun(engine, FileSource(speech, realtime=True, clock=clock, sleep=clock.sleep),
                  on_frame=on_frame, threads=1)
    assert run.config.drop_behind_s == LIVE_CONFIG.drop_behind_s < stall_s or not stall_s
    run.start_recording()
    run.start()
    assert run.wait(60)
    total = n_frames_for(speech.size)
    made = [f.index for f in got]
    assert made == sorted(set(made)) and made[-1] == total - 1
    assert len(made) + run.stats.dropped == total
    np.testing.assert_array_equal(run.audio(), speech)
    take = run.stop_recording()
    assert [f.index for f in take.frames] == list(range(total)) and take.dropped == run.stats.dropped
    if not stall_s:
        assert run.stats.dropped == 0 and run.stats.max_behind_s < 0.1
        return
    assert run.stats.dropped > 0 and run.stats.max_behind_s >= stall_s - 0.05
    first_gap = next(i for i, (a, b) in enumerate(zip(made, made[1:], strict=False)) if b > a + 1)
    held = made[first_gap]
    np.testing.assert_array_equal(take.frames[held + 1].vertices, take.frames[held].vertices)
    assert run.stream.dropped[0][0] == held + 1 > 15


def test_live_run_paced_latency_and_take(engine, speech):
    run = LiveRun(engine, FileSource(speech, realtime=True), overrides=Overrides(style_scale=1.3), threads=1)
    started = threading.Event()
    run.on_frame = lambda f: started.set() if f.index >= 10 else None
    run.start()
    assert started.wait(30)
    run.start_recording()
    assert run.recording
    run.set_overrides(Overrides(style_scale=0.5))
    assert run.wait(60)
    take = run.stop_recording()
    assert take.n_frames >= 10 and take.wav.size == round(take.n_frames * 16000 / 30)
    assert [f.index for f in take.frames] == list(range(take.n_frames))
    # the take's audio is the stream's audio from its first frame on
    first = int(round((run.stats.frames - take.n_frames) * 16000 / 30))
    np.testing.assert_array_equal(take.wav[:1000], speech[first:first + 1000])
    assert take.frames[-1].style_scale == 0.5
    r = take.result(engine)
    assert r.n_frames == take.n_frames
    # paced: no frame can be ready before its look-ahead audio was captured
    lat = np.asarray(run.stats.latency)
    assert lat.size == run.stats.frames and lat.min() >= run.stream.latency_s - 0.025
    run.mark_shown(run.stats.frames - 1)
    assert len(run.stats.shown) == 1


def test_live_run_reports_a_failing_source(engine):
    class Broken(FileSource):
        def read(self, timeout=None):
            raise AudioInputError("the microphone was unplugged")

    ended = []
    run = LiveRun(engine, Broken(np.zeros(1000, np.float32)), on_end=ended.append)
    run.start()
    assert run.wait(10)
    assert ended == ["the microphone was unplugged"] and run.error == ended[0]
    with pytest.raises(Exception, match="not recording"):
        run.stop_recording()


def test_live_mode_drives_the_session(engine, speech):
    """LiveMode over a Session (Qt-free): the session shows the stream's last seconds, the
    overrides reach the stream, a take becomes the clip, the end of the source ends it."""
    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.live import LiveMode
    from memorytalker.studio.session import Session

    s = Session(clock=TimerClock(), engine=engine)
    events = []
    s.subscribe("error", events.append)
    mode = LiveMode(s, window_s=1.0, panel_interval_s=0.0)
    seen = []
    mode.subscribe("frame", seen.append)
    assert mode.start(FileSource(speech, realtime=True, loop=True), StreamConfig(), threads=1)
    deadline = time.monotonic() + 60
    while (not seen or seen[-1].index < 40) and time.monotonic() < deadline:
        mode.poll()
        time.sleep(0.005)
    assert s.audio_path.name == "live" and s.features is None
    assert 2 <= s.result.n_frames <= 30 and s.frame == s.result.n_frames - 1
    assert s.audio.size == round(s.result.n_frames * 16000 / 30)
    s.set_style_scale(0.7)
    mode.start_recording()
    while len(mode.run._rec_frames) < 15 and time.monotonic() < deadline:
        mode.poll()
        time.sleep(0.005)
    assert mode.run.history[-1].style_scale == 0.7
    take = mode.stop_recording()
    assert not mode.running and take.n_frames >= 15
    assert s.audio_path == take.path and s.result.n_frames == take.n_frames and take.missing == 0
    saved, sr = sf.read(str(take.path), dtype="float32")   # on disk: the take's audio
    assert sr == 16000 and saved.shape == take.wav.shape
    np.testing.assert_allclose(saved, np.clip(take.wav, -1, 1), atol=1 / 32767 + 1e-6)
    assert s.features is not None                   # SyncRunner: encoded at once
    # compared like any clip: the take as shown live beside its offline decode
    from memorytalker.studio.compare import Comparison

    comparison = Comparison(s)
    comparison.add_overrides(s.overrides, name="offline")
    assert [p.name for p in comparison.panes][1:] == ["offline"]
    live_v, off_v = comparison.panes[0].result.vertices, comparison.panes[1].result.vertices
    assert live_v.shape == off_v.shape and 0 < np.abs(live_v - off_v).max() < 0.1
    comparison.close()
    s.set_generic(True)
    assert s.result.overrides.generic               # the take decodes offline now
    # a source that ends, ends live mode
    ended = []
    mode.subscribe("ended", ended.append)
    assert mode.start(FileSource(speech[:8000], realtime=False), StreamConfig(), threads=1)
    while mode.running and time.monotonic() < deadline:
        mode.poll()
        time.sleep(0.005)
    assert ended == [None] and not mode.running and not events
    mode.close()


def test_live_mode_without_a_model_or_device():
    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.live import LiveMode
    from memorytalker.studio.session import Session

    s = Session(clock=TimerClock())
    errors = []
    s.subscribe("error", errors.append)
    mode = LiveMode(s)
    assert not mode.start(FileSource(np.zeros(1000, np.float32)))
    assert errors and "checkpoint" in errors[-1] and not mode.running
