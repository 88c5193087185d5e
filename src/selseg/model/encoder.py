"""Dilated ResNet encoder (output stride 8), from timm."""

from __future__ import annotations

import timm
import torch
from torch import nn

from selseg.model.preprocessing import IMAGENET_MEAN, IMAGENET_STD


class PretrainedWeightsUnavailable(RuntimeError):
    """ImageNet weights were asked for but could not be loaded."""


class DilatedResNetEncoder(nn.Module):
    """ResNet whose last two stages are dilated so the output stride is 8.

    Maps images [B, 3, H, W] to features [B, C, ceil(H/8), ceil(W/8)] (C = 512 for
    ResNet-18/34), the encoder ``E`` of the paper.

    Args:
        backbone: a timm ResNet name (``resnet18``, ``resnet34``, ``resnet50`` ...).
        pretrained: load ImageNet weights through timm's weights API.
        weights_path: a local weights file for ``pretrained=True`` on a machine without
            network access (passed to timm as ``pretrained_cfg_overlay={"file": ...}``).
    """

    def __init__(self, backbone: str = "resnet18", pretrained: bool = False,
                 weights_path: str | None = None) -> None:
        super().__init__()
        kwargs = {"features_only": True, "output_stride": 8, "out_indices": (4,)}
        if weights_path is not None:
            kwargs["pretrained_cfg_overlay"] = {"file": weights_path}
        try:
            self.body = timm.create_model(backbone, pretrained=pretrained, **kwargs)
        except Exception as err:  # timm raises hub/network/file errors of many types
            if not pretrained:
                raise
            raise PretrainedWeightsUnavailable(
                f"could not load ImageNet weights for {backbone!r} ({type(err).__name__}: {err}). "
                "This machine may have no network access: set model.pretrained=false to train "
                "from scratch, or download the timm weights elsewhere and set "
                "model.weights_path=/path/to/weights.safetensors."
            ) from err
        self.out_channels: int = self.body.feature_info.channels()[-1]
        cfg = getattr(self.body, "pretrained_cfg", None) or {}
        # the normalisation of the backbone's ImageNet training (timm's pretrained config)
        self.input_mean: tuple[float, float, float] = tuple(cfg.get("mean", IMAGENET_MEAN))
        self.input_std: tuple[float, float, float] = tuple(cfg.get("std", IMAGENET_STD))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.body(images)[-1]
