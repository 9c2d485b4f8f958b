"""Real-speech lip figures: alignment readers, the four figures, and the proxies script."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from memorytalker.data import alignment as AL
from memorytalker.data.speech import VoiceSpec, synthesize
from memorytalker.evaluation import speech_proxies as SP
from memorytalker.media.face import load_face_asset
from memorytalker.phonetics.phones import frame_phone_labels
from memorytalker.phonetics.visemes import SpeakingStyle, arkit_weights
from memorytalker.testing import textgrid_text
from tests.helpers import load_script

needs_speech = pytest.mark.skipif(shutil.which("festival") is None, reason="needs festival")


MFA_TEXTGRID = textgrid_text({
    "words": [(0.0, 0.3, ""), (0.3, 1.0, "mob")],
    "phones": [(0.0, 0.3, ""), (0.3, 0.45, "M"), (0.45, 0.7, "AA1"), (0.7, 1.0, "B")]})


def test_read_alignment_formats(tmp_path):
    want = [("sil", 0.0, 0.3), ("m", 0.3, 0.45), ("aa", 0.45, 0.7), ("b", 0.7, 1.0)]
    (tmp_path / "a.TextGrid").write_text(MFA_TEXTGRID)
    assert AL.read_alignment(tmp_path / "a.TextGrid") == want        # the phones tier, not words
    (tmp_path / "a.txt").write_text("0 0.3 sil\n0.3 0.45 m\n0.45 0.7 AA1\n0.7 1.0 B\n")
    assert AL.read_alignment(tmp_path / "a.txt") == want
    (tmp_path / "a.lab").write_text("0 3000000 sp\n3000000 4500000 m\n4500000 7000000 aa\n7000000 10000000 b\n")
    got = AL.read_alignment(tmp_path / "a.lab")                       # HTK: 100 ns units
    assert [p for p, _, _ in got] == [p for p, _, _ in want]
    assert np.allclose([s for _, s, _ in got], [s for _, s, _ in want])
    (tmp_path / "a.json").write_text(json.dumps({"phones": [list(w) for w in want]}))
    assert AL.read_alignment(tmp_path / "a.json") == want
    for name, body, match in [("x.txt", "0 0.3 sil\n0.3 0.5 qq\n", "neither ARPAbet"),
                              ("y.TextGrid", "File type = \"ooTextFile\"\n", "no tier"),
                              ("z.json", "{broken", "not a TextGrid"),
                              ("s.txt", "0 1 sil\n", "holds no phone")]:
        (tmp_path / name).write_text(body)
        with pytest.raises(AL.AlignmentError, match=match):
            AL.read_alignment(tmp_path / name)
    with pytest.raises(AL.AlignmentError, match="no such alignment file"):
        AL.read_alignment(tmp_path / "missing.TextGrid")


@needs_speech
def test_lip_figures_pass_on_ground_truth_and_fail_on_a_gaping_mouth():
    face = load_face_asset()
    utt = synthesize("Bob bought a big blue balloon. Pam parked far from the farm.",
                     VoiceSpec("festival", "kal_diphone"))
    n = max(1, round(utt.duration_s * 30))
    w = arkit_weights(utt.phones, n, 30.0, SpeakingStyle(), face.blendshape_names)
    gap = 1e3 * face.lip_gap(face.blend(w))
    fig = SP.lip_figures(gap, utt.phones, utt.wav)
    assert len(fig["bilabial_mm"]) >= 8 and fig["bilabial_worst_mm"] < 1.5 and fig["bilabials_ok"] == 1.0
    assert fig["open_vowel_mean_mm"] > 8.0 and len(fig["open_vowel_mm"]) >= 4
    assert fig["leading_silence_max_mm"] is not None and fig["leading_silence_max_mm"] < 2.5
    assert fig["envelope_r"] > 0.3
    assert all(SP.meets(fig).values())
    gaping = gap + 6.0                                      # never closes
    bad = SP.lip_figures(gaping, utt.phones, utt.wav)
    assert bad["bilabial_worst_mm"] > 6 and bad["bilabials_ok"] == 0.0
    assert SP.meets(bad) == {"bilabial_worst_mm": False, "open_vowel_mean_mm": True,
                             "leading_silence_max_mm": False}
    labels = frame_phone_labels(utt.phones, n)
    assert fig["n_frames"] == n == len(labels)


@needs_speech
@pytest.mark.slow
def test_pocketsphinx_alignment_and_the_script(tmp_path):
    pytest.importorskip("pocketsphinx")
    import soundfile as sf

    from memorytalker.testing import tiny_checkpoint

    mod = load_script("real_speech_proxies")
    text = "Please pass me the warm apple pie."
    utt = synthesize(text, VoiceSpec("festival", "ked_diphone"))
    phones = mod.forced_align(utt.wav, text)
    truth = [p for p in utt.phones if p[0] != "sil"]
    got = [p for p in phones if p[0] != "sil"]
    assert [p for p, _, _ in got] == [p for p, _, _ in truth]
    err = np.abs(np.array([s for _, s, _ in got]) - np.array([s for _, s, _ in truth]))
    assert np.median(err) < 0.03 and np.mean(err < 0.06) > 0.8    # 10 ms frames, a few slips
    wav = tmp_path / "clip.wav"
    sf.write(wav, utt.wav, 16000)
    ckpt = tiny_checkpoint(tmp_path / "ck")
    out = tmp_path / "figs.json"
    grid = tmp_path / "clip.TextGrid"
    assert mod.main([str(wav), "--text", text, "--checkpoint", str(ckpt), "--json", str(out),
                     "--save-alignment", str(grid)]) == 0
    res = json.loads(out.read_text())
    fig = res["clips"][str(wav)]
    assert len(fig["bilabial_mm"]) == 6 and fig["n_frames"] == round(utt.duration_s * 30)
    from memorytalker.media.audio import load_audio

    again = mod.forced_align(load_audio(wav), text)             # what the script aligned
    assert AL.read_alignment(grid) == [(p, pytest.approx(s, abs=1e-5), pytest.approx(e, abs=1e-5))
                                       for p, s, e in again]
    assert mod.main([str(wav), "--align", str(grid), "--checkpoint", str(ckpt)]) == 0
    # bad input: one clear line, exit 2
    assert mod.main([str(wav), "--align", str(grid), "--text", text]) == 2
    assert mod.main([str(wav), "--text", "in 1455", "--checkpoint", str(ckpt)]) == 2
    assert mod.main([str(wav), "--text", text, "--json", str(tmp_path / "no" / "f.json")]) == 2
    assert mod.main([]) == 2


@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="needs espeak-ng")
def test_proxy_set_takes_the_voices_of_the_split_it_is_given(tmp_path):
    """--split val screens on the validation voices, the default (test) on the held-out ones."""
    mod = load_script("real_speech_proxies")
    voice = {"engine": "espeak", "pitch": 50, "speed": 175, "amplitude": 100, "formant": 1.0}
    meta = {"speakers": {"S001": {"split": "val", "voice": "en-us+m3", **voice},
                         "S002": {"split": "test", "voice": "en-gb-x-rp", **voice}}}
    (tmp_path / "metadata.json").write_text(json.dumps(meta))
    for split, group, speaker in (("val", "val voices + realism", "S001"),
                                  ("test", "held-out voices + realism", "S002")):
        g, name, wav, phones, _ = next(iter(mod.proxy_clips(tmp_path, split=split)))
        assert (g, name.split()[0]) == (group, speaker)
        assert wav.dtype == np.float32 and len(wav) > 16000 and phones
