"""A pasted-OoD test set built on the fly: elliptical cut-outs of held-out OoD images pasted
into in-distribution test frames (the paper's OoD detection task, with random shape masks)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from selseg.conventions import IGNORE_INDEX, IN_DIST, OOD


def ellipse_mask(rng: np.random.Generator, height: int, width: int, radius: tuple[float, float]) -> torch.Tensor:
    """bool [H, W]: a random axis-aligned ellipse with radii in ``radius`` x the image side."""
    ry, rx = rng.uniform(*radius) * height, rng.uniform(*radius) * width
    cy, cx = rng.uniform(ry, max(ry, height - ry)), rng.uniform(rx, max(rx, width - rx))
    ys, xs = np.mgrid[0:height, 0:width]
    return torch.from_numpy(((ys - cy) / ry) ** 2 + ((xs - cx) / rx) ** 2 <= 1.0)


class PastedOoDDataset(Dataset):
    """Item i: frame i of ``labelled`` with one OoD cut-out pasted, drawn from a generator
    seeded by (seed, i), so the set is the same in every run.

    Items: ``image`` uint8 [3, H, W], ``seg`` (IGNORE_INDEX where pasted), ``ood_target``
    (1 pasted, 0 in-distribution, IGNORE_INDEX on the frame's void pixels, which are excluded
    from the OoD metrics), ``name``.
    """

    def __init__(self, labelled: Dataset, ood_images: Dataset, seed: int = 0,
                 radius: tuple[float, float] = (0.1, 0.25)) -> None:
        self.labelled, self.ood_images, self.seed, self.radius = labelled, ood_images, seed, radius

    def __len__(self) -> int:
        return len(self.labelled)

    def __getitem__(self, index: int) -> dict:
        item = self.labelled[index]
        rng = np.random.default_rng((self.seed, index))
        image, seg = item["image"], item["seg"]
        _, h, w = image.shape
        source = self.ood_images[int(rng.integers(len(self.ood_images)))]
        source = F.interpolate(source[None].float(), size=(h, w), mode="bilinear", align_corners=False)[0]
        mask = ellipse_mask(rng, h, w, self.radius)
        ood_target = torch.full((h, w), IN_DIST, dtype=torch.uint8).masked_fill(seg == IGNORE_INDEX, IGNORE_INDEX)
        return {"image": torch.where(mask, source.round().clamp(0, 255).to(torch.uint8), image),
                "seg": seg.masked_fill(mask, IGNORE_INDEX), "ood_target": ood_target.masked_fill(mask, OOD),
                "name": item["name"]}
