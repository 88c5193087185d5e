"""Paired (image, label) transforms on tensors, through torchvision.transforms.v2 (labels
are ``tv_tensors.Mask`` so they are resized with nearest neighbour)."""

from __future__ import annotations

import torch
from torchvision import tv_tensors
from torchvision.transforms import v2


class PairedTransform:
    """Resize (optional) -> random crop (optional) -> random horizontal flip (optional), the
    same draw applied to the uint8 image [3, H, W] and the label map [H, W]."""

    def __init__(self, resize: tuple[int, int] | None = None, crop: tuple[int, int] | None = None,
                 hflip: bool = False) -> None:
        steps: list = []
        if resize is not None:
            steps.append(v2.Resize(tuple(resize), antialias=True))
        if crop is not None:
            steps.append(v2.RandomCrop(tuple(crop)))
        if hflip:
            steps.append(v2.RandomHorizontalFlip())
        self.pipeline = v2.Compose(steps) if steps else None

    def __call__(self, image: torch.Tensor, seg: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.pipeline is None:
            return image, seg
        image_out, seg_out = self.pipeline(tv_tensors.Image(image), tv_tensors.Mask(seg))
        return image_out.as_subclass(torch.Tensor), seg_out.as_subclass(torch.Tensor)


class OoDImageTransform:
    """A random resized crop of an unlabelled image to the training crop size (+ flip)."""

    def __init__(self, size: tuple[int, int], scale: tuple[float, float] = (0.25, 1.0), hflip: bool = True) -> None:
        steps: list = [v2.RandomResizedCrop(tuple(size), scale=tuple(scale), antialias=True)]
        if hflip:
            steps.append(v2.RandomHorizontalFlip())
        self.pipeline = v2.Compose(steps)

    def __call__(self, image: torch.Tensor) -> torch.Tensor:
        return self.pipeline(tv_tensors.Image(image)).as_subclass(torch.Tensor)
