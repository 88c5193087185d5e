"""Binary cross-entropy of the OoD decoder against the per-pixel OoD label."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from selseg.conventions import is_valid


def ood_bce(ood_logits: torch.Tensor, ood_target: torch.Tensor) -> torch.Tensor:
    """Mean BCE over pixels whose OoD label is 0 or 1.

    Args:
        ood_logits: [B, 1, H, W] logits (higher = more OoD).
        ood_target: [B, H, W] uint8 with 0 (in-distribution), 1 (OoD) or IGNORE_INDEX.
    """
    logits = ood_logits[:, 0].float()
    valid = is_valid(ood_target)
    if not bool(valid.any()):
        return logits.sum() * 0.0
    return F.binary_cross_entropy_with_logits(logits[valid], ood_target[valid].float())
