"""CutMix adapted to pixel-wise labels: rectangular OoD crops pasted into in-distribution
images, hard edges, no colour matching (the paper's comparison)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from selseg.augmentation.boxes import box_masks, sample_boxes
from selseg.conventions import IGNORE_INDEX, OOD


@dataclass
class CutMixParams:
    boxes: torch.Tensor  # int64 [B, M, 4] (top, left, height, width)
    active: torch.Tensor  # bool [B, M]


class CutMix:
    """Sample, then apply: ``sample(batch, height, width, generator)`` draws the boxes;
    ``apply(params, batch)`` pastes, deterministically, on any device.

    The batch is a dict with ``image`` [B, 3, H, W], ``seg`` [B, H, W] (train ids),
    ``ood_target`` [B, H, W] and ``ood_image`` [B, 3, H, W] (same size as ``image``). Pasted
    pixels take the OoD image's pixels, seg = IGNORE_INDEX and ood_target = OOD; a box is at
    the same position in both images.
    """

    def __init__(self, probability: float = 1.0, max_crops: int = 1, crop_area: tuple[float, float] = (0.05, 0.3),
                 crop_aspect: tuple[float, float] = (0.5, 2.0)) -> None:
        self.probability = probability
        self.max_crops = max_crops
        self.crop_area = tuple(crop_area)
        self.crop_aspect = tuple(crop_aspect)

    def sample(self, batch: int, height: int, width: int, generator: torch.Generator | None = None) -> CutMixParams:
        boxes, active = sample_boxes(batch, height, width, self.max_crops, self.probability,
                                     self.crop_area, self.crop_aspect, generator)
        return CutMixParams(boxes, active)

    def apply(self, params: CutMixParams, batch: dict) -> dict:
        image = batch["image"]
        _, _, height, width = image.shape
        if batch["ood_image"].shape != image.shape:
            raise ValueError(f"ood_image {tuple(batch['ood_image'].shape)} must match image {tuple(image.shape)}")
        pasted = box_masks(params.boxes.to(image.device), params.active.to(image.device), height, width).any(dim=1)
        out = dict(batch)
        out["image"] = torch.where(pasted[:, None], batch["ood_image"], image)
        out["seg"] = batch["seg"].masked_fill(pasted, IGNORE_INDEX)
        out["ood_target"] = batch["ood_target"].masked_fill(pasted, OOD)
        out["pasted"] = pasted
        return out

    def __call__(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        b, _, h, w = batch["image"].shape
        return self.apply(self.sample(b, h, w, generator), batch)


class NoPaste:
    """The identity augmentation (the segmentation-only baseline sees no OoD pixels but void)."""

    def __call__(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        out = dict(batch)
        out["pasted"] = torch.zeros_like(batch["seg"], dtype=torch.bool)
        return out
