"""Stage-2 triplet sampler: (anchor, positive, negative) item indices for the style loss.

Anchor and positive are two different utterances of the same speaker; the negative is an
utterance of another speaker (random mining, as in the MemoryTalker release). One epoch has one
triplet per eligible anchor (every item whose speaker has at least two utterances), in a random
order; positives and negatives are drawn afresh each epoch. Everything is a function of
``(seed, epoch)``, so every DistributedDataParallel rank builds the same global list and takes
its own slice ``[rank::world_size]`` (the list is padded by wrapping around so that every rank
gets the same count, like ``torch.utils.data.DistributedSampler``).

Each triplet is a 3-tuple of ints, so the sampler can serve as a DataLoader ``batch_sampler``
(each "batch" is then ``[ds[a], ds[p], ds[n]]``).
"""

from __future__ import annotations

import logging
from collections.abc import Hashable, Iterator, Sequence
from typing import Any

import numpy as np

from memorytalker.errors import DatasetError

log = logging.getLogger(__name__)

Triplet = tuple[int, int, int]


def _labels_of(dataset: Any) -> list[Hashable]:
    """Speaker label per item: ``dataset.item_subjects``, ``subject_of(i)``, or a plain list."""
    if hasattr(dataset, "item_subjects"):
        return list(dataset.item_subjects)
    if hasattr(dataset, "subject_of"):
        return [dataset.subject_of(i) for i in range(len(dataset))]
    return list(dataset)


class TripletSampler:
    """Random (anchor, positive, negative) index triplets, deterministic for a seed.

    Args:
        dataset: a :class:`~memorytalker.data.datasets.TalkingFaceDataset` (its
            ``item_subjects`` are read; no vertices are loaded) or a sequence with one speaker
            label per item.
        seed: base seed; epoch ``e`` uses ``numpy.random.default_rng([seed, e])``.
        rank, world_size: this process's share for distributed training.
        drop_last: drop the tail instead of padding so that the count divides ``world_size``.
        negative: ``"speaker"`` (default) picks another speaker uniformly, then one of their
            utterances uniformly (every speaker equally often); ``"utterance"`` picks uniformly
            among all utterances of other speakers (speakers weighted by their size).

    Raises DatasetError when no triplet exists (fewer than two speakers, or no speaker with
    two utterances).
    """

    def __init__(self, dataset: Any, seed: int = 0, *, rank: int = 0, world_size: int = 1,
                 drop_last: bool = False, negative: str = "speaker") -> None:
        if world_size < 1 or not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} / world_size {world_size} is not a valid split")
        if negative not in ("speaker", "utterance"):
            raise ValueError(f"negative must be 'speaker' or 'utterance', not {negative!r}")
        labels = _labels_of(dataset)
        by_speaker: dict[Hashable, list[int]] = {}
        for i, lab in enumerate(labels):
            by_speaker.setdefault(lab, []).append(i)
        if len(by_speaker) < 2:
            raise DatasetError(f"the style triplet loss needs utterances of at least two "
                               f"speakers; the dataset has {len(by_speaker)}")
        self._labels = labels
        self._speakers = list(by_speaker)
        self._speaker_id = np.array([self._speakers.index(lab) for lab in labels], dtype=np.int64)
        self._by_speaker = [np.array(by_speaker[s], dtype=np.int64) for s in self._speakers]
        self._anchors = np.array([i for i, lab in enumerate(labels)
                                  if len(by_speaker[lab]) >= 2], dtype=np.int64)
        if self._anchors.size == 0:
            raise DatasetError("the style triplet loss needs a speaker with at least two "
                               "utterances; every speaker in the dataset has one")
        single = [s for s in self._speakers if len(by_speaker[s]) < 2]
        if single:
            log.info("speakers with one utterance serve only as negatives: %s", single)
        self.seed = int(seed)
        self.rank = int(rank)
        self.world_size = int(world_size)
        self.drop_last = bool(drop_last)
        self.negative = negative
        self.current_epoch = 0
        self._triplets: list[Triplet] = self._build(0)

    # -- epochs ------------------------------------------------------------------------------
    def epoch(self, n: int) -> TripletSampler:
        """Switch to epoch ``n`` (re-draws order, positives and negatives); returns self."""
        self.current_epoch = int(n)
        self._triplets = self._build(self.current_epoch)
        return self

    def set_epoch(self, n: int) -> None:
        """``DistributedSampler``-style alias of :meth:`epoch`."""
        self.epoch(n)

    def _global(self, n: int) -> list[Triplet]:
        rng = np.random.default_rng([self.seed, n])
        order = rng.permutation(self._anchors)
        n_spk = len(self._speakers)
        out: list[Triplet] = []
        for a in order:
            sa = int(self._speaker_id[a])
            same = self._by_speaker[sa]
            # a different utterance of the same speaker: draw among the others
            k = int(rng.integers(len(same) - 1))
            pos_pool = same[same != a]
            p = int(pos_pool[k])
            if self.negative == "speaker":
                sn = int(rng.integers(n_spk - 1))
                sn = sn + 1 if sn >= sa else sn
                pool = self._by_speaker[sn]
                neg = int(pool[int(rng.integers(len(pool)))])
            else:
                n_other = len(self._labels) - len(same)
                j = int(rng.integers(n_other))
                others = np.flatnonzero(self._speaker_id != sa)
                neg = int(others[j])
            out.append((int(a), p, neg))
        return out

    def _build(self, n: int) -> list[Triplet]:
        trip = self._global(n)
        w = self.world_size
        if self.drop_last:
            trip = trip[: len(trip) - len(trip) % w]
        elif len(trip) % w:
            pad = w - len(trip) % w
            trip = trip + (trip * (pad // len(trip) + 1))[:pad]
        return trip[self.rank::w]

    # -- sequence protocol -------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._triplets)

    def __getitem__(self, i: int) -> Triplet:
        return self._triplets[i]

    def __iter__(self) -> Iterator[Triplet]:
        return iter(list(self._triplets))

    @property
    def triplets(self) -> Sequence[Triplet]:
        """This rank's triplets for the current epoch."""
        return tuple(self._triplets)

    def __repr__(self) -> str:
        return (f"TripletSampler(speakers={len(self._speakers)}, anchors={len(self._anchors)}, "
                f"seed={self.seed}, epoch={self.current_epoch}, rank={self.rank}/"
                f"{self.world_size}, len={len(self)})")
