"""The selective segmenter: one encoder, a segmentation decoder, an OoD decoder and a
projection head (paper, Fig. 2)."""

from __future__ import annotations

import torch
from torch import nn

from selseg.model.atrous import use_atrous_convolutions
from selseg.model.encoder import DilatedEncoder
from selseg.model.heads import (OoDDecoder, ProjectionHead, SegmentationDecoder, SkipOoDDecoder,
                                SkipSegmentationDecoder)
from selseg.model.preprocessing import InputNormalization

PARTS = ("encoder", "seg_decoder", "ood_decoder", "projection_head")
HEADS = ("seg_logits", "ood_logits")
SEG_DECODERS = ("deeplabv3", "deeplabv3plus")


class SelectiveSegmenter(nn.Module):
    """Composes the four parts passed in, behind the input normalisation of its encoder.

    ``forward(images)`` with images [B, 3, H, W], RGB in [0, 1] (float) or [0, 255] (uint8),
    returns a dict:

    * ``seg_logits`` [B, K, H, W]
    * ``ood_logits`` [B, 1, H, W] (higher = more OoD)
    * with ``return_embeddings`` (default: ``self.training``) also ``features``
      [B, C, H/8, W/8] (encoder output) and ``projections`` [B, D, H/8, W/8] (not normalised).

    ``heads``: the logits to compute, a subset of :data:`HEADS` (default: both); a decoder
    whose logits are not asked for is not run (a training stage whose loss reads only the
    OoD logits skips the ASPP). The projection head is never run unless embeddings are asked
    for. ``normalize`` maps the
    RGB input to what the encoder expects (default: ImageNet mean and std); its mean and std
    are buffers of the state dict.
    """

    def __init__(self, encoder: nn.Module, seg_decoder: nn.Module, ood_decoder: nn.Module,
                 projection_head: nn.Module, normalize: nn.Module | None = None) -> None:
        super().__init__()
        self.normalize = normalize if normalize is not None else InputNormalization()
        self.encoder = encoder
        self.seg_decoder = seg_decoder
        self.ood_decoder = ood_decoder
        self.projection_head = projection_head

    def forward(self, images: torch.Tensor, return_embeddings: bool | None = None,
                heads: tuple[str, ...] = HEADS) -> dict[str, torch.Tensor]:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"expected images [B, 3, H, W], got {tuple(images.shape)}")
        if not set(heads) <= set(HEADS):
            raise ValueError(f"heads must be a subset of {HEADS}, got {tuple(heads)}")
        size = (images.shape[-2], images.shape[-1])
        if getattr(self.encoder, "low_level_channels", None) is not None:
            features, low_level = self.encoder.forward_with_low_level(self.normalize(images))
        else:
            features, low_level = self.encoder(self.normalize(images)), None
        out = {}
        if "seg_logits" in heads:
            out["seg_logits"] = (self.seg_decoder(features, low_level, size)
                                 if isinstance(self.seg_decoder, SkipSegmentationDecoder) else self.seg_decoder(features, size))
        if "ood_logits" in heads:
            out["ood_logits"] = (self.ood_decoder(features, low_level, size) if isinstance(self.ood_decoder, SkipOoDDecoder)
                                 else self.ood_decoder(features, size))
        if self.training if return_embeddings is None else return_embeddings:
            out["features"] = features
            out["projections"] = self.projection_head(features)
        return out


def build_model(num_classes: int, backbone: str = "resnet18", pretrained: bool = False, *,
                weights_path: str | None = None, ood_hidden: tuple[int, ...] = (256, 256, 256),
                projection_hidden: tuple[int, ...] = (256, 256), projection_dim: int = 64,
                input_mean: tuple[float, float, float] | None = None,
                input_std: tuple[float, float, float] | None = None, output_stride: int = 8,
                seg_decoder: str = "deeplabv3", decoder_channels: int = 256,
                ood_decoder_skip: bool = False) -> SelectiveSegmenter:
    """DeepLabV3 (dilated encoder, output stride 8, ASPP) + OoD decoder + projection head.

    Args:
        num_classes: K, the number of in-distribution classes.
        backbone: timm model name; ``resnet18`` is the paper's, ``tf_efficientnet_lite0..2``
            have offline ImageNet weights (:mod:`selseg.model.pretrained_weights`).
        pretrained: ImageNet weights for the encoder (offline for the registered backbones,
            else ``weights_path`` or network access).
        weights_path: local file with the encoder's weights.
        ood_hidden: widths of the OoD decoder's three hidden layers.
        projection_hidden: widths of the projection head's two hidden layers.
        projection_dim: dimension of the contrastive space (64 in the paper).
        input_mean, input_std: the input normalisation; None: the backbone's own (timm's
            pretrained config of the backbone, ImageNet mean and std for the ResNets).
        output_stride: 8 (the paper's: ASPP rates 12/24/36) or 16 (rates 6/12/18, about a
            quarter of the decoder's work).
        seg_decoder: ``deeplabv3`` (ASPP on the deep features: the paper's) or
            ``deeplabv3plus`` (ASPP, then a skip from the encoder's stride-4 features:
            :class:`~selseg.model.heads.SkipSegmentationDecoder`, for output stride 16).
        decoder_channels: the ASPP's width (and the skip decoder's; 256: DeepLabV3's).
        ood_decoder_skip: the OoD decoder at stride 4 (its deep layers joined by the encoder's
            stride-4 features: :class:`~selseg.model.heads.SkipOoDDecoder`), else per feature
            vector of the deep features (the paper's).
    """
    if num_classes < 1:
        raise ValueError(f"num_classes must be >= 1, got {num_classes}")
    if seg_decoder not in SEG_DECODERS:
        raise ValueError(f"seg_decoder must be one of {SEG_DECODERS}, got {seg_decoder!r}")
    encoder = DilatedEncoder(backbone, pretrained=pretrained, weights_path=weights_path, output_stride=output_stride,
                             low_level=seg_decoder == "deeplabv3plus" or ood_decoder_skip)
    channels = encoder.out_channels
    rates = (12, 24, 36) if output_stride == 8 else (6, 12, 18)
    if seg_decoder == "deeplabv3plus":
        decoder = SkipSegmentationDecoder(channels, encoder.low_level_channels, num_classes, rates, decoder_channels)
    else:
        decoder = SegmentationDecoder(channels, num_classes, rates, decoder_channels)
    model = SelectiveSegmenter(
        encoder=encoder,
        seg_decoder=decoder,
        ood_decoder=(SkipOoDDecoder(channels, encoder.low_level_channels, tuple(ood_hidden)) if ood_decoder_skip
                     else OoDDecoder(channels, tuple(ood_hidden))),
        projection_head=ProjectionHead(channels, tuple(projection_hidden), projection_dim),
        normalize=InputNormalization(tuple(input_mean or encoder.input_mean), tuple(input_std or encoder.input_std)),
    )
    # the dilated convolutions computed faster on CPUs, exactly (same parameters and state dict)
    use_atrous_convolutions(model)
    return model
