"""Mask construction for the OoDCon loss (paper, Eqs. 4-5).

Only in-distribution vectors are anchors and positives; OoD vectors are negatives only, and
the label-noise mask drops the OoD negatives most similar to the in-distribution vectors.
"""

from __future__ import annotations

import math

import torch


def rejected_count(num_ood: int, rejection_ratio: float) -> int:
    """floor(R x N_ood): how many OoD vectors the label-noise mask drops."""
    if not 0.0 <= rejection_ratio < 1.0:
        raise ValueError(f"rejection_ratio must be in [0, 1), got {rejection_ratio}")
    return math.floor(rejection_ratio * num_ood + 1e-9)


@torch.no_grad()
def label_noise_keep(z: torch.Tensor, is_ood: torch.Tensor, rejection_ratio: float) -> torch.Tensor:
    """The label-noise mask ``1_LN`` of Eq. 5 as a keep-vector.

    Each OoD vector is scored by its maximum dot product with any in-distribution vector; the
    ``floor(R x N_ood)`` highest-scoring OoD vectors are dropped.

    Args:
        z: [N, D] L2-normalised vectors.
        is_ood: [N] bool.
        rejection_ratio: R in [0, 1).

    Returns:
        [N] bool, False exactly for the dropped OoD vectors (computed without gradient).
    """
    keep = torch.ones_like(is_ood, dtype=torch.bool)
    ood_idx = is_ood.nonzero().squeeze(1)
    k = rejected_count(ood_idx.numel(), rejection_ratio)
    if k == 0 or bool(is_ood.all()):
        return keep
    scores = (z[ood_idx] @ z[~is_ood].T).amax(dim=1)
    keep[ood_idx[scores.topk(k).indices]] = False
    return keep


def anchor_masks(is_ood: torch.Tensor, keep: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Anchor indices and the positive / denominator masks over their rows.

    Args:
        is_ood: [N] bool.
        keep: [N] bool from :func:`label_noise_keep`.

    Returns:
        ``anchors`` [A] indices of the in-distribution vectors; ``positives`` [A, N] bool
        (in-distribution, not the anchor itself); ``denominator`` [A, N] bool (every vector
        but the anchor, less the dropped OoD vectors).
    """
    anchors = (~is_ood).nonzero().squeeze(1)
    not_self = torch.ones(anchors.numel(), is_ood.numel(), dtype=torch.bool, device=is_ood.device)
    not_self[torch.arange(anchors.numel(), device=is_ood.device), anchors] = False
    positives = not_self & ~is_ood[None, :]
    denominator = not_self & keep[None, :]
    return anchors, positives, denominator
