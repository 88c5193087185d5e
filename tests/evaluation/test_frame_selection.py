"""The selection rules order a pool as they say: checked against brute force on small cases."""

import itertools

import numpy as np
import pytest

from selseg.evaluation.frame_selection import FrameStats, k_center_greedy, order_frames


def test_k_center_greedy_is_the_farthest_point_sequence():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(12, 3))
    picked = k_center_greedy(points, 5, first=2)
    chosen = [i for i, _ in picked]
    assert chosen[0] == 2 and len(set(chosen)) == 5 and np.isnan(picked[0][1])
    for j in range(1, 5):  # each pick is the point whose nearest chosen point is farthest, at that distance
        d = np.array([min(np.linalg.norm(p - points[c]) for c in chosen[:j]) for p in points])
        assert chosen[j] == int(np.argmax(d)) and picked[j][1] == pytest.approx(d.max())
    # on well separated clusters it takes one point of each before a second of any
    clusters = np.concatenate([c + 0.01 * rng.normal(size=(5, 2)) for c in ([0, 0], [10, 0], [0, 10], [10, 10])])
    picked = k_center_greedy(clusters, 4)
    assert sorted(p // 5 for p, _ in picked) == [0, 1, 2, 3]


def test_k_center_with_centres_starts_from_the_point_farthest_from_them():
    rng = np.random.default_rng(1)
    points, centres = rng.normal(size=(10, 3)), rng.normal(size=(3, 3))
    picked = k_center_greedy(points, 4, first=7, centres=centres)  # first is ignored beside centres
    chosen = [i for i, _ in picked]
    for j in range(4):  # brute force: nearest over the centres and the points chosen before
        before = [*centres, *(points[c] for c in chosen[:j])]
        d = np.array([min(np.linalg.norm(p - q) for q in before) for p in points])
        assert chosen[j] == int(np.argmax(d)) and picked[j][1] == pytest.approx(d.max())
    # a labelled cluster is covered: the queue takes the other clusters first
    clusters = np.concatenate([c + 0.01 * rng.normal(size=(4, 2)) for c in ([0, 0], [10, 0], [0, 10])])
    picked = k_center_greedy(clusters, 2, centres=np.array([[0.0, 0.0]]))
    assert sorted(p // 4 for p, _ in picked) == [1, 2]


def test_k_center_rule_uses_the_labelled_frames_as_centres():
    # 6 candidates in two directions of feature space; the labelled frame points along the first
    features = np.array([[1, 0], [1, 0.01], [0.99, 0], [0, 1], [0.01, 1], [0, 0.99]], dtype=float)
    stats = FrameStats([f"f{i}" for i in range(6)], np.array([0.9, 0.8, 0.7, 0.3, 0.2, 0.1]), features=features)
    assert order_frames(stats, "k-center", 1, candidates=6)[0][0] == 0  # no centres: the most uncertain
    stats.labelled_features = np.array([[2.0, 0.0]])  # normalised like the pool's
    first = order_frames(stats, "k-center", 1, candidates=6)[0][0]
    assert first in (3, 4, 5)  # the direction no labelled frame covers


def test_score_rules_rank_highest_first_with_name_ties():
    stats = FrameStats(["b", "a", "c", "d"], np.array([0.2, 0.5, 0.5, 0.1]), np.array([0.3, 0.1, 0.1, 0.9]))
    assert [i for i, _ in order_frames(stats, "mean-score", 3)] == [1, 2, 0]  # a before c at 0.5
    assert [i for i, _ in order_frames(stats, "rejected-share", 4)] == [3, 0, 1, 2]
    assert order_frames(stats, "rejected-share", 1)[0][1] == pytest.approx(0.9)


def test_random_is_seeded_and_a_permutation():
    stats = FrameStats([f"f{i}" for i in range(20)], np.zeros(20))
    a, b = order_frames(stats, "random", 20, seed=3), order_frames(stats, "random", 20, seed=3)
    assert a == b or all(x[0] == y[0] for x, y in zip(a, b))
    assert sorted(i for i, _ in a) == list(range(20))
    assert [i for i, _ in order_frames(stats, "random", 20, seed=4)] != [i for i, _ in a]


def test_k_center_chooses_among_the_uncertain_and_spreads():
    # 8 frames: the 4 most uncertain are two near-duplicates pairs; k-center takes one of each pair
    features = np.array([[1, 0], [1, 0.01], [0, 1], [0.01, 1], [5, 5], [5, 5], [5, 5], [5, 5]], float)
    mean = np.array([0.9, 0.89, 0.8, 0.79, 0.1, 0.1, 0.1, 0.1])
    stats = FrameStats([f"f{i}" for i in range(8)], mean, None, features)
    picked = [i for i, _ in order_frames(stats, "k-center", 2, candidates=2)]
    assert picked[0] == 0 and picked[1] in (2, 3)
    assert [i for i, _ in order_frames(stats, "mean-score", 2)] == [0, 1]  # what plain uncertainty takes
    with pytest.raises(ValueError, match="pooled encoder features"):
        order_frames(FrameStats(["a"], np.zeros(1)), "k-center", 1)
    with pytest.raises(ValueError, match="not one of"):
        order_frames(stats, "entropy", 1)
