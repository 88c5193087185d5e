"""Binary cross-entropy of the OoD decoder against "reject this pixel": OoD pixels and the
in-distribution pixels the (frozen) segmentation decoder gets wrong. The failure-prediction idea
of ConfidNet (Corbiere et al. 2019) and ObsNet (Besnier et al. 2021), here on the OoD decoder
itself, so rejection costs nothing extra at inference; beside the OoD BCE term its weight w
sets how high wrong in-distribution pixels rank (optimum w / (1 + w)) between correct ones (0)
and OoD (1)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from selseg.conventions import IGNORE_INDEX, OOD, is_valid


def failure_target(seg_logits: torch.Tensor, seg_target: torch.Tensor, ood_target: torch.Tensor) -> torch.Tensor:
    """[B, H, W] float: 1 on OoD pixels and on labelled pixels whose argmax class is wrong, 0 on
    the correctly segmented ones; the caller masks void with :func:`is_valid` of ``ood_target``."""
    wrong = (seg_target != IGNORE_INDEX) & (seg_logits.detach().argmax(1) != seg_target)
    return ((ood_target == OOD) | wrong).float()


def failure_bce(ood_logits: torch.Tensor, seg_logits: torch.Tensor, seg_target: torch.Tensor,
                ood_target: torch.Tensor) -> torch.Tensor:
    """Mean BCE over pixels whose OoD label is 0 or 1, target :func:`failure_target`.

    Args:
        ood_logits: [B, 1, H, W] logits of the OoD decoder.
        seg_logits: [B, K, H, W] of the segmentation decoder (no gradient flows into it).
        seg_target: [B, H, W] class ids, IGNORE_INDEX on void and OoD pixels.
        ood_target: [B, H, W] 0 / 1 / IGNORE_INDEX.
    """
    logits = ood_logits[:, 0].float()
    valid = is_valid(ood_target)
    if not bool(valid.any()):
        return logits.sum() * 0.0
    return F.binary_cross_entropy_with_logits(logits[valid], failure_target(seg_logits, seg_target, ood_target)[valid])
