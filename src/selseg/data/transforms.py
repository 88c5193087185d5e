"""Paired (image, label) transforms on tensors, through torchvision.transforms.v2 (labels
are ``tv_tensors.Mask`` so they are resized with nearest neighbour)."""

from __future__ import annotations

import torch
from torchvision import tv_tensors
from torchvision.transforms import v2
from torchvision.transforms.v2 import functional as F


class RandomScale(v2.Transform):
    """Resizes image and label by one factor drawn uniformly from ``scale`` (the scale jitter
    of DeepLab's training recipe), raised where needed so that the result is at least
    ``min_size`` (H, W), aspect kept: a random crop of ``min_size`` then always fits, and no
    padding (which would need a label of its own) is ever added. Labels are resized with
    nearest neighbour."""

    def __init__(self, scale: tuple[float, float], min_size: tuple[int, int] = (1, 1)) -> None:
        super().__init__()
        if not 0 < scale[0] <= scale[1]:
            raise ValueError(f"scale must be 0 < min <= max, got {list(scale)}")
        self.scale = (float(scale[0]), float(scale[1]))
        self.min_size = (int(min_size[0]), int(min_size[1]))

    def make_params(self, flat_inputs: list) -> dict:
        h, w = v2.query_size(flat_inputs)
        factor = max(float(torch.empty(()).uniform_(*self.scale)), self.min_size[0] / h, self.min_size[1] / w)
        return {"size": [max(self.min_size[0], round(h * factor)), max(self.min_size[1], round(w * factor))]}

    def transform(self, inpt, params: dict):
        return self._call_kernel(F.resize, inpt, params["size"], antialias=True)


class PairedTransform:
    """Resize (optional) -> random rescale (optional, :class:`RandomScale`, never below the
    crop) -> random crop (optional) -> random horizontal flip (optional), the same draw applied
    to the uint8 image [3, H, W] and the label map [H, W]."""

    def __init__(self, resize: tuple[int, int] | None = None, crop: tuple[int, int] | None = None,
                 hflip: bool = False, scale: tuple[float, float] | None = None) -> None:
        steps: list = []
        if resize is not None:
            steps.append(v2.Resize(tuple(resize), antialias=True))
        if scale is not None:
            steps.append(RandomScale(tuple(scale), tuple(crop) if crop is not None else (1, 1)))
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
