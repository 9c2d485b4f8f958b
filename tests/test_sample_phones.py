"""The bundled sample clips carry their phone timings (``assets/audio/CLIP.phones.json``)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from memorytalker.data.alignment import read_alignment
from memorytalker.errors import MemoryTalkerError
from memorytalker.paths import assets_dir, sample_audio
from memorytalker.studio import inspection as ins
from tests.helpers import load_script


@pytest.mark.parametrize("clip", ["sample.wav", "sample_quiet.wav"])
def test_the_samples_have_phone_timings_the_studio_reads(clip):
    """phones_for_audio (the slot inspector's source) finds the sidecar: phones of the
    inventory covering the whole clip without holes, silence in the padding, the sentence's
    bilabials (m, p, b) and open vowels there."""
    import soundfile as sf

    wav = assets_dir() / "audio" / clip
    phones = ins.phones_for_audio(wav)
    assert phones is not None and phones == read_alignment(wav.with_name(wav.stem + ".phones.json"))
    duration = sf.info(str(wav)).frames / 16000
    assert phones[0][0] == "sil" and phones[-1][0] == "sil" and phones[0][1] == 0.0
    assert phones[-1][2] == pytest.approx(duration, abs=1e-5)
    assert all(a[2] == b[1] for a, b in zip(phones, phones[1:], strict=False))          # no holes
    spoken = [p for p, _, _ in phones if p != "sil"]
    assert spoken[:3] == ["m", "eh", "m"] and {"p", "b", "m", "ae", "ay"} <= set(spoken)
    assert 0.25 <= phones[1][1] < 0.6                                     # speech after the lead
    assert sample_audio().name == "sample.wav"


@pytest.mark.skipif(shutil.which("espeak-ng") is None or shutil.which("flite") is None,
                    reason="needs espeak-ng and flite")
def test_the_sidecars_are_what_the_synthesiser_gives(tmp_path):
    """scripts/build_sample_phones.py makes the clips again from their text and voices; the
    synthesis is the committed wav (to one PCM16 step) and the committed sidecars are its
    phone times; a clip that is another synthesis is refused."""
    import soundfile as sf

    build = load_script("build_sample_phones")
    assert build.main(["--check"]) == 0
    doc = json.loads((assets_dir() / "audio" / "sample.phones.json").read_text())
    assert doc["text"] == build.TEXT and doc["voice"]["voice"] == "en-us+m2"
    other = tmp_path / "sample.wav"
    x, sr = sf.read(sample_audio(), dtype="float32")
    sf.write(other, np.roll(x, 160), sr, subtype="PCM_16")               # 10 ms later
    with pytest.raises(MemoryTalkerError, match="not this text and voice"):
        build.sample_alignment(other, build.VOICES["sample.wav"])


def test_real_speech_proxies_run_on_the_sample_with_its_sidecar(tmp_path, capsys):
    """The proxies script takes the sidecar when no --align/--text is given."""
    out = tmp_path / "fig.json"
    assert load_script("real_speech_proxies").main([str(sample_audio()), "--json", str(out)]) == 0
    fig = json.loads(out.read_text())["clips"][str(sample_audio())]
    assert fig["bilabial_mm"] and all(np.isfinite(v) for v in fig["bilabial_mm"])
    assert "bilabials (tightest frame, mm)" in capsys.readouterr().out
