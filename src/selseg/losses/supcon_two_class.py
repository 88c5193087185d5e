"""Plain SupCon with OoD as a second class (the paper's Eqs. 1-2): every vector is an anchor,
its positives are the other vectors of its class. The ablation that OoDCon's one-class
design is compared with."""

from __future__ import annotations

import torch

from selseg.losses.oodcon_streamed import streamed_oodcon_loss


def supcon_two_class_loss(z: torch.Tensor, is_ood: torch.Tensor, temperature: float = 0.1,
                          oodcon_fn=streamed_oodcon_loss) -> torch.Tensor:
    """SupCon (Khosla et al., temperature = base temperature) over the two classes
    in-distribution / OoD: the mean over all anchors with at least one positive of

    .. math:: \\frac{-1}{|P(a)|} \\sum_{b \\in P(a)} \\log \\frac{\\exp(z_a^\\top z_b/\\tau)}{\\sum_{c \\ne a} \\exp(z_a^\\top z_c/\\tau)}

    An OoDCon loss with R = 0 is exactly this mean restricted to the in-distribution anchors
    (its denominators run over every other vector); swapping the labels gives the OoD
    anchors' mean. The two means are combined weighted by their anchor counts, so the
    streamed (memory linear in N) implementation serves both.

    Args:
        z: [N, D] projections; L2-normalised inside.
        is_ood: [N] bool.
        oodcon_fn: ``oodcon_loss`` or ``streamed_oodcon_loss`` (same values and gradients).
    """
    is_ood = is_ood.to(device=z.device, dtype=torch.bool)
    counts = {False: int((~is_ood).sum()), True: int(is_ood.sum())}
    total, anchors = z.sum() * 0.0, 0
    for ood_class, n in counts.items():
        if n < 2:  # a single vector of its class has no positive: not an anchor
            continue
        anchor_is_id = is_ood if not ood_class else ~is_ood  # "in-distribution" = the anchor class
        total = total + n * oodcon_fn(z, anchor_is_id, temperature, 0.0)
        anchors += n
    return total / anchors if anchors else total
