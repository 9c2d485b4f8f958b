"""Frozen backbone features of a dataset, computed once and cached on disk.

One safetensors file per (corpus, split, backbone): keys ``<id>/hidden`` (T*k, d) at the mesh
fps (k = frames per content frame) and ``<id>/mel`` (F, 80), float16 (compact variant) or
float32 (release variant). The cache is keyed by the backbone's description (name + sha256 +
layer + mode), so a different backbone never reads stale features.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path

log = logging.getLogger(__name__)


def cache_key(backbone_info: dict, fps_factor: int) -> str:
    blob = json.dumps({k: backbone_info.get(k) for k in ("name", "sha256", "layer", "hidden_dim", "mode")},
                      sort_keys=True) + f"|k={fps_factor}|v2"
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def compute_features(seq, backbone, cfg):
    """(hidden (T*k, d) float32 tensor, mel (F, 80) float32 tensor) for one Sequence, with the
    inputs of model config ``cfg`` (``memorytalker.model.frontend.clip_inputs``)."""
    from memorytalker.model.frontend import clip_inputs

    inputs = clip_inputs(cfg, backbone, seq.load_audio(), seq.n_frames)
    return inputs.hidden.float(), inputs.mel.float()


def load_or_compute(dataset, backbone, cache_dir: str | Path, cfg, progress: bool = True) -> dict[str, tuple]:
    """id -> (hidden, mel) float32 tensors for every sequence of ``dataset``, cached on disk.

    ``cfg`` is the model config (its variant and ``frames_per_content`` decide the inputs).
    The release variant's cache holds float32 (its frozen HuBERT CNN features feed a
    transformer that is trained), the compact one's float16.
    """
    from safetensors.torch import load_file, save_file

    from memorytalker.utils.progress import terminal_progress

    info = backbone.describe()
    k = cfg.frames_per_content
    store = (lambda t: t.contiguous()) if cfg.variant == "release" else (lambda t: t.half().contiguous())
    path = Path(cache_dir) / f"features-{dataset.split}-{info.get('name')}-{cache_key(info, k)}.safetensors"
    stored: dict = {}
    if path.exists():
        try:
            stored = load_file(str(path))
        except Exception as err:  # a broken cache is recomputed, never trusted
            log.warning("feature cache %s unreadable (%s); recomputing", path, err)
    out, fresh = {}, {}
    todo = []
    for i in range(len(dataset)):
        sid = dataset.info(i).id
        if f"{sid}/hidden" in stored:
            out[sid] = (stored[f"{sid}/hidden"].float(), stored[f"{sid}/mel"].float())
        else:
            todo.append(i)
    with terminal_progress(progress and bool(todo), unit="clip") as bar:
        bar.start(len(todo), f"features {dataset.split}")
        for i in todo:
            seq = dataset[i]
            hidden, mel = compute_features(seq, backbone, cfg)
            out[seq.id] = (hidden, mel)
            fresh[f"{seq.id}/hidden"] = store(hidden)
            fresh[f"{seq.id}/mel"] = store(mel)
            bar.advance()
    if fresh:
        path.parent.mkdir(parents=True, exist_ok=True)
        merged = {**stored, **fresh}
        from memorytalker.utils.files import atomic_output

        with atomic_output(path) as tmp:     # unique temp name, removed on every exit
            save_file(merged, str(tmp))
        log.info("cached %d clips' features in %s", len(fresh), path)
    return out
