"""Recording realism: silences and breaths, rooms, noise at a given SNR, band limits, codecs."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from memorytalker.data import realism as R
from memorytalker.data.speech import VoiceSpec, active_rms, synthesize

pytestmark = pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="needs espeak-ng")


@pytest.fixture(scope="module")
def utt():
    return synthesize("Bob may move the map. Father parked far from the farm.",
                      VoiceSpec("espeak", "en-us+m3"))


def test_pad_silence_shifts_phones_and_keeps_them_covering(utt):
    wav, phones, rec = R.pad_silence(utt.wav, utt.phones, np.random.default_rng(0),
                                     lead=(0.5, 0.5), trail=(0.3, 0.3), p_breath=1.0)
    assert len(wav) == len(utt.wav) + 8000 + 4800
    assert rec["lead_silence_s"] == 0.5 and rec["trail_silence_s"] == 0.3
    assert phones[0][0] == "sil" and phones[0][1] == 0.0 and phones[-1][2] == pytest.approx(len(wav) / 16000)
    assert all(a[2] == pytest.approx(b[1]) for a, b in zip(phones[:-1], phones[1:], strict=False))  # no holes
    speech = [p for p in phones if p[0] != "sil"]
    orig = [p for p in utt.phones if p[0] != "sil"]
    assert [p for p, _, _ in speech] == [p for p, _, _ in orig]
    assert speech[0][1] == pytest.approx(orig[0][1] + 0.5)
    b = rec["breath"]
    assert b["start_s"] + b["duration_s"] < speech[0][1]           # before the first phone
    i0, i1 = int(b["start_s"] * 16000), int((b["start_s"] + b["duration_s"]) * 16000)
    level = 20 * np.log10(np.sqrt(np.mean(wav[i0:i1] ** 2)) / active_rms(utt.wav))
    assert -30 < level < -8 and np.all(wav[: i0] == 0)


def test_noise_snr_room_band_and_determinism(utt):
    x = utt.wav.astype(np.float64)
    n = R.noise("pink", len(x), np.random.default_rng(1))
    assert np.sqrt(np.mean(n ** 2)) == pytest.approx(1.0, rel=1e-6)
    for kind in R.NOISE_KINDS:
        assert np.all(np.isfinite(R.noise(kind, 1600, np.random.default_rng(2))))
    ir = R.room_ir(np.random.default_rng(3), rt60=0.5)
    assert ir[0] == 1.0 and len(ir) == 8000
    tail = ir[1:] ** 2
    late = tail[4000:].sum() / tail[:4000].sum()
    assert late < 0.05                                            # decays (-30 dB at half RT60)
    a = R.record(x, np.random.default_rng(5))
    b = R.record(x, np.random.default_rng(5))
    c = R.record(x, np.random.default_rng(6))
    assert a[0].tobytes() == b[0].tobytes() and a[1] == b[1]
    assert a[0].tobytes() != c[0].tobytes()
    for wav, _rec in (a, b, c):
        assert wav.dtype == np.float32 and len(wav) == len(x) and np.abs(wav).max() <= 1.0
    # every step shows up across seeds, with values in the documented ranges
    seen: dict = {}
    for seed in range(40):
        _, rec = R.record(x, np.random.default_rng(seed), codecs=False)
        for k, v in rec.items():
            seen.setdefault(k, []).append(v)
    assert {"room_rt60_s", "noise", "snr_db", "band_hz", "gain_db", "drift_db"} <= set(seen)
    assert 5 <= min(seen["snr_db"]) and max(seen["snr_db"]) <= 30
    assert all(-6 <= g <= 6 for g in seen["gain_db"])


def test_noise_is_added_at_the_asked_snr(utt, monkeypatch):
    x = utt.wav.astype(np.float64)
    monkeypatch.setattr(R, "P_ROOM", 0.0)
    monkeypatch.setattr(R, "P_BAND", 0.0)
    monkeypatch.setattr(R, "P_LEVEL", 0.0)
    monkeypatch.setattr(R, "P_NOISE", 1.0)
    y, rec = R.record(x, np.random.default_rng(7), codecs=False)
    snr = 20 * np.log10(active_rms(x) / np.sqrt(np.mean((y - x) ** 2)))
    assert snr == pytest.approx(rec["snr_db"], abs=0.2)


@pytest.mark.parametrize("codec", sorted(R.CODECS))
def test_codec_roundtrip_is_aligned_and_lossy(utt, codec):
    x = utt.wav.astype(np.float64)
    y = R.codec_roundtrip(x, codec)
    assert len(y) == len(x)
    from scipy.signal import correlate, correlation_lags

    seg = slice(4000, len(x) - 4000)
    corr = correlate(y[seg], x[seg], mode="full", method="fft")
    lags = correlation_lags(len(y[seg]), len(x[seg]), mode="full")
    assert lags[np.argmax(corr)] == 0                              # codec delay removed
    err_db = 10 * np.log10(np.sum(x ** 2) / np.sum((y - x) ** 2))
    assert 2 < err_db < 40                                         # changed, but still speech
    assert R.codec_roundtrip(x, codec).tobytes() == y.tobytes()    # deterministic
