"""Decoder heads: the ASPP segmentation decoder, the OoD decoder and the projection head."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models.segmentation.deeplabv3 import DeepLabHead


def pointwise_mlp(in_channels: int, hidden: list[int], out_channels: int) -> nn.Sequential:
    """A per-pixel MLP as 1x1 convolutions: (Conv1x1 -> BN -> ReLU) per hidden layer, then a
    final Conv1x1 (with bias) to ``out_channels``."""
    layers: list[nn.Module] = []
    channels = in_channels
    for width in hidden:
        layers += [nn.Conv2d(channels, width, 1, bias=False), nn.BatchNorm2d(width), nn.ReLU(inplace=True)]
        channels = width
    layers.append(nn.Conv2d(channels, out_channels, 1))
    return nn.Sequential(*layers)


class SegmentationDecoder(nn.Module):
    """DeepLabV3 ASPP head (torchvision's ``DeepLabHead``, rates 12/24/36 for output stride
    8), logits bilinearly upsampled to the input size: ``D^s`` of the paper."""

    def __init__(self, in_channels: int, num_classes: int,
                 atrous_rates: tuple[int, int, int] = (12, 24, 36)) -> None:
        super().__init__()
        self.head = DeepLabHead(in_channels, num_classes, atrous_rates)

    def forward(self, features: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        return F.interpolate(self.head(features), size=size, mode="bilinear", align_corners=False)


class OoDDecoder(nn.Module):
    """Per-pixel MLP with three hidden layers (BN + ReLU) giving one OoD logit per feature
    vector, bilinearly upsampled to the input size: ``D^o`` of the paper. Higher = more OoD."""

    def __init__(self, in_channels: int, hidden: tuple[int, ...] = (256, 256, 256)) -> None:
        super().__init__()
        if len(hidden) != 3:
            raise ValueError(f"the OoD decoder has three hidden layers, got {len(hidden)}")
        self.mlp = pointwise_mlp(in_channels, list(hidden), 1)

    def forward(self, features: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        return F.interpolate(self.mlp(features), size=size, mode="bilinear", align_corners=False)


class ProjectionHead(nn.Module):
    """Per-pixel MLP with two hidden layers (BN + ReLU) mapping encoder features to the
    contrastive space ``z' = P(z)`` (64-d by default). Used in training only."""

    def __init__(self, in_channels: int, hidden: tuple[int, ...] = (256, 256), out_dim: int = 64) -> None:
        super().__init__()
        if len(hidden) != 2:
            raise ValueError(f"the projection head has two hidden layers, got {len(hidden)}")
        self.mlp = pointwise_mlp(in_channels, list(hidden), out_dim)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.mlp(features)
