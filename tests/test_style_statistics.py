"""The style encoder's explicit statistics: level follows the gain, tilt and the normalised
input do not; phone rate counts phones per second of speech; the stats path reaches f_s."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from memorytalker.config import StyleEncoderConfig
from memorytalker.media.audio import log_mel
from memorytalker.model.encoders import StyleEncoder, mel_statistics, phone_rate


@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="needs espeak-ng")
def test_level_follows_gain_tilt_follows_effort():
    from memorytalker.data.speech import VoiceSpec, active_rms, synthesize

    utt = synthesize("Bob bought a big blue balloon for his mother.", VoiceSpec("espeak", "en-us+m3"))
    loud = synthesize(utt.text, VoiceSpec("espeak", "en-us+m3", effort_tilt=2.0))
    mels = [torch.from_numpy(log_mel(w))[None] for w in (utt.wav, utt.wav * 0.5, loud.wav)]
    (l0, t0), (l1, t1), (l2, t2) = [mel_statistics(m) for m in mels]
    assert float(l0 - l1) == pytest.approx(20 * np.log10(2), abs=0.2)   # -6 dB of gain
    assert float(t0 - t1) == pytest.approx(0.0, abs=0.05)                # tilt unchanged
    assert float(t2 - t0) > 2.0                                          # effort: brighter
    assert abs(float(l2 - l0)) < 1.0 and active_rms(loud.wav) == pytest.approx(active_rms(utt.wav), rel=0.05)
    enc = StyleEncoder(StyleEncoderConfig(bank_size=2, bank_channels=4, channels=8, n_conv_blocks=2,
                                          n_dense_blocks=1, embedding=8, statistics=True), 5).eval()
    with torch.no_grad():
        enc.stats.weight.normal_()
        a, b = enc(mels[0]), enc(mels[1])
        s0, s1 = enc.statistics(mels[0]), enc.statistics(mels[1])
        # the network part sees the level-normalised mel: a gain barely moves it (the mel's
        # -100 dB floor in silent frames is all that differs), unlike a plain encoder's
        plain = StyleEncoder(StyleEncoderConfig(**{**enc.cfg.__dict__, "statistics": False}), 5).eval()
        plain.load_state_dict({k: v for k, v in enc.state_dict().items() if not k.startswith("stats.")})
        net_gap = (a - enc.stats(s0) - (b - enc.stats(s1))).abs().max()
        plain_gap = (plain(mels[0]) - plain(mels[1])).abs().max()
        assert net_gap < 0.1 * plain_gap
        assert (a - b).abs().max() > 10 * net_gap                        # ... the level still counts


def test_phone_rate():
    logits = torch.full((2, 30, 4), -5.0)
    lab = torch.tensor([[0] * 5 + [1] * 3 + [2] * 3 + [3] * 3 + [0] * 4 + [1] * 6 + [0] * 6,
                        [1] * 10 + [2] * 10 + [0] * 10])
    logits.scatter_(2, lab[..., None], 5.0)
    rate = phone_rate(logits, fps=30.0)
    assert rate[0].item() == pytest.approx(4 / (15 / 30))   # 4 phones in 15 speech frames
    assert rate[1].item() == pytest.approx(2 / (20 / 30))
    mask = torch.ones(2, 30, dtype=torch.bool)
    mask[1, 15:] = False                                    # padding is not speech
    assert phone_rate(logits, mask)[1].item() == pytest.approx(2 / (15 / 30))
