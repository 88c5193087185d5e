"""Training items: an in-distribution sample together with a random image of the OoD pool."""

from __future__ import annotations

import torch
from torch.utils.data import Dataset


class WithOoDImage(Dataset):
    """Adds ``"ood_image"`` (uint8 [3, h, w]) to every item of ``in_dist``: a uniformly random
    image of ``ood``, drawn from the torch RNG of the loading process (seeded per worker by
    the DataLoader, so a seeded run is reproducible)."""

    def __init__(self, in_dist: Dataset, ood: Dataset) -> None:
        self.in_dist = in_dist
        self.ood = ood

    def __len__(self) -> int:
        return len(self.in_dist)

    def __getitem__(self, index: int) -> dict:
        item = dict(self.in_dist[index])
        item["ood_image"] = self.ood[int(torch.randint(len(self.ood), ()))]
        return item
