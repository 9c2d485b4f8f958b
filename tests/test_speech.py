"""Speech synthesis: phone symbol coverage, timing accuracy, loudness, errors."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from memorytalker.data import speech as S
from memorytalker.data.sentences import SENTENCES, sentence
from memorytalker.errors import MemoryTalkerError
from memorytalker.phonetics import phones as P

pytestmark = pytest.mark.skipif(
    shutil.which("espeak-ng") is None or shutil.which("flite") is None or shutil.which("festival") is None,
    reason="needs the Debian packages espeak-ng, flite and festival (+ festvox voices)")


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


@pytest.mark.slow
def test_espeak_symbols_of_all_sentences_are_mapped():
    """Every symbol espeak emits for the 80 sentences (all eight accents) is in the map."""
    from memorytalker.data.voices import ESPEAK_ACCENTS

    eng = S._Espeak.get()
    seen: set[str] = set()
    for voice in ESPEAK_ACCENTS:
        for text in SENTENCES:
            _, raw = eng.synth(text, voice, 50, 175)
            seen |= {sym for sym, _, _ in raw}
    missing = sorted(s for s in seen if s not in P.ESPEAK_MAP)
    assert not missing, f"espeak symbols not in ESPEAK_MAP: {missing}"
    assert {"p", "b", "m", "u:", "A:"} <= seen


@pytest.mark.slow
def test_flite_and_festival_symbols_are_mapped():
    seen: set[str] = set()
    for n in range(1, 81, 8):              # 10 sentences, one voice: ~1 s
        _, _, raw = S._synth_flite(sentence(n), S.VoiceSpec("flite", "rms"), 1.0)
        seen |= {sym for sym, _, _ in raw}
    for sym in seen:
        P.map_symbol(sym, "flite")         # raises if unmapped
    assert "pau" in seen and "b" in seen
    for voice in ("kal_diphone", "cmu_us_slt_arctic_hts"):  # one process each, ~1 s
        made = S._synth_festival_many([sentence(n) for n in range(1, 81, 4)],
                                      S.VoiceSpec("festival", voice), 1.0)
        fest = {sym for _, _, raw in made for sym, _, _ in raw}
        for sym in fest:
            P.map_symbol(sym, "festival")
        assert {"pau", "m", "b", "p", "aa"} <= fest


@pytest.mark.parametrize("voice", ["kal_diphone", "ked_diphone", "cmu_us_slt_arctic_hts"])
def test_festival_phone_starts_match_energy_onsets(voice):
    """Festival's Segment times: after each pause the next phone starts where the energy
    rises (within 40 ms); one process serves several texts; 16 kHz out."""
    texts = ["Oh no. Ruth ran away. Mabel saw me.", "Please pass me the warm apple pie."]
    utts = S.synthesize_many(texts, S.VoiceSpec("festival", voice))
    assert [u.text for u in utts] == texts
    assert utts[1].duration_s > 1.5 and utts[0].duration_s > 2.0
    checked = 0
    for utt in utts:
        _check_timings(utt)
        assert utt.sample_rate == 16000
        assert utt.phones[0][1] == 0.0 and utt.phones[-1][2] == pytest.approx(utt.duration_s)
        for (p, s, _e), nxt in zip(utt.phones[:-1], utt.phones[1:], strict=False):
            if p == "sil" and nxt[0] not in ("sil", "p", "t", "k", "b", "d", "g"):
                onset = _onset_after(utt.wav, s, nxt[1] + 0.03)
                assert abs(onset - nxt[1]) < 0.04, (voice, nxt, onset)
                checked += 1
    assert checked >= 2


def _median_f0(wav: np.ndarray, sr: int = 16000) -> float:
    from memorytalker.media.pitch import yin

    return float(np.median(yin(wav, fmin=60, fmax=400, sr=sr, frame_length=1024)))


def test_formant_tilt_and_8khz_voice():
    text = sentence(2)
    base = S.synthesize(text, S.VoiceSpec("espeak", "en-us+m3"))
    big = S.synthesize(text, S.VoiceSpec("espeak", "en-us+m3", formant=0.85))
    small = S.synthesize(text, S.VoiceSpec("espeak", "en-us+m3", formant=1.18))
    for u in (big, small):
        _check_timings(u)
        assert u.duration_s == pytest.approx(base.duration_s, rel=0.1)   # duration as asked
    f0 = [_median_f0(u.wav) for u in (big, base, small)]
    assert f0[1] / f0[0] == pytest.approx(1 / 0.85, rel=0.1)            # f0 (and formants) x r
    assert f0[2] / f0[1] == pytest.approx(1.18, rel=0.1)
    # effort tilt: more high- than low-frequency energy, same active level
    bright = S.synthesize(text, S.VoiceSpec("espeak", "en-us+m3", effort_tilt=3.0))
    dull = S.synthesize(text, S.VoiceSpec("espeak", "en-us+m3", effort_tilt=-3.0))

    def hf_lf_db(w):
        spec = np.abs(np.fft.rfft(w)) ** 2
        f = np.fft.rfftfreq(len(w), 1 / 16000)
        return 10 * np.log10(spec[(f > 3000) & (f < 6000)].sum() / spec[(f > 100) & (f < 400)].sum())

    # gain(f) = tilt * clip(log2(f / 1 kHz), -2, 2) / 2: about +1.8 and -1.9 octaves (x tilt / 2)
    # in the two bands, for tilt +3 and -3: 2 * 3 * 3.7 / 2 = 11.1 dB
    assert hf_lf_db(bright.wav) - hf_lf_db(dull.wav) == pytest.approx(11.1, abs=1.5)
    assert S.active_rms(bright.wav) == pytest.approx(S.active_rms(dull.wav), rel=0.05)
    kal = S.synthesize(text, S.VoiceSpec("flite", "kal"))    # the voice writes 8 kHz
    _check_timings(kal)
    assert kal.sample_rate == 16000 and kal.duration_s > 1.5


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
    for (p, s, _e), nxt in zip(ph[:-1], ph[1:], strict=False):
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
        S.synthesize("hello", S.VoiceSpec("flite", "kal32"))
    with pytest.raises(MemoryTalkerError, match="not supported"):
        S.synthesize("hello", S.VoiceSpec("festival", "rab_diphone"))
    with pytest.raises(MemoryTalkerError, match="empty"):
        S.synthesize("  ", S.VoiceSpec())
    with pytest.raises(MemoryTalkerError, match="engine"):
        S.VoiceSpec("mbrola", "us1")
    with pytest.raises(MemoryTalkerError, match="pitch"):
        S.VoiceSpec(pitch=120)
    with pytest.raises(MemoryTalkerError, match="formant"):
        S.VoiceSpec(formant=2.0)
    with pytest.raises(MemoryTalkerError, match="effort_tilt"):
        S.VoiceSpec(effort_tilt=40)
    monkeypatch.setattr(S._Espeak, "_instance", None)
    monkeypatch.setattr(S.ctypes, "CDLL", lambda name: (_ for _ in ()).throw(OSError(name)))
    with pytest.raises(MemoryTalkerError, match="apt-get install espeak-ng"):
        S.synthesize("hello", S.VoiceSpec("espeak", "en-us"))
    monkeypatch.setattr(S.shutil, "which", lambda name: None)
    with pytest.raises(MemoryTalkerError, match="apt-get install flite"):
        S.synthesize("hello", S.VoiceSpec("flite", "rms"))
    with pytest.raises(MemoryTalkerError, match="apt-get install festival"):
        S.synthesize("hello", S.VoiceSpec("festival", "kal_diphone"))
