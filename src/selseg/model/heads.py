"""Decoder heads: the ASPP segmentation decoders (DeepLabV3's, and DeepLabV3+'s with a skip
from the encoder's stride-4 features), the OoD decoder and the projection head."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models.segmentation.deeplabv3 import ASPP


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
    """DeepLabV3 ASPP head (the layout of torchvision's ``DeepLabHead``: ASPP, 3x3 conv + BN +
    ReLU, 1x1 classifier; rates 12/24/36 for output stride 8), ``channels`` wide (256:
    torchvision's), logits bilinearly upsampled to the input size: ``D^s`` of the paper."""

    def __init__(self, in_channels: int, num_classes: int,
                 atrous_rates: tuple[int, int, int] = (12, 24, 36), channels: int = 256) -> None:
        super().__init__()
        self.head = nn.Sequential(
            ASPP(in_channels, list(atrous_rates), channels),
            nn.Conv2d(channels, channels, 3, padding=1, bias=False), nn.BatchNorm2d(channels), nn.ReLU(),
            nn.Conv2d(channels, num_classes, 1),
        )

    def forward(self, features: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        return F.interpolate(self.head(features), size=size, mode="bilinear", align_corners=False)


class SkipSegmentationDecoder(nn.Module):
    """DeepLabV3+'s decoder (Chen et al., ECCV 2018), light: the ASPP of the deep features
    (``channels`` wide), bilinearly upsampled to the encoder's stride-4 features, concatenated
    with their 1x1 projection to ``skip_channels``, refined by one depthwise-separable 3x3
    convolution (depthwise, then 1x1 to ``channels``, BN + ReLU after each), a 1x1 classifier,
    logits bilinearly upsampled to the input size.

    The skip restores the detail an output stride of 16 loses, at a fraction of the cost of
    computing the encoder's last stages at stride 8; DeepLabV3+'s own refinement (two dense
    3x3 convolutions, 256 wide, at stride 4) would cost more than the encoder here.
    """

    def __init__(self, in_channels: int, low_level_channels: int, num_classes: int,
                 atrous_rates: tuple[int, int, int] = (6, 12, 18), channels: int = 256,
                 skip_channels: int = 48) -> None:
        super().__init__()
        self.aspp = ASPP(in_channels, list(atrous_rates), channels)
        self.skip = nn.Sequential(nn.Conv2d(low_level_channels, skip_channels, 1, bias=False),
                                  nn.BatchNorm2d(skip_channels), nn.ReLU())
        joined = channels + skip_channels
        self.refine = nn.Sequential(
            nn.Conv2d(joined, joined, 3, padding=1, groups=joined, bias=False), nn.BatchNorm2d(joined), nn.ReLU(),
            nn.Conv2d(joined, channels, 1, bias=False), nn.BatchNorm2d(channels), nn.ReLU(),
        )
        self.classifier = nn.Conv2d(channels, num_classes, 1)

    def forward(self, features: torch.Tensor, low_level: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        context = F.interpolate(self.aspp(features), size=low_level.shape[-2:], mode="bilinear", align_corners=False)
        logits = self.classifier(self.refine(torch.cat([context, self.skip(low_level)], dim=1)))
        return F.interpolate(logits, size=size, mode="bilinear", align_corners=False)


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


class SkipOoDDecoder(nn.Module):
    """The OoD decoder at stride 4, for an output stride of 16: the per-pixel MLP's three hidden
    layers on the deep features (the last one's ReLU held back), bilinearly upsampled to the
    encoder's stride-4 features and added to their 1x1 projection (+ BN), then ReLU and the
    1x1 to one logit, bilinearly upsampled to the input size. Higher = more OoD.

    The deep features still decide what is OoD; the stride-4 features place its borders, which
    a 16-pixel grid smears over the small objects a pasted-OoD test holds.
    """

    def __init__(self, in_channels: int, low_level_channels: int, hidden: tuple[int, ...] = (256, 256, 256)) -> None:
        super().__init__()
        if len(hidden) != 3:
            raise ValueError(f"the OoD decoder has three hidden layers, got {len(hidden)}")
        self.deep = nn.Sequential(*pointwise_mlp(in_channels, list(hidden[:2]), 1)[:-1],
                                  nn.Conv2d(hidden[1], hidden[2], 1, bias=False), nn.BatchNorm2d(hidden[2]))
        self.skip = nn.Sequential(nn.Conv2d(low_level_channels, hidden[2], 1, bias=False), nn.BatchNorm2d(hidden[2]))
        self.out = nn.Sequential(nn.ReLU(), nn.Conv2d(hidden[2], 1, 1))

    def forward(self, features: torch.Tensor, low_level: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        deep = F.interpolate(self.deep(features), size=low_level.shape[-2:], mode="bilinear", align_corners=False)
        return F.interpolate(self.out(deep + self.skip(low_level)), size=size, mode="bilinear", align_corners=False)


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
