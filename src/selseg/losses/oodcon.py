"""OoDCon: one-class supervised contrastive loss with label-noise masking (paper, Eqs. 3-5)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from selseg.losses.pair_masks import anchor_masks, label_noise_keep


def oodcon_loss(z: torch.Tensor, is_ood: torch.Tensor, temperature: float = 0.1,
                rejection_ratio: float = 0.2, anchor_rows: torch.Tensor | None = None,
                num_anchors: int | None = None) -> torch.Tensor:
    """The OoDCon loss.

    .. math::
        L = \\frac{1}{|A|} \\sum_{a \\in A} \\frac{1}{|P(a)|} \\sum_{b \\in P(a)}
            -\\log \\frac{\\exp(z_a^\\top z_b / \\tau)}{\\sum_{c \\ne a} 1_{LN}(c) \\exp(z_a^\\top z_c / \\tau)}

    with anchors ``A`` the in-distribution vectors, ``P(a)`` the other in-distribution
    vectors and ``1_LN`` the label-noise mask. With no OoD vector it is SupCon (Khosla et
    al.) for one class with temperature = base temperature. Computed in float32 (float64
    stays float64) outside autocast, with a log-sum-exp denominator.

    Args:
        z: [N, D] projections (any float dtype); L2-normalised here.
        is_ood: [N] bool, True for OoD vectors.
        temperature: tau > 0.
        rejection_ratio: R, the fraction of OoD vectors the label-noise mask drops.
        anchor_rows: [N] bool, only the in-distribution vectors among these are anchors
            (positives and negatives are still every vector); None: all of them.
        num_anchors: divide the anchors' sum by this instead of by their number (the
            cross-rank loss: each rank's anchors, over the anchors of every rank).

    Returns:
        A scalar. With fewer than two in-distribution vectors: a zero that keeps the graph.
    """
    if z.ndim != 2 or is_ood.shape != z.shape[:1]:
        raise ValueError(f"expected z [N, D] and is_ood [N], got {tuple(z.shape)} and {tuple(is_ood.shape)}")
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    is_ood = is_ood.to(device=z.device, dtype=torch.bool)
    if int((~is_ood).sum()) < 2:
        return z.sum() * 0.0
    with torch.autocast(device_type=z.device.type, enabled=False):
        z = F.normalize(z.to(torch.promote_types(z.dtype, torch.float32)), dim=1)
        keep = label_noise_keep(z, is_ood, rejection_ratio)
        anchors, positives, denominator = anchor_masks(is_ood, keep)
        if anchor_rows is not None:
            chosen = anchor_rows.to(z.device)[anchors]
            anchors, positives, denominator = anchors[chosen], positives[chosen], denominator[chosen]
        count = num_anchors if num_anchors is not None else anchors.numel()
        logits = z[anchors] @ z.T / temperature
        log_denominator = torch.logsumexp(logits.masked_fill(~denominator, float("-inf")), dim=1)
        log_prob = torch.where(positives, logits - log_denominator[:, None], 0.0)
        per_anchor = -log_prob.sum(dim=1) / positives.sum(dim=1)
        return per_anchor.sum() / count + z.sum() * 0.0  # the graph is kept without anchors too


class OoDConLoss(nn.Module):
    """Module shell of :func:`oodcon_loss`."""

    def __init__(self, temperature: float = 0.1, rejection_ratio: float = 0.2) -> None:
        super().__init__()
        self.temperature = temperature
        self.rejection_ratio = rejection_ratio

    def forward(self, z: torch.Tensor, is_ood: torch.Tensor) -> torch.Tensor:
        return oodcon_loss(z, is_ood, self.temperature, self.rejection_ratio)
