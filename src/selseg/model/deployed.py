"""The network as it is deployed: RGB in [0, 1] -> (seg_logits, ood_logits), no projection head."""

from __future__ import annotations

import torch
from torch import nn


class DeployedSegmenter(nn.Module):
    """RGB in [0, 1] [B, 3, H, W] -> (seg_logits [B, K, H, W], ood_logits [B, 1, H, W]); the
    input normalisation is the network's own, so it is part of an exported graph."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.model(images, return_embeddings=False)
        return out["seg_logits"], out["ood_logits"]
