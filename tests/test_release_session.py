"""Studio core for release models: .pth opened through the session (converted once, cached),
and the phones each slot fires on from the bundled phone recogniser."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from memorytalker.media.audio import load_audio
from tests.helpers import release_template_obj

DATA = Path(__file__).parent / "data" / "release_tiny"


@pytest.mark.numerics
def test_session_imports_a_release_pth_once(tmp_path, monkeypatch):
    from memorytalker.studio.session import Session

    monkeypatch.setenv("MEMORYTALKER_CACHE", str(tmp_path / "cache"))
    s = Session()
    errors = []
    s.subscribe("error", errors.append)
    s.open_audio(DATA / "clip_2s.wav")
    s.import_release(DATA / "vocaset" / "state_dict.pth", dataset="biwi", template=DATA / "template.npy",
                     hubert_config=DATA / "hubert_config.json")
    assert errors and "PPE.pe has period 30" in errors[-1] and s.engine is None  # nothing changed
    s.import_release(DATA / "vocaset" / "state_dict.pth", dataset="vocaset",
                     template=f"{DATA / 'templates.pkl'}:SUBJ", hubert_config=DATA / "hubert_config.json")
    assert s.engine is not None and s.engine.config.variant == "release"
    assert s.result is not None and s.result.n_frames == 59
    ref = np.load(DATA / "vocaset" / "ref_2s.npz")
    np.testing.assert_allclose(s.result.vertices.reshape(59, -1), ref["vertices"], atol=5e-6)
    cached = list((tmp_path / "cache" / "imported").glob("*.safetensors"))
    assert len(cached) == 1
    stamp = cached[0].stat().st_mtime_ns
    s.import_release(DATA / "vocaset" / "state_dict.pth", dataset="vocaset",
                     template=f"{DATA / 'templates.pkl'}:SUBJ", hubert_config=DATA / "hubert_config.json")
    assert cached[0].stat().st_mtime_ns == stamp  # reused, not converted again


def test_recognised_phones_line_up_in_time():
    from memorytalker.model.recogniser import phone_recogniser, recognised_phones
    from memorytalker.paths import sample_audio
    from memorytalker.phonetics.phones import PHONES
    from memorytalker.studio.inspection import phones_for_slot

    wav = load_audio(sample_audio())[:48000]
    rec = phone_recogniser()
    own = rec.infer(wav)
    labels30 = recognised_phones(wav, own.n_frames, 30.0)
    # at the recogniser's own rate the labels are its arg-max phones
    np.testing.assert_array_equal(labels30, own.content_logits.argmax(1))
    assert len({PHONES[i] for i in labels30}) > 5            # speech: many different phones
    labels25 = recognised_phones(wav, 75, 25.0)              # BIWI rate: frame t at (t + 0.5) / 25 s
    idx = np.floor((np.arange(75) + 0.5) / 25.0 * 30.0).astype(int)
    np.testing.assert_array_equal(labels25, labels30[idx])
    counts = phones_for_slot(own, int(own.key_address[10].argmax()), labels30)
    assert sum(counts.values()) > 0 and set(counts) <= set(PHONES)


@pytest.mark.numerics
def test_comparison_pane_of_a_release_pth(tmp_path, monkeypatch):
    """The comparison opens a release .pth beside the main clip (converted like the session's)."""
    from memorytalker.studio.compare import Comparison
    from memorytalker.studio.session import Session

    monkeypatch.setenv("MEMORYTALKER_CACHE", str(tmp_path / "cache"))
    opts = {"dataset": "vocaset", "template": DATA / "template.npy", "hubert_config": DATA / "hubert_config.json"}
    s = Session()
    s.open_audio(DATA / "clip_2s.wav")
    s.import_release(DATA / "vocaset" / "state_dict.pth", **opts)  # stage 2 in the main window
    cmp = Comparison(s)
    cmp.add_checkpoint(DATA / "vocaset_stage1" / "state_dict.pth", opts)  # its stage 1 beside it
    pane = cmp.panes[-1]
    assert pane.engine.config.variant == "release" and pane.engine.checkpoint.info["stage"] == 1
    assert pane.result.n_frames == s.result.n_frames == 59
    ref = np.load(DATA / "vocaset_stage1" / "ref_2s.npz")
    np.testing.assert_allclose(np.asarray(pane.result.vertices).reshape(59, -1), ref["vertices"], atol=5e-6)


def test_release_pane_of_another_mesh_beside_the_default(tmp_path, monkeypatch):
    """Issue 22: a release VOCASET-topology checkpoint (here 100 vertices) plays as a pane
    beside a default-like model (the 4706-vertex face): each pane on its own mesh, one clock,
    the lip gap where the mesh's lip pairs are known; a template that cannot fit the .pth is
    refused before any conversion."""
    from memorytalker.errors import TemplateError
    from memorytalker.studio.clock import TimerClock
    from memorytalker.studio.compare import Comparison
    from memorytalker.studio.session import Session
    from memorytalker.testing import FakeTime, tiny_checkpoint

    monkeypatch.setenv("MEMORYTALKER_CACHE", str(tmp_path / "cache"))
    s = Session(clock=TimerClock())
    s.open_checkpoint(tiny_checkpoint(tmp_path / "default"))
    s.open_audio(DATA / "clip_2s.wav")
    assert s.result.vertices.shape[1] == 4706
    now = FakeTime()
    cmp = Comparison(s, clock=TimerClock(now))
    errors = []
    cmp.subscribe("error", errors.append)
    opts = {"dataset": "vocaset", "template": release_template_obj(tmp_path),
            "hubert_config": DATA / "hubert_config.json"}
    cmp.add_checkpoint(DATA / "vocaset" / "state_dict.pth", opts)
    assert not errors, errors
    main, rel = cmp.panes
    assert rel.kind == "checkpoint" and rel.engine.config.variant == "release"
    assert (main.n_vertices, rel.n_vertices) == (4706, 100) and not cmp.same_mesh(main, rel)
    assert rel.triangles is not None and rel.triangles.max() < 100 and len(main.triangles) > len(rel.triangles)
    assert [t.shape[1] for t in cmp.triangles()] == [3, 3]
    ref = np.load(DATA / "vocaset" / "ref_2s.npz")
    np.testing.assert_allclose(np.asarray(rel.result.vertices).reshape(59, -1), ref["vertices"], atol=5e-6)
    # one clock over both meshes; the read-outs that compare across meshes
    assert cmp.n_frames == max(main.n_frames, rel.n_frames) == 60
    cmp.play()
    now.t += 1.0
    assert cmp.tick() == 30 and cmp.frames() == [30, 30]
    now.t += 0.97
    cmp.tick()
    assert cmp.frame == 59 and rel.ended and not main.ended and cmp.frames() == [59, 58]
    assert main.lip_gap_at(0) is not None and rel.lip_gap_at(0) is None    # no lip pairs known
    assert rel.has_internals and np.asarray(rel.result.key_address).shape[0] == 59
    # the template is checked against the .pth's vertex count before any (slow) conversion
    import memorytalker.model.release_import as ri

    def no_conversion(*a, **k):  # pragma: no cover - must not be reached
        raise AssertionError("converted before checking the template")

    monkeypatch.setattr(ri, "import_release", no_conversion)
    small = tmp_path / "small.npy"
    np.save(small, np.zeros((12, 3), np.float32))
    with pytest.raises(TemplateError, match="template has 12 vertices, but state_dict.pth animates 100"):
        ri.import_release_cached(DATA / "vocaset" / "state_dict.pth", dataset="vocaset", template=small)
    cmp.add_checkpoint(DATA / "vocaset_stage1" / "state_dict.pth", {**opts, "template": small})
    assert len(cmp.panes) == 2 and "animates 100" in errors[-1]
    cmp.close()
