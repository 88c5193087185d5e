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
                           class_weights: torch.Tensor | None,
                           label_groups: tuple[tuple[int, ...], ...] = ()) -> torch.Tensor:
    """Per-pixel CE on [B, K, H, W] logits and [B, H, W] train ids, ignore pixels excluded
    and the weighted mean taken as ``torch.nn.functional.cross_entropy`` does. A batch with no
    labelled pixel gives a zero that keeps the graph.

    ``label_groups``: target ``K + g`` is a pixel known only to be one of the classes
    ``label_groups[g]`` (a coarser dataset's label, :mod:`selseg.data.coarse_labels`); its
    loss is ``-log`` of their summed probability. ``class_weights`` then has ``K + G``
    entries."""
    if not bool((seg_target != IGNORE_INDEX).any()):
        return seg_logits.sum() * 0.0
    weight = None if class_weights is None else class_weights.to(seg_logits.device, torch.float32)
    if not label_groups:
        return F.cross_entropy(seg_logits.float(), seg_target.long(), weight=weight, ignore_index=IGNORE_INDEX)
    log_p = F.log_softmax(seg_logits.float(), dim=1)
    grouped = [torch.logsumexp(log_p[:, list(members)], dim=1) for members in label_groups]
    return F.nll_loss(torch.cat([log_p, torch.stack(grouped, dim=1)], dim=1), seg_target.long(), weight=weight,
                      ignore_index=IGNORE_INDEX)
