"""TripletSampler properties: same speaker / different utterance / other speaker, determinism,
epochs and the distributed split."""

from __future__ import annotations

from collections import Counter

import pytest

from memorytalker.data.samplers import TripletSampler
from memorytalker.errors import DatasetError

LABELS = ["a"] * 5 + ["b"] * 3 + ["c"] * 4 + ["d"]  # d: a single utterance


def _check(labels, triplets):
    for a, p, n in triplets:
        assert labels[a] == labels[p], (a, p)
        assert a != p
        assert labels[n] != labels[a], (a, n)


def test_triplet_properties():
    s = TripletSampler(LABELS, seed=1)
    trip = list(s)
    _check(LABELS, trip)
    # one triplet per eligible anchor: every item except the single-utterance speaker's
    assert sorted(a for a, _, _ in trip) == list(range(12))
    assert len(s) == 12 and s[0] == trip[0]
    assert all(isinstance(x, int) for t in trip for x in t)


def test_many_epochs_cover_positives_and_negatives():
    s = TripletSampler(LABELS, seed=0)
    negs, pos_of_0 = Counter(), set()
    for e in range(200):
        for a, p, n in s.epoch(e):
            _check(LABELS, [(a, p, n)])
            if a == 0:
                pos_of_0.add(p)
            negs[LABELS[n]] += 1
    assert pos_of_0 == {1, 2, 3, 4}           # every other utterance of speaker a
    assert set(negs) == {"a", "b", "c", "d"}  # d is never an anchor but is a negative
    # "speaker" mining: each anchor's other speakers are equally likely; d (1 utterance)
    # gets about as many as b (3 utterances)
    assert 0.7 < negs["d"] / negs["b"] < 1.3


def test_utterance_mining():
    s = TripletSampler(LABELS, seed=0, negative="utterance")
    negs = Counter()
    for e in range(200):
        trip = s.epoch(e).triplets
        _check(LABELS, trip)
        negs.update(LABELS[n] for a, _p, n in trip if LABELS[a] == "a")
    # anchors of a: negatives among 8 utterances, 1 of them d's
    assert 0.08 < negs["d"] / sum(negs.values()) < 0.17


def test_determinism_and_epochs():
    a = TripletSampler(LABELS, seed=7)
    b = TripletSampler(LABELS, seed=7)
    assert list(a) == list(b)
    e0 = list(a)
    assert list(a.epoch(1)) != e0
    assert list(b.epoch(1)) == list(a)
    assert list(a.epoch(0)) == e0           # epochs are reproducible
    b.set_epoch(0)
    assert list(b) == e0 and b.current_epoch == 0
    assert list(TripletSampler(LABELS, seed=8)) != e0


@pytest.mark.parametrize("world", [2, 3, 5])
def test_distributed_split(world):
    full = list(TripletSampler(LABELS, seed=3).epoch(2))
    parts = [list(TripletSampler(LABELS, seed=3, rank=r, world_size=world).epoch(2))
             for r in range(world)]
    assert len({len(p) for p in parts}) == 1            # equal share per rank
    merged = [t for i in range(len(parts[0])) for p in parts for t in [p[i]]]
    assert merged[: len(full)] == full                  # interleaved ranks = global order
    assert len(merged) - len(full) < world              # padded by wrapping, less than a round
    assert merged[len(full):] == full[: len(merged) - len(full)]
    dropped = [list(TripletSampler(LABELS, seed=3, rank=r, world_size=world, drop_last=True))
               for r in range(world)]
    assert sum(map(len, dropped)) == len(full) - len(full) % world


def test_with_a_dataset_object():
    class Fake:
        item_subjects = ("x", "x", "y", "y")

        def __len__(self):
            return 4

    trip = list(TripletSampler(Fake(), seed=0))
    _check(Fake.item_subjects, trip)
    assert {t[:2] for t in trip} == {(0, 1), (1, 0), (2, 3), (3, 2)}


def test_impossible_and_bad_arguments():
    with pytest.raises(DatasetError, match="two speakers"):
        TripletSampler(["a", "a", "a"])
    with pytest.raises(DatasetError, match="two utterances"):
        TripletSampler(["a", "b", "c"])
    with pytest.raises(ValueError):
        TripletSampler(LABELS, rank=2, world_size=2)
    with pytest.raises(ValueError):
        TripletSampler(LABELS, negative="hard")
