"""A grid of augmented training samples with the OoD label outlined (the paper's Fig. 3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from selseg.augmentation import DomainMix, build_augmentation
from selseg.conventions import IGNORE_INDEX, OOD
from selseg.data.datamodule import SelSegDataModule
from selseg.training.module import initial_ood_target


def augmented_samples(cfg, count: int, seed: int = 0) -> dict:
    """``count`` training samples after the config's augmentation. For DomainMix the first
    half get an in-distribution background and the second half an OoD background, so both
    directions are shown whatever the configured probability."""
    torch.manual_seed(seed)
    dm = SelSegDataModule(cfg.data)
    loader = DataLoader(dm.training_items(), batch_size=count, shuffle=True)
    batch = next(iter(loader))
    batch["ood_target"] = initial_ood_target(batch["seg"], cfg.data.void_is_ood)
    aug = build_augmentation(cfg.augmentation)
    g = torch.Generator().manual_seed(seed)
    if isinstance(aug, DomainMix):
        b, _, h, w = batch["image"].shape
        params = aug.sample(b, h, w, g)
        params.background_is_ood = torch.arange(b) >= b // 2
        # keep the crop sources consistent with the forced backgrounds
        src_is_ood = params.background_is_ood[:, None] ^ ~params.same_dataset
        params.src_index = params.src_index % b + b * src_is_ood.long()
        return aug.apply(params, batch)
    return aug(batch, g)


def draw_grid(samples: dict, out: Path, columns: int = 4, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    images = samples["image"]
    images = images.float() / 255 if images.dtype == torch.uint8 else images
    n = images.shape[0]
    rows = -(-n // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3 * columns, 3 * rows * images.shape[2] / images.shape[3] + 0.4),
                             squeeze=False)
    for i, ax in enumerate(axes.flat):
        ax.axis("off")
        if i >= n:
            continue
        ax.imshow(images[i].permute(1, 2, 0).clamp(0, 1).numpy())
        ood = (samples["ood_target"][i] == OOD).numpy().astype(float)
        ignored = (samples["ood_target"][i] == IGNORE_INDEX).numpy().astype(float)
        if ood.any() and not ood.all():
            ax.contour(ood, levels=[0.5], colors="cyan", linewidths=1.0)
        if ignored.any():
            ax.contour(ignored, levels=[0.5], colors="yellow", linewidths=0.6)
        share = float(np.mean(ood))
        ax.set_title(f"OoD {share:.0%} of pixels", fontsize=8)
    fig.suptitle(title + "\ncyan: outline of the OoD label; yellow: ignored pixels", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return Path(out)
