"""Per-pixel OoD scores (higher = more OoD), all from the model's output dict."""

from __future__ import annotations

import torch


def ood_decoder_score(outputs: dict[str, torch.Tensor]) -> torch.Tensor:
    """sigmoid of the OoD decoder's logit, [B, H, W]."""
    return torch.sigmoid(outputs["ood_logits"][:, 0].float())


def max_softmax_score(outputs: dict[str, torch.Tensor]) -> torch.Tensor:
    """1 - max softmax probability (Hendrycks & Gimpel), [B, H, W]."""
    return 1.0 - torch.softmax(outputs["seg_logits"].float(), dim=1).amax(dim=1)


SCORERS = {"ood_decoder": ood_decoder_score, "max_softmax": max_softmax_score}
