"""KL(uniform || softmax) on OoD pixels: a flat softmax response on OoD data."""

from __future__ import annotations

import math

import torch

from selseg.conventions import is_ood


def kl_to_uniform(seg_logits: torch.Tensor, ood_target: torch.Tensor) -> torch.Tensor:
    """Mean over OoD pixels of ``KL(u || softmax(x)) = -log K - mean_k log softmax(x)_k``.

    Args:
        seg_logits: [B, K, H, W].
        ood_target: [B, H, W], OoD pixels == 1.
    """
    mask = is_ood(ood_target)
    if not bool(mask.any()):
        return seg_logits.sum() * 0.0
    log_p = torch.log_softmax(seg_logits.float(), dim=1).permute(0, 2, 3, 1)[mask]
    return (-math.log(seg_logits.shape[1]) - log_p.mean(dim=1)).mean()
