"""Epoch plans: which clips go into which batch, epoch by epoch, for one rank.

An :class:`EpochPlan` yields one epoch's :class:`~memorytalker.training.batch.Batch` es (collated
one at a time, on the device) and keeps the random state of the batch order (``rng``, saved in
``state.pt`` so that ``--resume`` continues it). :class:`LengthBatches` is stage 1's (every clip
once, clips of similar length together), :class:`TripletBatches` stage 2's (anchor, positive,
negative per triplet of the style loss). Under ``torchrun`` every rank gets the same number of
steps (:func:`batches`).
"""

from __future__ import annotations

import random
from collections.abc import Iterator
from typing import Protocol

import torch

from memorytalker.data.samplers import TripletSampler
from memorytalker.training.batch import Batch, Clip, collate
from memorytalker.training.distributed import Dist

__all__ = ["EpochPlan", "LengthBatches", "TripletBatches", "batches"]


class EpochPlan(Protocol):
    """The batches of each epoch; ``rng``: the batch order's random state (in ``state.pt``)."""

    rng: random.Random

    def epoch(self, epoch: int) -> Iterator[Batch]: ...


def batches(n: int, batch_size: int, rng: random.Random, dist_info: Dist, shuffle: bool = True,
            lengths: list[int] | None = None) -> list[list[int]]:
    """Index batches for one epoch; with ``lengths`` clips of similar length are grouped
    (less padding), and the batch order is shuffled."""
    order = list(range(n))
    if shuffle:
        rng.shuffle(order)
    if lengths is not None:  # bucket: sort shuffled windows of 8 batches by length
        span = batch_size * 8
        order = [i for w in range(0, n, span) for i in sorted(order[w:w + span], key=lambda j: lengths[j])]
    chunks = [order[i:i + batch_size] for i in range(0, n, batch_size)]
    if shuffle:
        rng.shuffle(chunks)
    # every rank gets the same number of steps (DDP needs matching collectives)
    steps = len(chunks) // dist_info.world if dist_info.world > 1 else len(chunks)
    return chunks[dist_info.rank::dist_info.world][:steps] if dist_info.world > 1 else chunks


class LengthBatches:
    """Stage 1: every clip once per epoch in batches of ``batch_size``, shuffled by ``rng``,
    clips of similar length together (:func:`batches`); ``k`` hidden rows per mesh frame."""

    def __init__(self, clips: list[Clip], batch_size: int, k: int, device: torch.device,
                 dist_info: Dist, rng: random.Random) -> None:
        self.clips, self.batch_size, self.k, self.device = clips, batch_size, k, device
        self.dist_info, self.rng = dist_info, rng
        self.lengths = [c.n_frames for c in clips]

    def epoch(self, epoch: int) -> Iterator[Batch]:
        plan = batches(len(self.clips), self.batch_size, self.rng, self.dist_info, lengths=self.lengths)
        for idx in plan:
            yield collate([self.clips[i] for i in idx], self.k, self.device)


class _ClipIndex:
    """Adapter giving TripletSampler the speaker of each in-memory clip."""

    def __init__(self, clips: list[Clip]):
        self.clips = clips

    def __len__(self) -> int:
        return len(self.clips)

    def subject_of(self, i: int) -> str:
        return self.clips[i].subject

    def indices_by_subject(self) -> dict[str, list[int]]:
        out: dict[str, list[int]] = {}
        for i, c in enumerate(self.clips):
            out.setdefault(c.subject, []).append(i)
        return out


class TripletBatches:
    """Stage 2: the style triplets of the epoch (:class:`TripletSampler`, seeded by ``seed`` and
    the epoch; this rank's share), ``batch_size // 3`` triplets per batch: the batch's rows are
    the anchors, then the positives, then the negatives (``Batch.n_triplets``). ``rng`` is kept
    in ``state.pt`` like stage 1's, though the triplets do not draw from it."""

    def __init__(self, clips: list[Clip], batch_size: int, k: int, device: torch.device,
                 dist_info: Dist, rng: random.Random, seed: int) -> None:
        self.clips, self.k, self.device, self.rng = clips, k, device, rng
        self.per = max(1, batch_size // 3)
        self.sampler = TripletSampler(_ClipIndex(clips), seed=seed, rank=dist_info.rank,
                                      world_size=dist_info.world)

    def epoch(self, epoch: int) -> Iterator[Batch]:
        triplets = list(self.sampler.epoch(epoch))
        for s in range(len(triplets) // self.per):
            chunk = triplets[s * self.per:(s + 1) * self.per]
            group = [self.clips[t[j]] for j in range(3) for t in chunk]
            yield collate(group, self.k, self.device, n_triplets=len(chunk))
