"""The network's parts on small hand-checked cases."""

import math

import pytest
import torch

from memorytalker.config import BackboneConfig, ModelConfig, StyleEncoderConfig
from memorytalker.model import MemoryTalker
from memorytalker.model.decoder import PeriodicPositionalEncoding, alignment_mask
from memorytalker.model.memory import MotionMemory


def _tiny_cfg(**kw):
    return ModelConfig(n_vertices=5, n_slots=4, channels=8, heads=2, ffn=16, dropout=0.0,
                       backbone=BackboneConfig(name="hubert", hidden_dim=6),
                       style=StyleEncoderConfig(bank_size=2, bank_channels=2, channels=8, n_conv_blocks=2,
                                                n_dense_blocks=1, embedding=8), **kw)


def _model_and_content(n_content: int, **kw):
    """A tiny model in eval mode with a non-trivial vertex head, and its content features of
    ``n_content`` random backbone frames."""
    model = MemoryTalker(_tiny_cfg(**kw)).eval()
    torch.nn.init.normal_(model.decoder.head.weight, std=0.1)
    return model, model.content(torch.randn(1, n_content, 6))


def test_alignment_mask_one_and_two_content_frames():
    m = alignment_mask(3, 3)
    assert m.tolist() == [[False, True, True], [True, False, True], [True, True, False]]
    m2 = alignment_mask(2, 4, frames_per_content=2)
    assert m2.tolist() == [[False, False, True, True], [True, True, False, False]]


def test_periodic_encoding_repeats_and_any_length_works():
    ppe = PeriodicPositionalEncoding(8, period=3)
    x = torch.zeros(1, 10000, 8)  # far longer than any table: must not crash
    y = ppe(x)
    assert torch.equal(y[0, 0], y[0, 3]) and torch.equal(y[0, 1], y[0, 9997])
    assert not torch.equal(y[0, 0], y[0, 1])
    assert y[0, 0, 1] == pytest.approx(1.0)  # cos(0)


def test_key_and_value_addresses():
    mem = MotionMemory(3, 2, kappa=2.0)
    with torch.no_grad():
        mem.memory.copy_(torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]))
    key = mem.key_address(torch.tensor([[[0.0, math.log(2) / 2, 0.0]]]))
    assert torch.allclose(key[0, 0], torch.tensor([0.25, 0.5, 0.25]))
    # query along slot 0: cosines (1, 0, -1) -> softmax(2 * cos)
    value = mem.value_address(torch.tensor([[[3.0, 0.0]]]))
    e = torch.exp(torch.tensor([2.0, 0.0, -2.0]))
    assert torch.allclose(value[0, 0], e / e.sum())
    recalled = mem.recall(value, mem.memory)
    assert torch.allclose(recalled[0, 0], (e / e.sum()) @ mem.memory)
    styl = MotionMemory.stylise(mem.memory, torch.tensor([[2.0, 1.0, 0.0]]))
    assert torch.allclose(styl[0], torch.tensor([[2.0, 0.0], [0.0, 1.0], [0.0, 0.0]]))


def test_style_weights_formula_and_override():
    model = MemoryTalker(_tiny_cfg()).eval()
    style = model.style(torch.randn(2, 50, 80) * 10 - 40)
    w = model.style_weights(style)
    assert torch.allclose(w, torch.sigmoid(style.features) * style.scale[:, None])
    w3 = model.style_weights(style, 3.0)
    assert torch.allclose(w3, torch.sigmoid(style.features) * 3.0)


def test_zero_initialised_head_outputs_template_and_memory_is_detached():
    model = MemoryTalker(_tiny_cfg()).eval()
    content = model.content(torch.randn(1, 7, 6))
    out = model.decode(content, None)
    assert out.offsets.shape == (1, 7, 5, 3) and torch.count_nonzero(out.offsets) == 0
    model.train()
    out = model.decode(model.content(torch.randn(1, 7, 6)), None)
    (out.retrieved.sum() + out.offsets.sum()).backward()
    assert model.memory.memory.grad is None  # decoding path never trains the memory


def test_masked_style_pool_ignores_padding():
    model = MemoryTalker(_tiny_cfg()).eval()
    mel = torch.randn(1, 64, 80) * 10 - 40
    padded = torch.cat([mel, torch.full((1, 64, 80), 55.0)], dim=1)
    a = model.style(mel).features
    b = model.style(padded, torch.tensor([64])).features
    unmasked = model.style(padded).features
    # only the conv receptive field at the boundary sees the padding
    assert (a - b).abs().max() < 0.2 * (a - unmasked).abs().max()


def test_no_memory_ablation_ignores_memory():
    model = MemoryTalker(_tiny_cfg(no_memory=True)).eval()
    content = model.content(torch.randn(1, 4, 6))
    assert torch.count_nonzero(model.decode(content, None).retrieved) == 0


def test_long_clips_decode_in_windows_that_match_one_pass_inside():
    """Windowed decoding of a long clip agrees with a single pass (the attention is local)."""
    model, content = _model_and_content(400, max_frames=90, period=30)
    with torch.no_grad():
        windowed = model.decode(content, None).offsets
        inputs = model.decoder_inputs(content, None)
        whole = model.decoder(model.queries(inputs, 0, 400), inputs.text, alignment_mask(400, 400, 1))
    whole = whole.reshape(windowed.shape)
    assert windowed.shape == (1, 400, 5, 3) and torch.isfinite(windowed).all()
    # same scale and strongly correlated with the full-attention pass
    corr = torch.corrcoef(torch.stack([windowed.flatten(), whole.flatten()]))[0, 1]
    assert corr > 0.9


@pytest.mark.parametrize("k", [1, 2])
def test_a_part_of_a_long_clip_decodes_bit_for_bit_like_the_whole(k):
    """decoder_states of any frame range (any windows, cached or not) equals that range of the
    whole clip's states exactly; blending the states before the per-frame head is the old
    blend of the head outputs up to float32 round-off."""
    from memorytalker.model.decoder import window_plan, window_weights

    model, content = _model_and_content(400 * k, max_frames=90, period=30, frames_per_content=k)
    with torch.no_grad():
        inputs = model.decoder_inputs(content, None)
        whole = model.decoder_states(inputs)
        cache: dict = {}
        for a, b in ((0, 1), (59, 61), (60, 150), (133, 134), (300, 400), (0, 400), (399, 400)):
            part = model.decoder_states(inputs, frames=(a, b), cache=cache)
            assert torch.equal(part, whole[:, a:b]), (a, b)
        assert torch.equal(model.decoder_states(inputs, frames=(200, 260)), whole[:, 200:260])
        plan, overlap = window_plan(400, 90, 30)
        assert len(cache) == len(plan) and plan[-1][1] == 400
        # the previous rule: cross-fade the head outputs of the windows
        old = torch.zeros(1, 400, 15)
        norm = torch.zeros(400)
        for i, (s, e) in enumerate(plan):
            w = window_weights(plan, i, overlap, 400)
            old[:, s:e] += model.decoder.head(cache[i]) * w[None, :, None]
            norm[s:e] += w
        old = old / norm[None, :, None]
        new = model.decode(content, None).offsets.reshape(1, 400, 15)
    assert torch.allclose(new, old, rtol=1e-5, atol=1e-6)


def test_two_content_frames_per_mesh_frame_decode_at_mesh_rate():
    """BIWI-style: 25 fps mesh over a 50 Hz content stream -> T mesh frames, not 2T."""
    model, content = _model_and_content(14, frames_per_content=2)
    out = model.decode(content, None)
    assert out.offsets.shape == (1, 7, 5, 3) and out.retrieved.shape == (1, 7, 8)
    pooled = content.at_mesh_rate(2)
    assert torch.allclose(pooled.key_address[0, 3], content.key_address[0, 6:8].mean(0))


def test_memory_skip_makes_the_offsets_linear_in_the_style_weights():
    """model.memory_skip: the head reads states + P recalled. That part is exactly linear in
    w_s, so the head's output moves by head(P recalled) when w_s doubles, on top of what the
    (post-LN) states do. Without the flag the head reads the states alone: old checkpoints."""
    c = 8
    content_in = torch.randn(1, 9, 6)
    torch.manual_seed(0)
    plain = MemoryTalker(_tiny_cfg()).eval()
    assert plain.memory_skip is None and "memory_skip.weight" not in plain.state_dict()
    torch.manual_seed(0)
    model = MemoryTalker(_tiny_cfg(memory_skip=True)).eval()
    assert model.decoder.head.in_features == c and model.memory_skip.weight.shape == (c, c)
    with torch.no_grad():
        torch.nn.init.normal_(model.decoder.head.weight, std=0.1)
        content = model.content(content_in)
        w = torch.rand(1, 4) + 0.5
        outs = {}
        for f in (1.0, 2.0):
            inputs = model.decoder_inputs(content, w * f)
            states = model.decoder_states(inputs)
            feats = model.decode(content, w * f, head=False)
            skip = feats.features - states
            assert torch.allclose(skip, model.memory_skip(feats.retrieved), atol=1e-6)
            outs[f] = skip
        assert torch.count_nonzero(outs[1.0]) > 0
        assert torch.allclose(outs[2.0], 2 * outs[1.0], atol=1e-6)
        feats_plain = plain.decode(plain.content(content_in), w, head=False)
        states_plain = plain.decoder_states(plain.decoder_inputs(plain.content(content_in), w))
    assert torch.equal(feats_plain.features, states_plain)


def test_memory_skip_long_clip_parts_decode_like_the_whole():
    model, content = _model_and_content(300, max_frames=90, period=30, memory_skip=True)
    with torch.no_grad():
        whole = model.decode(content, None).offsets
        inputs = model.decoder_inputs(content, None)
        for a, b in ((0, 1), (59, 61), (150, 300)):
            part = model.decoder.head(model.head_input(model.decoder_states(inputs, frames=(a, b)),
                                                       inputs, slice(a, b)))
            assert torch.allclose(part.reshape(1, b - a, 5, 3), whole[:, a:b], atol=1e-6)
        rows = model.decode(content, None, rows=slice(280, 300)).offsets
    assert torch.equal(rows, whole[:, 280:300])


def test_scale_gain_log_is_centred_on_one_and_bounded():
    f_s = torch.randn(3, 4)
    lin = MemoryTalker(_tiny_cfg())
    assert torch.equal(lin.scale_of(f_s), lin.scale_head(f_s).squeeze(-1))  # the paper's
    model = MemoryTalker(_tiny_cfg(scale_gain="log"))
    with torch.no_grad():
        model.scale_head.weight.zero_()
        assert torch.equal(model.scale_of(f_s), torch.ones(3))
        model.scale_head.weight.fill_(100.0)
        big = model.scale_of(torch.full((1, 4), 10.0))
        small = model.scale_of(torch.full((1, 4), -10.0))
        model.scale_head.weight.fill_(0.1)
        mid = model.scale_of(torch.full((1, 4), 1.0))
    assert float(big) == pytest.approx(4.0) and float(small) == pytest.approx(0.25)
    assert 1.0 < float(mid) < math.exp(0.4)  # exp(B tanh(0.4 / B)) just under exp(0.4)
    style = model.style(torch.randn(2, 50, 80) * 10 - 40)
    assert torch.allclose(model.style_weights(style), torch.sigmoid(style.features) * style.scale[:, None])
    model.set_identity_style()
    assert torch.allclose(model.style_weights(model.style(torch.randn(1, 50, 80))), torch.ones(1, 4))


def test_new_decoder_options_are_checked():
    from memorytalker.errors import MemoryTalkerError

    with pytest.raises(MemoryTalkerError, match="scale_gain 'exp'"):
        _tiny_cfg(scale_gain="exp")
    with pytest.raises(MemoryTalkerError, match="compact-variant"):
        ModelConfig(n_vertices=5, variant="release", memory_skip=True,
                    backbone=BackboneConfig(name="hubert", hidden_dim=6))
    old = ModelConfig(n_vertices=5)  # a config without the keys (old checkpoints): the old model
    assert old.memory_skip is False and old.scale_gain == "linear"
