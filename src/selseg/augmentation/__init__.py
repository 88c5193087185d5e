"""Paste augmentations: every one is called as ``augmentation(batch, generator) -> batch``."""

from selseg.augmentation.cutmix import CutMix, CutMixParams, NoPaste


def build_augmentation(cfg):
    """The augmentation named by an ``AugmentationConfig``."""
    if cfg.name == "none":
        return NoPaste()
    if cfg.name == "cutmix":
        return CutMix(cfg.probability, cfg.max_crops, tuple(cfg.crop_area), tuple(cfg.crop_aspect))
    raise ValueError(f"unknown augmentation {cfg.name!r}")


__all__ = ["CutMix", "CutMixParams", "NoPaste", "build_augmentation"]
