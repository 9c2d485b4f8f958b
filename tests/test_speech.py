"""Speech synthesis: phone symbol coverage, timing accuracy, loudness, errors."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from memorytalker.data import phones as P
from memorytalker.data import speech as S
from memorytalker.data.sentences import SENTENCES, sentence
from memorytalker.errors import MemoryTalkerError

pytestmark = pytest.mark.skipif(shutil.which("espeak-ng") is None or shutil.which("flite") is None,
                                reason="needs the Debian packages espeak-ng and flite")


def _check_timings(utt: S.Utterance, tol: float = 1e-6) -> None:
    dur = utt.duration_s
    for seq in (utt.raw_phones, utt.phones):
        assert seq, "no phones"
        starts = np.array([s for _, s, _ in seq])
        ends = np.array([e for _, _, e in seq])
        assert np.all(ends > starts)
        assert np.all(starts[1:] >= ends[:-1] - tol), "phones overlap or go back in time"
        assert starts[0] >= 0 and ends[-1] <= dur + tol
    assert utt.wav.dtype == np.float32 and utt.wav.ndim == 1
    assert np.all(np.isfinite(utt.wav)) and np.abs(utt.wav).max() <= 1.0


def test_espeak_symbols_of_all_sentences_are_mapped():
    """Every symbol espeak emits for the 40 sentences (US and British voices) is in the map."""
    eng = S._Espeak.get()
    seen: set[str] = set()
    for voice in ("en-us", "en"):
        for text in SENTENCES:
            _, raw = eng.synth(text, voice, 50, 175)
            seen |= {sym for sym, _, _ in raw}
    missing = sorted(s for s in seen if s not in P.ESPEAK_MAP)
    assert not missing, f"espeak symbols not in ESPEAK_MAP: {missing}"
    assert {"p", "b", "m", "u:", "A:"} <= seen


def test_flite_symbols_are_mapped():
    seen: set[str] = set()
    for n in range(1, 41, 4):              # 10 sentences, one voice: ~1 s
        _, raw = S._synth_flite(sentence(n), S.VoiceSpec("flite", "rms"))
        seen |= {sym for sym, _, _ in raw}
    for sym in seen:
        P.map_symbol(sym, "flite")         # raises if unmapped
    assert "pau" in seen and "b" in seen


def _frame_rms(wav: np.ndarray, sr: int = 16000) -> tuple[np.ndarray, int, int]:
    hop, win = sr // 400, sr // 100           # 2.5 ms hop, 10 ms window
    rms = np.array([np.sqrt(np.mean(wav[i:i + win] ** 2)) for i in range(0, len(wav) - win, hop)])
    return rms, hop, win


def _onset_after(wav: np.ndarray, t0: float, t1: float, sr: int = 16000) -> float:
    """Time (s) where the energy rises again after its minimum in [t0, t1]: the first
    10 ms window centre above -40 dB of the utterance's loudest window."""
    rms, hop, win = _frame_rms(wav, sr)
    centres = (np.arange(len(rms)) * hop + win / 2) / sr
    inside = np.flatnonzero((centres >= t0) & (centres <= t1))
    k0 = inside[np.argmin(rms[inside])]
    k = k0 + int(np.argmax(rms[k0:] > rms.max() * 0.01))
    return float(centres[k])


@pytest.mark.parametrize("voice", ["en-us+m3", "en+f2"])
def test_espeak_phone_starts_match_energy_onsets(voice):
    """After each pause (utterance start included), the next phone starts where the audio
    energy rises, within 30 ms (espeak's event sample indices are exact)."""
    utt = S.synthesize("Oh no. Ruth ran away. Mabel saw me.", S.VoiceSpec("espeak", voice))
    _check_timings(utt)
    ph = [("sil", 0.0, utt.phones[0][1])] + utt.phones if utt.phones[0][1] > 0 else utt.phones
    checked = 0
    for (p, s, e), nxt in zip(ph[:-1], ph[1:]):
        if p == "sil" and nxt[0] != "sil":
            onset = _onset_after(utt.wav, s, nxt[1] + 0.02)
            assert abs(onset - nxt[1]) < 0.03, (nxt, onset)
            checked += 1
    assert checked >= 2


@pytest.mark.parametrize("number", [12, 17, 23])
def test_espeak_timings_exact(number):
    utt = S.synthesize(sentence(number), S.VoiceSpec("espeak", "en-us+m3", 45, 170, 100))
    _check_timings(utt)
    first = next(p for p in utt.phones if p[0] != "sil")
    assert first[0] in P.VOWELS | {"r", "w", "y", "l"}          # these sentences start voiced
    assert abs(first[1] - _onset_after(utt.wav, 0.0, first[1] + 0.02)) < 0.03
    # the last phone is the final pause
    assert utt.phones[-1][0] == "sil"


def test_flite_timings_and_speed():
    text = sentence(2)
    slow = S.synthesize(text, S.VoiceSpec("flite", "slt", 50, 120, 100))
    fast = S.synthesize(text, S.VoiceSpec("flite", "slt", 50, 240, 100))
    for u in (slow, fast):
        _check_timings(u)
        assert u.raw_phones[-1][2] == pytest.approx(u.duration_s)
    assert fast.duration_s < 0.65 * slow.duration_s
    # rms pitch shift by resampling keeps the asked duration and scales phone times with it
    lo = S.synthesize(text, S.VoiceSpec("flite", "rms", 20, 175, 100))
    hi = S.synthesize(text, S.VoiceSpec("flite", "rms", 80, 175, 100))
    _check_timings(lo)
    _check_timings(hi)
    assert hi.duration_s == pytest.approx(lo.duration_s, rel=0.08)
    assert [p for p, _, _ in lo.raw_phones] == [p for p, _, _ in hi.raw_phones]


@pytest.mark.parametrize("engine,voice", [("espeak", "en+f2"), ("flite", "rms")])
def test_loudness_knob(engine, voice):
    quiet = S.synthesize(sentence(8), S.VoiceSpec(engine, voice, 50, 175, 60))
    loud = S.synthesize(sentence(8), S.VoiceSpec(engine, voice, 50, 175, 150))
    for u, amp in ((quiet, 60), (loud, 150)):
        assert 20 * np.log10(S.active_rms(u.wav)) == pytest.approx(S.level_dbfs(amp), abs=0.3)
    gain_db = 20 * np.log10(S.active_rms(loud.wav) / S.active_rms(quiet.wav))
    assert gain_db == pytest.approx(20 * np.log10(150 / 60), abs=0.3)


def test_errors(monkeypatch):
    with pytest.raises(MemoryTalkerError, match="no voice"):
        S.synthesize("hello", S.VoiceSpec("espeak", "xx-nonexistent"))
    with pytest.raises(MemoryTalkerError, match="not supported"):
        S.synthesize("hello", S.VoiceSpec("flite", "kal16"))
    with pytest.raises(MemoryTalkerError, match="empty"):
        S.synthesize("  ", S.VoiceSpec())
    with pytest.raises(MemoryTalkerError, match="engine"):
        S.VoiceSpec("festival", "x")
    with pytest.raises(MemoryTalkerError, match="pitch"):
        S.VoiceSpec(pitch=120)
    monkeypatch.setattr(S._Espeak, "_instance", None)
    monkeypatch.setattr(S.ctypes, "CDLL", lambda name: (_ for _ in ()).throw(OSError(name)))
    with pytest.raises(MemoryTalkerError, match="apt-get install espeak-ng"):
        S.synthesize("hello", S.VoiceSpec("espeak", "en-us"))
    monkeypatch.setattr(S.shutil, "which", lambda name: None)
    with pytest.raises(MemoryTalkerError, match="apt-get install flite"):
        S.synthesize("hello", S.VoiceSpec("flite", "rms"))
