"""Frozen backbone features of a dataset, computed once and cached on disk.

One safetensors file per (corpus, split, backbone): keys ``<id>/hidden`` (T*k, d) at the mesh
fps (k = frames per content frame) and ``<id>/mel`` (F, 80), float16 (compact variant) or
float32 (release variant). The cache is keyed by the backbone's description (name + sha256 +
layer + mode) and by the split's audio files (names, sizes, modification times), so a
different backbone or a regenerated corpus never reads stale features. By default it lives in
the user cache (:func:`default_cache_dir`), never inside the dataset: a read-only dataset works.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path

from safetensors.torch import load_file, save_file

from memorytalker import paths
from memorytalker.errors import MemoryTalkerError
from memorytalker.model.frontend import clip_inputs
from memorytalker.utils.files import atomic_output
from memorytalker.utils.progress import terminal_progress

log = logging.getLogger(__name__)


def default_cache_dir(data_root: str | Path) -> Path:
    """The feature cache of the dataset at ``data_root`` when the run names none:
    ``memorytalker.paths.cache_dir()/features/NAME-HASH`` (HASH of its absolute path)."""
    root = Path(data_root).expanduser().resolve()
    return paths.cache_dir() / "features" / f"{root.name}-{hashlib.sha256(str(root).encode()).hexdigest()[:12]}"


def _audio_stamp(dataset) -> str:
    """A digest of the split's audio files (id, size, modification time): new audio, a new key."""
    h = hashlib.sha256()
    for i in range(len(dataset)):
        info = dataset.info(i)
        try:
            st = os.stat(info.wav_path)
            h.update(f"{info.id}|{st.st_size}|{st.st_mtime_ns}\n".encode())
        except (OSError, TypeError, AttributeError):
            h.update(f"{info.id}|?\n".encode())
    return h.hexdigest()[:12]


def cache_key(backbone_info: dict, fps_factor: int) -> str:
    blob = json.dumps({k: backbone_info.get(k) for k in ("name", "sha256", "layer", "hidden_dim", "mode")},
                      sort_keys=True) + f"|k={fps_factor}|v2"
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def compute_features(seq, backbone, cfg):
    """(hidden (T*k, d) float32 tensor, mel (F, 80) float32 tensor) for one Sequence, with the
    inputs of model config ``cfg`` (``memorytalker.model.frontend.clip_inputs``)."""
    inputs = clip_inputs(cfg, backbone, seq.load_audio(), seq.n_frames)
    return inputs.hidden.float(), inputs.mel.float()


def load_or_compute(dataset, backbone, cache_dir: str | Path, cfg, progress: bool = True) -> dict[str, tuple]:
    """id -> (hidden, mel) float32 tensors for every sequence of ``dataset``, cached on disk.

    ``cfg`` is the model config (its variant and ``frames_per_content`` decide the inputs).
    The release variant's cache holds float32 (its frozen HuBERT CNN features feed a
    transformer that is trained), the compact one's float16.
    """
    info = backbone.describe()
    k = cfg.frames_per_content
    store = (lambda t: t.contiguous()) if cfg.variant == "release" else (lambda t: t.half().contiguous())
    prefix = f"features-{dataset.split}-{info.get('name')}-{cache_key(info, k)}-"
    path = Path(cache_dir) / f"{prefix}{_audio_stamp(dataset)}.safetensors"
    stored: dict = {}
    if path.exists():
        try:
            stored = load_file(str(path))
        except Exception as err:  # noqa: BLE001 - a broken cache is recomputed, never trusted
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
        merged = {**stored, **fresh}
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with atomic_output(path) as tmp:     # unique temp name, removed on every exit
                save_file(merged, str(tmp))
        except (OSError, MemoryTalkerError) as err:   # a cache: the run goes on without it
            log.warning("could not cache the features in %s (%s); they are computed again next "
                        "time", path.parent, getattr(err, "strerror", None) or err)
            return out
        for old in path.parent.glob(f"{prefix}*.safetensors"):   # of older audio: stale
            if old != path:
                old.unlink(missing_ok=True)
        log.info("cached %d clips' features in %s", len(fresh) // 2, path)
    return out
