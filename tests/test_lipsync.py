"""The lip-sync check of one clip (memorytalker.evaluation.lipsync): phones from an alignment
(words too), a pocketsphinx-aligned transcript or the content head; the failing bilabials and
open vowels; ``memorytalker lipsync`` on a real recording and on synthetic speech; the
studio's Qt-free LipSync model."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from memorytalker.data import alignment as AL
from memorytalker.evaluation import lipsync as LS
from memorytalker.evaluation import speech_proxies as SP
from memorytalker.media.audio import load_audio
from memorytalker.media.face import load_face_asset

DATA = Path(__file__).parent / "data" / "real_speech"
CLIP = DATA / "LJ001-0002.wav"
ALIGNMENT = DATA / "LJ001-0002.phones.json"
TRANSCRIPT = "in being comparatively modern."
needs_festival = pytest.mark.skipif(shutil.which("festival") is None, reason="needs festival")
needs_flite = pytest.mark.skipif(shutil.which("flite") is None, reason="needs flite")


def _cli(argv, capsys):
    from memorytalker import cli

    rc = cli.main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _phones(*rows) -> LS.ClipPhones:
    return LS.ClipPhones(tuple(LS.Phone(*r) for r in rows), "alignment", "test")


# --------------------------------------------------------------------------------------------
# alignments with words
# --------------------------------------------------------------------------------------------
def test_the_real_speech_alignment_is_read_with_its_words():
    rows = AL.read_alignment_words(ALIGNMENT)
    raw = json.loads(ALIGNMENT.read_text())
    assert len(rows) == len(raw) == 23
    assert rows[2] == ("b", 0.14, 0.18, "being")          # [word, ARPAbet PHONE, start, end]
    assert [r[0] for r in rows[6:10]] == ["k", "ah", "m", "p"] and rows[9][3] == "comparatively"
    assert AL.read_alignment(ALIGNMENT) == [r[:3] for r in rows]
    cp = LS.read_phones(ALIGNMENT, 1.9)
    assert cp.source == "alignment" and cp.path == ALIGNMENT and cp.n_words == 4
    assert cp.at(0.55).phone == "m" and cp.at(0.55).word == "comparatively" and cp.at(5.0) is None


def test_pocketsphinx_alternate_pronunciations_and_textgrid_word_tiers(tmp_path):
    p = tmp_path / "a.phones.json"
    p.write_text(json.dumps([["the(2)", "DH", 0.0, 0.03], ["the(2)", "IY1", 0.03, 0.14],
                             ["<sil>", "SIL", 0.14, 0.2], ["book", "B", 0.2, 0.25]]))
    assert AL.read_alignment_words(p) == [("dh", 0.0, 0.03, "the"), ("iy", 0.03, 0.14, "the"),
                                          ("sil", 0.14, 0.2, None), ("b", 0.2, 0.25, "book")]
    grid = tmp_path / "a.TextGrid"
    rows = AL.read_alignment_words(ALIGNMENT)
    AL.write_textgrid(grid, rows, 1.9)
    back = AL.read_alignment_words(grid)
    assert [(r[0], r[3]) for r in back] == [(r[0], r[3]) for r in rows]
    assert np.allclose([r[1] for r in back], [r[1] for r in rows], atol=1e-6)
    assert "words" in grid.read_text() and not list(tmp_path.glob(".*"))     # no temporary left


# --------------------------------------------------------------------------------------------
# transcripts
# --------------------------------------------------------------------------------------------
def test_transcript_words():
    assert LS.transcript_words('The "forty-two line Bible", isn\'t it?') == [
        "the", "forty", "two", "line", "bible", "isn't", "it"]
    with pytest.raises(LS.MemoryTalkerError, match=r"has digits \(1455\)"):
        LS.transcript_words("about 1455")
    with pytest.raises(LS.MemoryTalkerError, match="no words"):
        LS.transcript_words(" -- ")


def test_a_transcript_aligns_into_the_real_speech_alignment():
    """pocketsphinx on the transcript gives the development set's alignment again (the same
    phones, times within 2 frames of 10 ms: the set was aligned from the 22 kHz file)."""
    pytest.importorskip("pocketsphinx")
    cp = LS.align_transcript(load_audio(CLIP), TRANSCRIPT)
    want = [r for r in AL.read_alignment_words(ALIGNMENT) if r[0] != "sil"]
    got = [p for p in cp.phones if p.phone != "sil"]
    assert [(p.phone, p.word) for p in got] == [(r[0], r[3]) for r in want]
    assert np.max(np.abs([p.start_s - r[1] for p, r in zip(got, want, strict=True)])) <= 0.02
    assert cp.source == "transcript" and cp.describe() == "transcript, aligned by pocketsphinx"


@needs_flite
def test_a_word_missing_from_the_dictionary_is_pronounced_by_flite():
    pytest.importorskip("pocketsphinx")
    wav = load_audio(CLIP)
    import pocketsphinx

    word = "komparativelix"
    assert pocketsphinx.Decoder(loglevel="FATAL").lookup_word(word) is None
    cp = LS.align_transcript(wav, f"in being {word} modern")
    assert cp.detail == f"aligned by pocketsphinx (flite pronounced {word})"
    mine = [p for p in cp.phones if p.word == word]
    assert len(mine) >= 8 and "m" in [p.phone for p in mine]
    assert mine[0].start_s == pytest.approx(0.41, abs=0.06)      # where "comparatively" is said


# --------------------------------------------------------------------------------------------
# the check
# --------------------------------------------------------------------------------------------
def test_the_check_lists_bilabials_that_stay_open_and_vowels_that_stay_shut():
    fps = 30.0
    gap = np.full(60, 6.0)
    gap[10:13] = [3.0, 1.2, 3.0]              # the /m/ of frames 9-14 closes at frame 11
    gap[30:34] = 4.0                          # the /p/ of frames 30-33 stays at 4 mm
    gap[45:50] = [5, 9, 12, 9, 5]             # /aa/ opens to 12 mm
    gap[52:56] = 3.0                          # /ae/ never passes 3 mm
    phones = _phones(("sil", 0.0, 0.3), ("m", 0.3, 0.5, "ma"), ("ah", 0.5, 1.0, "ma"),
                     ("p", 1.0, 1.134, "pa"), ("aa", 1.5, 1.667, "pa"), ("ae", 1.734, 1.867))
    wav = np.random.default_rng(0).standard_normal(32000).astype(np.float32) * 0.1
    rep = LS.check_lipsync(gap, phones, wav, fps)
    assert [(e.kind, e.phone.phone, e.frame, e.gap_mm, e.ok) for e in rep.events] == [
        ("bilabial", "m", 11, 1.2, True), ("bilabial", "p", 30, 4.0, False),
        ("open vowel", "aa", 47, 12.0, True), ("open vowel", "ae", 52, 3.0, False)]
    assert [e.phone.phone for e in rep.failures] == ["p", "ae"]
    assert rep.failures[0].time_s == pytest.approx(1.0) and rep.failures[0].phone.word == "pa"
    fig = SP.lip_figures(gap, phones.triples(), wav, fps)          # one place for the figures
    assert rep.figures == fig and fig["bilabials_ok"] == 0.5 and fig["open_vowels_low"] == 0.5
    assert fig["bilabial_median_mm"] == pytest.approx(2.6)
    lines = rep.summary_lines()
    assert lines[0] == "bilabials closed (<= 2.5 mm): 1 of 2 (50%)"
    assert lines[1] == "tightest gap at the bilabials: median 2.60 mm, worst 4.00 mm ('p' of \"pa\" at 1.00 s)"
    assert lines[2].startswith("open vowels, widest gap: mean 7.50 mm over 2") and "1 under 4 mm" in lines[2]
    assert lines[3].startswith("leading silence, widest gap: 6.00 mm")
    table = rep.failure_lines()
    assert table[0].split() == ["time", "frame", "word", "phone", "kind", "gap", "target"]
    assert table[1].split()[:5] == ["1.000", "s", "30", "pa", "p"] and "not closed" in table[1]
    assert "not opened" in table[2] and table[2].split()[3] == "-"          # no word known
    assert rep.event_of(phones.at(1.05)) is rep.failures[0] and rep.event_of(phones.at(0.7)) is None
    js = json.loads(json.dumps(rep.to_json(), default=float))
    assert js["failures"] == 2 and js["events"][1]["frame"] == 30 and js["phones"]["source"] == "alignment"


@needs_festival
def test_ground_truth_of_synthetic_speech_passes_and_an_open_mouth_fails():
    """The synthesiser's exact phones and the lip gap of its ground-truth motion: every
    bilabial closes; the same motion 6 mm more open fails at every bilabial, by name."""
    from memorytalker.data.speech import VoiceSpec, synthesize
    from memorytalker.phonetics.visemes import SpeakingStyle, arkit_weights

    face = load_face_asset()
    utt = synthesize("Bob bought a big blue balloon for mum.", VoiceSpec("festival", "kal_diphone"))
    n = max(1, round(utt.duration_s * 30))
    gap = 1e3 * face.lip_gap(face.blend(arkit_weights(utt.phones, n, 30.0, SpeakingStyle(),
                                                      face.blendshape_names)))
    phones = LS.ClipPhones(tuple(LS.Phone(p, s, e) for p, s, e in utt.phones), "alignment", "synthesiser")
    rep = LS.check_lipsync(gap, phones, utt.wav)
    bil = [e for e in rep.events if e.kind == "bilabial"]
    assert len(bil) >= 8 and all(e.ok for e in bil) and not [e for e in rep.failures if e.kind == "bilabial"]
    bad = LS.check_lipsync(gap + 6.0, phones, utt.wav)
    assert [e.phone.phone for e in bad.failures if e.kind == "bilabial"] == [e.phone.phone for e in bil]
    assert [e.gap_mm for e in bad.failures if e.kind == "bilabial"] == pytest.approx([e.gap_mm + 6.0 for e in bil])


def test_the_lip_gap_of_a_result_is_read_chunk_by_chunk(tmp_path):
    from memorytalker.model.inference import Engine
    from memorytalker.testing import tiny_checkpoint

    engine = Engine.from_checkpoint(tiny_checkpoint(tmp_path / "m", output_scale=0.001))
    res = engine.infer(load_audio(CLIP))
    gap = LS.lip_gap_mm(res)
    want = 1e3 * load_face_asset().lip_gap(np.asarray(res.vertices))
    assert gap.shape == (res.n_frames,) and np.allclose(gap, want, atol=1e-9)
    with pytest.raises(LS.MemoryTalkerError, match="this mesh has 12 vertices"):
        LS.lip_gap_mm(np.zeros((3, 12, 3), np.float32))


# --------------------------------------------------------------------------------------------
# where the phones come from
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def default_run():
    """The bundled default model on the real clip: its engine and result."""
    from memorytalker.model.inference import Engine

    engine = Engine.from_checkpoint(None)
    return engine, engine.infer(load_audio(CLIP))


def test_the_content_head_gives_phones_when_nothing_else_does(default_run, tmp_path):
    from memorytalker.phonetics.phones import PHONES

    engine, res = default_run
    wav = load_audio(CLIP)
    lone = tmp_path / "lone.wav"                       # no alignment beside it
    shutil.copy(CLIP, lone)
    cp = LS.clip_phones(lone, wav, result=res, engine=engine)
    assert cp.source == "content head" and "content logits" in cp.detail and cp.n_words == 0
    # contiguous runs of the arg-max, covering every frame
    assert cp.phones[0].start_s == 0.0 and cp.phones[-1].end_s == pytest.approx(res.n_frames / res.fps)
    assert all(a.end_s == b.start_s and a.phone != b.phone for a, b in zip(cp.phones, cp.phones[1:], strict=False))
    top = np.asarray(res.content_logits).argmax(-1)
    for p in cp.phones:
        k = int(round(p.start_s * res.fps))
        assert PHONES[top[k]] == p.phone
    # the model hears the aligned bilabials (within a frame of the alignment's)
    heard = [p for p in cp.phones if p.phone in ("m", "b", "p")]
    aligned = [r for r in AL.read_alignment(ALIGNMENT) if r[0] in ("m", "b", "p")]
    near = [any(h.start_s - 1 / 30 <= e and s <= h.end_s + 1 / 30 for h in heard) for _, s, e in aligned]
    assert sum(near) >= 2, (heard, aligned)
    # the order: a given alignment, a transcript, the file beside the clip, the content head
    assert LS.clip_phones(CLIP, wav, result=res, engine=engine).source == "alignment"
    with pytest.raises(LS.MemoryTalkerError, match="not both"):
        LS.clip_phones(CLIP, wav, alignment=ALIGNMENT, transcript="in")
    far = tmp_path / "far.phones.json"
    far.write_text(json.dumps([["x", "M", 9.0, 9.2]]))
    with pytest.raises(AL.AlignmentError, match=r"run to 9\.20 s but the clip is 1\.9\d s long"):
        LS.clip_phones(CLIP, wav, alignment=far)


def test_lipsync_command_on_a_real_recording(default_run, tmp_path, capsys):
    """memorytalker lipsync on the real clip finds its alignment beside it, prints the four
    figures and the failures, and writes the same in JSON; the figures are those of the
    proxies' lip_figures on the same prediction."""
    engine, res = default_run
    out = tmp_path / "r.json"
    rc, text, err = _cli(["lipsync", CLIP, "--json", out], capsys)
    assert rc == 0, err
    lines = text.splitlines()
    assert lines[0].startswith("LJ001-0002.wav: 1.9") and \
        "phones from the alignment LJ001-0002.phones.json: 23 phones, 4 words" in lines[0]
    js = json.loads(out.read_text())
    gap = LS.lip_gap_mm(res)
    fig = SP.lip_figures(gap, AL.read_alignment(ALIGNMENT), load_audio(CLIP), res.fps)
    assert js["figures"]["bilabial_mm"] == pytest.approx(fig["bilabial_mm"], abs=1e-3)
    assert [e["phone"] for e in js["events"]] == ["b", "m", "p", "m", "aa"]
    assert [e["word"] for e in js["events"]] == ["being", "comparatively", "comparatively", "modern", "modern"]
    n_closed = sum(g <= 2.5 for g in fig["bilabial_mm"])
    assert f"bilabials closed (<= 2.5 mm): {n_closed} of 4 ({100 * n_closed / 4:.0f}%)" in text
    assert f"median {np.median(fig['bilabial_mm']):.2f} mm, worst {max(fig['bilabial_mm']):.2f} mm" in text
    assert f"mean {fig['open_vowel_mean_mm']:.2f} mm over 1" in text
    assert js["failures"] == sum(not e["ok"] for e in js["events"])
    if js["failures"]:
        assert f"failures: {js['failures']}" in text
        bad = next(e for e in js["events"] if not e["ok"])
        assert any(ln.split()[:3] == [f"{bad['time_s']:.3f}", "s", str(bad["frame"])] for ln in lines)
    else:
        assert "failures: none" in text


def test_lipsync_command_on_synthetic_speech_with_a_transcript(tmp_path, capsys):
    """A synthetic clip (espeak-ng) and its transcript, aligned by pocketsphinx, with a tiny
    model (whose slots are not phones): the source says "transcript", every bilabial of the
    sentence is checked."""
    pytest.importorskip("pocketsphinx")
    if shutil.which("espeak-ng") is None:
        pytest.skip("needs espeak-ng")
    from memorytalker.data.speech import VoiceSpec, synthesize
    from memorytalker.testing import tiny_checkpoint

    text = "Please pass me the warm apple pie."
    utt = synthesize(text, VoiceSpec("espeak", "en-us"))
    wav = tmp_path / "pie.wav"
    sf.write(wav, utt.wav, 16000)
    ckpt = tiny_checkpoint(tmp_path / "m")
    out = tmp_path / "pie.json"
    rc, printed, err = _cli(["lipsync", wav, "--transcript", text, "--checkpoint", ckpt, "--json", out], capsys)
    assert rc == 0, err
    assert "phones from the transcript, aligned by pocketsphinx: " in printed
    js = json.loads(out.read_text())
    assert [e["phone"] for e in js["events"] if e["kind"] == "bilabial"] == ["p", "p", "m", "m", "p", "p"]
    assert js["phones"]["source"] == "transcript"


# --------------------------------------------------------------------------------------------
# the studio's model of it (Qt-free)
# --------------------------------------------------------------------------------------------
def test_the_studio_checks_every_new_result_and_finds_the_alignment_beside_the_clip(tmp_path):
    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.jobs import SyncRunner
    from memorytalker.studio.lipsync import LipSync
    from memorytalker.studio.session import Session
    from memorytalker.testing import tiny_checkpoint

    s = Session(SyncRunner(), TimerClock())
    ls = LipSync(s)
    seen = {"phones": [], "report": []}
    for ev in seen:
        ls.subscribe(ev, seen[ev].append)
    try:
        s.open_checkpoint(tiny_checkpoint(tmp_path / "m", output_scale=0.001))
        s.open_audio(CLIP)
        assert ls.phones.source == "alignment" and ls.phones.path == ALIGNMENT
        rep = ls.report
        assert rep is not None and rep.n_frames == s.n_frames and len(rep.events) == 5
        np.testing.assert_allclose(rep.gap_mm, LS.lip_gap_mm(s.result), atol=1e-9)
        s.set_style_scale(3.0)                               # an override decode: checked again
        assert ls.report is not rep and ls.report.gap_mm.shape == rep.gap_mm.shape
        assert not np.allclose(ls.report.gap_mm, rep.gap_mm)
        ls.use_content_head()                                # the tiny model: the phone recogniser
        assert ls.phones.source == "content head" and "phone recogniser" in ls.phones.detail
        assert ls.report.phones is ls.phones
        assert ls.open_alignment(ALIGNMENT) and ls.phones.source == "alignment"
        far = tmp_path / "far.phones.json"
        far.write_text(json.dumps([["x", "M", 9.0, 9.2]]))
        errors = []
        s.subscribe("error", errors.append)
        assert not ls.open_alignment(far) and "is it this clip's alignment" in errors[-1]
        assert ls.phones.source == "alignment" and ls.phones.path == ALIGNMENT   # kept
        lone = tmp_path / "lone.wav"
        shutil.copy(CLIP, lone)
        s.open_audio(lone)                                   # no alignment beside: the content head
        assert ls.phones.source == "content head" and ls.report.n_frames == s.n_frames
        ls.set_live(True)
        assert ls.report is None and seen["report"][-1] is None
        ls.set_live(False)
        assert ls.report is not None
    finally:
        ls.detach()
        s.close()


def test_a_long_clip_is_checked_once_its_decodes_settle(tmp_path, monkeypatch):
    """Over LONG_CLIP_S, each result waits SETTLE_S on a timer (off the worker pool); only the
    result still current when its timer fires is checked: two quick overrides, one check, of
    the second. (The timers are fired by hand: no wall clock.)"""
    from memorytalker.studio import lipsync as studio_lipsync
    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.jobs import SyncRunner
    from memorytalker.studio.session import Session
    from memorytalker.testing import tiny_checkpoint

    timers = []

    class HandTimer:
        def __init__(self, interval, fn):
            self.interval, self.fn, self.daemon = interval, fn, False

        def start(self):
            timers.append(self)

    monkeypatch.setattr(studio_lipsync, "LONG_CLIP_S", 1.0)      # the 1.9 s clip counts as long
    monkeypatch.setattr(studio_lipsync.threading, "Timer", HandTimer)
    s = Session(SyncRunner(), TimerClock())
    ls = studio_lipsync.LipSync(s)
    reports = []
    ls.subscribe("report", reports.append)
    try:
        s.open_checkpoint(tiny_checkpoint(tmp_path / "m", output_scale=0.001))
        s.open_audio(CLIP)
        assert ls.report is None and len(timers) == 1 and timers[0].interval == studio_lipsync.SETTLE_S
        timers.pop().fn()
        assert ls.report is not None and ls.report.n_frames == s.n_frames
        n = len(reports)
        s.set_style_scale(2.0)
        s.set_style_scale(3.0)
        assert len(timers) == 2 and reports[n:] == []                 # nothing checked yet
        for t in timers:
            t.fn()
        checked = [r for r in reports[n:] if r is not None]
        assert len(checked) == 1                                      # one check, of 3.0
        np.testing.assert_allclose(checked[0].gap_mm, LS.lip_gap_mm(s.result), atol=1e-9)
        assert s.result.overrides.style_scale == 3.0 and ls.report is checked[0]
    finally:
        ls.detach()
        s.close()
