"""The release's forward pass as the release code computes it: the same-run baseline
of ``bench/inference.py --release``.

Written from ``../shared/design/release.md`` (not from this project's model code): a plain
transformers ``HubertModel`` (the release's ``E_aud.hubert``) and the release's other
operations, float32, eager PyTorch, one pass, on a release-named state dict (what the
release's training scripts save). Nothing of :mod:`memorytalker.model` runs here, so it times
what the release costs on the same machine, weights and clip, under the same load:

    normalised wav (1, N) -> CNN (1, 512, T50) -> interpolate to T = int(T50 / 50 * 30)
    (align_corners) -> feature projection -> encoder -> lm_head (1, T, 32) = txt_logits
    -> txt_proj (1, T, 96) = f_txt;  mel (HTK, power 2, dB) of the normalised wav
    -> AdaIN-VC speaker encoder -> to_style_emb (1, 32) = f_s; w_s = sigmoid(f_s) * to_scale(f_s)
    -> K_txt = softmax(16 * txt_logits); f_m_key = K_txt @ (M_m * w_s)
    -> fusion_layer([f_txt ; f_m_key]) + PPE.pe[:T] -> D_m (memory f_txt, frame t sees audio
    frame t) -> output_proj (1, T, 3V) + template.

VOCASET layout only (the benchmark's model). The mel uses the project's HTK filterbank matrix
(:func:`memorytalker.media.audio.htk_mel_filterbank`, a constant table: torchaudio's
``melscale_fbanks(mel_scale="htk", norm=None)``).
"""

from __future__ import annotations

import time

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

KAPPA = 16.0
HEADS = 4


class ReleaseForward:
    """The release model (stage 2, VOCASET) from its state dict ``sd`` and HuBERT config dict."""

    def __init__(self, sd: dict[str, torch.Tensor], hubert_config: dict, template: np.ndarray) -> None:
        from transformers import HubertConfig, HubertModel

        self.hubert = HubertModel(HubertConfig(**hubert_config)).eval()
        hub = {k[len("E_aud.hubert."):]: v for k, v in sd.items() if k.startswith("E_aud.hubert.")}
        missing, unexpected = self.hubert.load_state_dict(hub, strict=False)
        if missing or unexpected:
            raise ValueError(f"HuBERT weights do not fit: missing {missing}, unexpected {unexpected}")
        self.sd = sd
        c = sd["txt_proj.weight"].shape[0]
        ffn = sd["D_m.layers.0.linear1.weight"].shape[0]
        self.decoder = nn.TransformerDecoder(
            nn.TransformerDecoderLayer(c, HEADS, ffn, 0.1, batch_first=True), 1).eval()
        self.decoder.load_state_dict({k[len("D_m."):]: v for k, v in sd.items() if k.startswith("D_m.")})
        self.template = torch.from_numpy(np.asarray(template, np.float32).reshape(1, -1))
        self.max_frames = int(sd["PPE.pe"].shape[1])  # longer clips crash the release (21 s at 30 fps)

    def _lin(self, name: str, x: torch.Tensor) -> torch.Tensor:
        return F.linear(x, self.sd[f"{name}.weight"], self.sd.get(f"{name}.bias"))

    def _same(self, name: str, x: torch.Tensor, stride: int = 1) -> torch.Tensor:
        """AdaIN-VC's "same" conv: reflect pad (k//2, k//2) for odd k, (k//2, k//2 - 1) for even k."""
        w = self.sd[f"{name}.weight"]
        k = w.shape[-1]
        x = F.pad(x, (k // 2, k // 2 - 1) if k % 2 == 0 else (k // 2, k // 2), mode="reflect")
        return F.conv1d(x, w, self.sd[f"{name}.bias"], stride=stride)

    def style(self, wav: torch.Tensor) -> torch.Tensor:
        """Normalised wav (1, N) -> f_s (1, 32)."""
        from memorytalker.media.audio import htk_mel_filterbank

        spec = torch.stft(wav, 400, 160, 400, window=torch.hann_window(400), center=True, pad_mode="reflect",
                          return_complex=True).abs().pow(2.0)            # (1, 201, F)
        mel = torch.matmul(htk_mel_filterbank().T, spec)                   # (1, 80, F)
        x = 10.0 * torch.log10(torch.clamp(mel, min=1e-10))
        p = "style_encoder.audio_encoder."
        bank = [F.relu(self._same(f"{p}conv_bank.{i}", x)) for i in range(8)]
        out = F.relu(self._same(f"{p}in_conv_layer", torch.cat(bank + [x], dim=1)))
        for i, stride in enumerate((1, 2, 1, 2, 1, 2)):
            y = F.relu(self._same(f"{p}first_conv_layers.{i}", out))
            y = F.relu(self._same(f"{p}second_conv_layers.{i}", y, stride))
            if stride > 1:
                out = F.avg_pool1d(out, stride, ceil_mode=True)
            out = y + out
        out = out.mean(dim=2)
        for i in range(6):
            hidden = F.relu(self._lin(f"{p}first_dense_layers.{i}", out))
            out = out + F.relu(self._lin(f"{p}second_dense_layers.{i}", hidden))
        return self._lin("style_encoder.to_style_emb", self._lin(f"{p}output_layer", out))

    @torch.no_grad()
    def __call__(self, wav_raw: np.ndarray) -> tuple[np.ndarray, dict[str, float]]:
        """Raw 16 kHz clip (N,) float32 -> vertices (T, V, 3) float32 and stage wall times (s)."""
        t0 = time.perf_counter()
        x = np.asarray(wav_raw, np.float32)
        x = torch.from_numpy(((x - x.mean()) / np.sqrt(x.var() + 1e-7)).astype(np.float32))[None]
        conv = self.hubert.feature_extractor(x)                              # (1, 512, T50)
        t1 = time.perf_counter()
        t = int(conv.shape[-1] / 50 * 30)
        feats = F.interpolate(conv, size=t, mode="linear", align_corners=True).transpose(1, 2)
        proj = self.hubert.feature_projection(feats)
        hidden = self.hubert.encoder(proj[0] if isinstance(proj, tuple) else proj).last_hidden_state
        logits = self._lin("E_aud.lm_head", hidden)                           # (1, T, 32)
        f_txt = self._lin("txt_proj", logits)                                 # (1, T, 96)
        t2 = time.perf_counter()
        f_s = self.style(x)
        w_s = (torch.sigmoid(f_s) * F.linear(f_s, self.sd["style_encoder.to_scale.weight"])).mean(0)
        t3 = time.perf_counter()
        key = torch.softmax(KAPPA * logits, dim=-1)
        f_m_key = key @ (self.sd["memory_net.M_m"] * w_s[:, None])
        tgt = self._lin("fusion_layer", torch.cat([f_txt, f_m_key], dim=-1)) + self.sd["PPE.pe"][:, :t]
        mask = ~torch.eye(t, dtype=torch.bool)                                # True = blocked
        out = self._lin("output_proj", self.decoder(tgt, f_txt, memory_mask=mask)) + self.template
        vertices = out[0].reshape(t, -1, 3).numpy()
        t4 = time.perf_counter()
        return vertices, {"backbone": t1 - t0, "content": t2 - t1, "style": t3 - t2, "decode": t4 - t3}
