"""The dilated encoder (output stride 8 or 16), from timm, with offline ImageNet weights."""

from __future__ import annotations

import timm
import torch
from torch import nn

from selseg.model.pretrained_weights import (PRETRAINED_WEIGHTS, PretrainedWeightsUnavailable, imagenet_state_dict,
                                             load_into, normalization)

__all__ = ["DilatedEncoder", "DilatedResNetEncoder", "PretrainedWeightsUnavailable"]


class DilatedEncoder(nn.Module):
    """A timm backbone whose last stages are dilated instead of strided, so its deepest
    features keep ``output_stride`` (8: the paper's; or 16) of the input resolution.

    Maps images [B, 3, H, W] (normalised) to features [B, C, ceil(H/s), ceil(W/s)] (C = 512
    for ResNet-18/34, 320 for EfficientNet-Lite0..2): the encoder ``E`` of the paper.

    Args:
        backbone: a timm model name (``resnet18``, ``tf_efficientnet_lite0``, ...).
        pretrained: load ImageNet weights: from an installed weights package
            (:mod:`selseg.model.pretrained_weights`, offline) when the backbone has one,
            from ``weights_path`` when given, else through timm's weights API (needs network
            access or the Hugging Face cache).
        weights_path: a local weights file (timm's layout, or a registered package's).
        output_stride: 8 or 16.
        low_level: also give the features of the first stride-4 stage
            (:meth:`forward_with_low_level`), for a decoder with a skip (DeepLabV3+).
    """

    def __init__(self, backbone: str = "resnet18", pretrained: bool = False, weights_path: str | None = None,
                 output_stride: int = 8, low_level: bool = False) -> None:
        super().__init__()
        if output_stride not in (8, 16):
            raise ValueError(f"output_stride must be 8 or 16, got {output_stride}")
        offline = pretrained and (weights_path is not None or backbone in PRETRAINED_WEIGHTS)
        kwargs = {"features_only": True, "output_stride": output_stride, "out_indices": (1, -1) if low_level else (-1,)}
        try:
            self.body = timm.create_model(backbone, pretrained=pretrained and not offline, **kwargs)
        except Exception as err:  # timm raises hub/network/file errors of many types
            if not pretrained:
                raise
            raise PretrainedWeightsUnavailable(
                f"could not load ImageNet weights for {backbone!r} ({type(err).__name__}: {err}). "
                f"This machine may have no network access: choose a backbone with offline weights "
                f"({', '.join(sorted(PRETRAINED_WEIGHTS))}; `selseg weights` lists them), set "
                "model.weights_path=/path/to/weights.safetensors, or set model.pretrained=false to train "
                "from scratch."
            ) from err
        if offline:
            load_into(self.body, imagenet_state_dict(backbone, weights_path=weights_path))
        self.out_channels: int = self.body.feature_info.channels()[-1]
        # the stride-4 stage's channels (None: not given)
        self.low_level_channels: int | None = self.body.feature_info.channels()[0] if low_level else None
        if low_level and self.body.feature_info.reduction()[0] != 4:
            raise ValueError(f"{backbone}: its second feature stage has stride {self.body.feature_info.reduction()[0]}, "
                             "not 4: it has no stride-4 features for a skip")
        self.output_stride = output_stride
        # the normalisation of the backbone's ImageNet training (registry, else timm's config)
        mean, std = normalization(backbone)
        self.input_mean: tuple[float, float, float] = tuple(mean)
        self.input_std: tuple[float, float, float] = tuple(std)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.body(images)[-1]

    def forward_with_low_level(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(deepest features, stride-4 features) of one pass; needs ``low_level=True``."""
        if self.low_level_channels is None:
            raise RuntimeError("this encoder was built without low_level=True: it gives no stride-4 features")
        low, deep = self.body(images)
        return deep, low


DilatedResNetEncoder = DilatedEncoder  # the name of selseg 0.1
