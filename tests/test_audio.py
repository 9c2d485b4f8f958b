"""Audio loading: every kind of bad input gives a clear AudioError or a correct result."""

import numpy as np
import pytest
import soundfile as sf

from memorytalker.errors import AudioError
from memorytalker.media.audio import SAMPLE_RATE, load_audio, log_mel, mel_filterbank, n_frames_for, validate_waveform
from tests.helpers import tone


@pytest.mark.parametrize("sr", [8000, 16000, 22050, 44100, 48000])
def test_any_sample_rate_is_resampled_to_16k(tmp_path, sr):
    p = tmp_path / "a.wav"
    sf.write(p, tone(0.5, 440.0, sr=sr, amp=0.5, envelope=None), sr)
    wav = load_audio(p)
    assert wav.dtype == np.float32 and wav.ndim == 1
    assert abs(wav.size - SAMPLE_RATE // 2) <= 2
    # the 440 Hz tone survives resampling: spectral peak at 440 Hz (2 Hz bins)
    spec = np.abs(np.fft.rfft(wav))
    assert abs(np.argmax(spec) * SAMPLE_RATE / wav.size - 440.0) < 4.0


def test_stereo_is_mixed_down(tmp_path):
    p = tmp_path / "s.wav"
    left = tone(0.5, 440.0, amp=0.5, envelope=None)
    sf.write(p, np.stack([left, np.zeros_like(left)], axis=1), 16000)
    wav = load_audio(p)
    np.testing.assert_allclose(wav, left / 2, atol=1e-4)


def test_silent_audio_is_fine(tmp_path):
    p = tmp_path / "z.wav"
    sf.write(p, np.zeros(8000, np.float32), 16000)
    assert np.all(load_audio(p) == 0)


@pytest.mark.parametrize("content,expect", [
    (b"", "empty"),
    (b"this is not audio at all" * 10, "not a readable audio file"),
])
def test_bad_files(tmp_path, content, expect):
    p = tmp_path / "bad.wav"
    p.write_bytes(content)
    with pytest.raises(AudioError, match=expect):
        load_audio(p)


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(AudioError, match="no such file"):
        load_audio(tmp_path / "nope.wav")
    with pytest.raises(AudioError, match="folder"):
        load_audio(tmp_path)


def test_wav_with_zero_frames(tmp_path):
    p = tmp_path / "empty.wav"
    sf.write(p, np.zeros(0, np.float32), 16000)
    with pytest.raises(AudioError, match="no audio samples"):
        load_audio(p)


def test_nan_samples_rejected(tmp_path):
    p = tmp_path / "nan.wav"
    x = tone(0.5, 440.0, amp=0.5, envelope=None)
    x[100:110] = np.nan
    sf.write(p, x, 16000, subtype="FLOAT")
    with pytest.raises(AudioError, match="10 of 8000 samples are NaN"):
        load_audio(p)


def test_too_long_rejected_without_decoding(tmp_path):
    p = tmp_path / "long.wav"
    sf.write(p, np.zeros(8000 * 25, np.int16), 8000)  # 25 s
    with pytest.raises(AudioError, match="longer than the limit of 20 s"):
        load_audio(p, max_seconds=20)


def test_validate_int_pcm_and_hot_float():
    n = 600                                   # x 3 samples: 0.11 s, above the minimum length
    x = validate_waveform(np.tile(np.array([0, 16384, -32767], np.int16), n), 16000)
    np.testing.assert_allclose(x, np.tile([0, 0.5, -1.0], n), atol=1e-4)
    y = validate_waveform(np.tile(np.array([0.0, 2.0, -4.0], np.float32), n), 16000)
    np.testing.assert_allclose(y, np.tile([0, 0.5, -1.0], n))


def test_n_frames_for():
    assert n_frames_for(16000, 30) == 30
    assert n_frames_for(8000, 25) == 12  # 12.5 frames: round() takes the even neighbour
    assert n_frames_for(1, 30) == 1


def test_mel_filterbank_matches_librosa():
    librosa = pytest.importorskip("librosa")
    ref = librosa.filters.mel(sr=16000, n_fft=400, n_mels=80)
    np.testing.assert_allclose(mel_filterbank(), ref, rtol=1e-4, atol=1e-6)


def test_log_mel_shape_and_tone_band():
    wav = tone(1.0, 1000.0, amp=0.5, envelope=None)
    mel = log_mel(wav)
    assert mel.shape == (101, 80) and mel.dtype == np.float32
    # the 1 kHz tone's energy lands in the mel band whose centre is nearest 1 kHz
    fb = mel_filterbank()
    band = int(np.argmax(fb[:, int(1000 / 40)]))
    assert abs(int(np.argmax(mel[50])) - band) <= 1
    assert log_mel(np.zeros(1600, np.float32)).max() == pytest.approx(-100.0)


def test_log_mel_of_a_long_clip_runs_in_blocks_with_the_same_numbers(monkeypatch):
    """Blocks keep the temporaries small; short clips are one block (unchanged), longer ones
    equal a one-block pass to float32 round-off."""
    from memorytalker.media import audio

    rng = np.random.default_rng(3)
    wav = (0.1 * rng.standard_normal(SAMPLE_RATE * 3)).astype(np.float32)
    whole = log_mel(wav)
    monkeypatch.setattr(audio, "LOG_MEL_BLOCK", 97)
    blocked = log_mel(wav)
    assert blocked.shape == whole.shape == (301, 80)
    assert np.abs(blocked - whole).max() < 1e-4


def test_audio_file_info_names_the_files_own_format(tmp_path):
    from memorytalker.media.audio import audio_file_info, load_audio

    path = tmp_path / "st48.wav"
    sf.write(path, tone(0.25, 440.0, sr=48000, amp=0.5, envelope=None, channels=2), 48000, subtype="PCM_24")
    info = audio_file_info(path)
    assert (info.sample_rate, info.channels, info.subtype) == (48000, 2, "PCM_24")
    assert info.seconds == pytest.approx(0.25)
    assert info.describe() == "48 kHz stereo -> 16 kHz mono"
    assert load_audio(path).ndim == 1                      # what the model hears: mono 16 kHz
    sf.write(tmp_path / "m.wav", tone(0.5, 440.0, sr=22050, amp=0.5, envelope=None), 22050)
    assert audio_file_info(tmp_path / "m.wav").describe() == "22.05 kHz mono -> 16 kHz mono"
    (tmp_path / "junk.wav").write_text("not audio")
    assert audio_file_info(tmp_path / "junk.wav") is None
