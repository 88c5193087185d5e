"""Class-weighted cross-entropy with ENet class weights (Paszke et al., 2016)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from selseg.conventions import IGNORE_INDEX


def enet_class_weights(pixel_counts: torch.Tensor, c: float = 1.02) -> torch.Tensor:
    """``w_k = 1 / ln(c + p_k)`` with ``p_k`` the frequency of class k among labelled pixels.

    Args:
        pixel_counts: [K] number of training pixels of each class (ignore pixels excluded).
        c: ENet's constant, 1.02; bounds the weights to [1 / ln(1 + c), 1 / ln(c)].
    """
    counts = pixel_counts.double()
    if counts.sum() <= 0:
        raise ValueError("cannot compute class weights: the training labels hold no labelled pixel")
    p = counts / counts.sum()
    return (1.0 / torch.log(c + p)).float()


def weighted_cross_entropy(seg_logits: torch.Tensor, seg_target: torch.Tensor,
                           class_weights: torch.Tensor | None) -> torch.Tensor:
    """Per-pixel CE on [B, K, H, W] logits and [B, H, W] train ids, ignore pixels excluded
    and the weighted mean taken as ``torch.nn.functional.cross_entropy`` does. A batch with no
    labelled pixel gives a zero that keeps the graph."""
    if not bool((seg_target != IGNORE_INDEX).any()):
        return seg_logits.sum() * 0.0
    weight = None if class_weights is None else class_weights.to(seg_logits.device, torch.float32)
    return F.cross_entropy(seg_logits.float(), seg_target.long(), weight=weight, ignore_index=IGNORE_INDEX)
