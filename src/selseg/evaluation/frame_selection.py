"""Which unlabelled frames to send for labelling: rules that order a pool of frames by what a
network rejects in them (the paper's future work: active learning in the new domain).

Every rule reads per-frame statistics of one pass over the pool (:class:`FrameStats`):

- ``random``: a seeded permutation (the control).
- ``mean-score``: the frame's mean pixel score, highest first (ValUES' frame aggregation; with an
  ensemble's ``mutual_information`` score it is the ensemble rule).
- ``rejected-share``: the share of the frame's pixels the network rejects at a validation
  threshold (the calibration's threshold for a coverage), highest first; ties by mean score.
- ``mutual-information``: ``mean-score`` of an ensemble's (or test-time augmentation's)
  mutual information.
- ``k-center``: diversity among the uncertain: the ``candidates`` x count frames of highest mean
  score, then greedy k-center (Sener & Savarese, 2018) on their pooled encoder features
  (L2-normalised), starting from the most uncertain: each next frame is the one farthest from
  every frame chosen so far, so a queue does not spend its labels on twenty frames of one street.
  With the frames labelled in earlier rounds (``FrameStats.labelled_features``) they are the
  first centres (Sener & Savarese's core set): the first frame is then the candidate farthest
  from every labelled one, not the most uncertain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SELECTION_RULES = ("random", "mean-score", "rejected-share", "mutual-information", "k-center")


@dataclass
class FrameStats:
    names: list[str]
    mean_score: np.ndarray  # [N]
    rejected_share: np.ndarray | None = None  # [N], with a calibration threshold
    features: np.ndarray | None = None  # [N, C] pooled encoder features, for k-center
    labelled_features: np.ndarray | None = None  # [M, C] those of the frames labelled already (k-center)


def k_center_greedy(features: np.ndarray, count: int, first: int = 0,
                    centres: np.ndarray | None = None) -> list[tuple[int, float]]:
    """Greedy k-center: ``first``, then repeatedly the point farthest (Euclidean) from its
    nearest chosen point (ties: the lower index). Returns (point, its distance to the nearest
    point chosen before it; NaN for the first). With ``centres`` [M, C] (M >= 1: points chosen
    before, e.g. the frames labelled already) ``first`` is ignored: every pick, the first
    included, is the point farthest from its nearest centre or chosen point."""
    n = len(features)
    count = min(count, n)
    if count <= 0:
        return []
    if centres is not None and len(centres):
        chosen: list[tuple[int, float]] = []
        nearest = np.min(np.linalg.norm(features[:, None, :] - centres[None, :, :], axis=2), axis=1)
    else:
        chosen = [(first, float("nan"))]
        nearest = np.linalg.norm(features - features[first], axis=1)
    while len(chosen) < count:
        nxt = int(np.argmax(nearest))
        chosen.append((nxt, float(nearest[nxt])))
        nearest = np.minimum(nearest, np.linalg.norm(features - features[nxt], axis=1))
    return chosen


def order_frames(stats: FrameStats, rule: str, count: int, seed: int = 0, candidates: float = 4.0
                 ) -> list[tuple[int, float]]:
    """The first ``count`` frames of the queue by ``rule``: (index into ``stats.names``, the
    value the rule ranked it by)."""
    n = len(stats.names)
    count = min(count, n)
    names = np.array(stats.names)
    if rule == "random":
        order = np.random.default_rng(seed).permutation(n)[:count]
        return [(int(i), float("nan")) for i in order]
    if rule in ("mean-score", "mutual-information"):
        order = np.lexsort((names, -stats.mean_score))[:count]
        return [(int(i), float(stats.mean_score[i])) for i in order]
    if rule == "rejected-share":
        if stats.rejected_share is None:
            raise ValueError("rejected-share needs each frame's rejected share (a calibration threshold)")
        order = np.lexsort((names, -stats.mean_score, -stats.rejected_share))[:count]
        return [(int(i), float(stats.rejected_share[i])) for i in order]
    if rule == "k-center":
        if stats.features is None:
            raise ValueError("k-center needs each frame's pooled encoder features")
        if candidates < 1:
            raise ValueError(f"candidates={candidates} must be >= 1 (a multiple of count)")
        pool = np.lexsort((names, -stats.mean_score))[: max(count, int(round(candidates * count)))]
        f = _unit(stats.features[pool])
        centres = _unit(stats.labelled_features) if stats.labelled_features is not None else None
        return [(int(pool[p]), d) for p, d in k_center_greedy(f, count, first=0, centres=centres)]
    raise ValueError(f"rule {rule!r} is not one of {', '.join(SELECTION_RULES)}")


def _unit(features: np.ndarray) -> np.ndarray:
    f = features.astype(np.float64)
    return f / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)
