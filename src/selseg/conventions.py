"""Conventions used everywhere in selseg, stated once.

* Segmentation targets hold train ids ``0 .. K-1``; :data:`IGNORE_INDEX` marks pixels that
  carry no class (void, unlabelled, pasted out-of-distribution content). They are excluded
  from the segmentation loss and metrics.
* OoD targets hold :data:`IN_DIST` (0), :data:`OOD` (1) or :data:`IGNORE_INDEX` (pixels that
  are neither, e.g. void when void is not treated as OoD).
* Scores: higher = more out-of-distribution. OoD is the positive class of every OoD metric.
* Metrics pool pixels over a whole dataset (never per-image averages).
* Labelled test folders (``make-ood-testset``, ``evaluate``, ``calibrate``) mark pasted
  out-of-distribution pixels with :data:`OOD_LABEL` and void pixels with :data:`IGNORE_INDEX`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # no torch import for what only reads the constants (``selseg --help``)
    import torch

IGNORE_INDEX = 255
IN_DIST = 0
OOD = 1

OOD_LABEL = 254  # label value of out-of-distribution pixels in labelled test folders
# training labels only: void of a dataset whose void is not OoD, in a training that mixes it with
# one whose void is (selseg.data.coarse_labels); the training step makes it IGNORE_INDEX
UNLABELLED_NOT_OOD = 253
DEFAULT_SCORER = "ood_decoder"  # the headline scorer of evaluations (every scorer is reported)
REPORTED_COVERAGES = (0.9, 0.8, 0.6, 0.4)  # mIoU at these coverages; the calibrated operating points
DEFAULT_TPR = 0.95  # the calibrated OoD operating point (and FPR95)
# SegmentMeIfYouCan size filters in pixels: predicted components below the first are dropped,
# ground-truth components below the second become void (its AnomalyTrack)
COMPONENT_SIZES = (500, 100)


def is_ood(ood_target: torch.Tensor) -> torch.Tensor:
    """Boolean mask of the pixels labelled out-of-distribution."""
    return ood_target == OOD


def is_in_dist(ood_target: torch.Tensor) -> torch.Tensor:
    """Boolean mask of the pixels labelled in-distribution."""
    return ood_target == IN_DIST


def is_valid(target: torch.Tensor) -> torch.Tensor:
    """Boolean mask of pixels that are not :data:`IGNORE_INDEX`."""
    return target != IGNORE_INDEX
