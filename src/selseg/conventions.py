"""Conventions used everywhere in selseg, stated once.

* Segmentation targets hold train ids ``0 .. K-1``; :data:`IGNORE_INDEX` marks pixels that
  carry no class (void, unlabelled, pasted out-of-distribution content). They are excluded
  from the segmentation loss and metrics.
* OoD targets hold :data:`IN_DIST` (0), :data:`OOD` (1) or :data:`IGNORE_INDEX` (pixels that
  are neither, e.g. void when void is not treated as OoD).
* Scores: higher = more out-of-distribution. OoD is the positive class of every OoD metric.
* Metrics pool pixels over a whole dataset (never per-image averages).
"""

from __future__ import annotations

import torch

IGNORE_INDEX = 255
IN_DIST = 0
OOD = 1


def is_ood(ood_target: torch.Tensor) -> torch.Tensor:
    """Boolean mask of the pixels labelled out-of-distribution."""
    return ood_target == OOD


def is_in_dist(ood_target: torch.Tensor) -> torch.Tensor:
    """Boolean mask of the pixels labelled in-distribution."""
    return ood_target == IN_DIST


def is_valid(target: torch.Tensor) -> torch.Tensor:
    """Boolean mask of pixels that are not :data:`IGNORE_INDEX`."""
    return target != IGNORE_INDEX
