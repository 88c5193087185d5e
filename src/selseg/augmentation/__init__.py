"""Paste augmentations: every one is called as ``augmentation(batch, generator) -> batch``."""

from selseg.augmentation.cutmix import CutMix, CutMixParams, NoPaste
from selseg.augmentation.domainmix import DomainMix, DomainMixParams
from selseg.augmentation.frame_corruption import FrameCorruption, Sequential


def build_augmentation(cfg, corruption=None):
    """The augmentation named by an ``AugmentationConfig``, followed by whole-frame corruption
    when a stage's ``CorruptionConfig`` (``corruption``) gives it a non-zero probability."""
    paste = _paste(cfg)
    if corruption is None or corruption.probability == 0:
        return paste
    return Sequential(paste, FrameCorruption(corruption.probability, list(corruption.names),
                                             tuple(corruption.severities)))


def _paste(cfg):
    if cfg.name == "none":
        return NoPaste()
    if cfg.name == "cutmix":
        return CutMix(cfg.probability, cfg.max_crops, tuple(cfg.crop_area), tuple(cfg.crop_aspect))
    if cfg.name == "domainmix":
        return DomainMix(cfg.probability, cfg.max_crops, tuple(cfg.crop_area), tuple(cfg.crop_aspect),
                         cfg.ood_background_probability, cfg.same_dataset_probability, tuple(cfg.blend_sigma),
                         cfg.match_hue_value, tuple(cfg.jitter), cfg.border_label, tuple(cfg.border_band),
                         cfg.hue_value_method)
    raise ValueError(f"unknown augmentation {cfg.name!r}")


__all__ = ["CutMix", "CutMixParams", "DomainMix", "DomainMixParams", "FrameCorruption", "NoPaste", "Sequential",
           "build_augmentation"]
