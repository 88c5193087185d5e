"""The distribution shifts of a shifted test set: ImageNet-C's common corruptions (noise, blur,
weather, digital; Hendrycks & Dietterich 2019, through the ``imagecorruptions`` package, as
Cityscapes-C does for segmentation) and colour-space shifts for the paper's "colour space
shifts" (hue rotation, white balance, night-like darkening; kornia). Every corruption maps a
uint8 RGB frame (H, W, 3) to one of the same size at a severity 1-5, deterministically from a
seed, and leaves every pixel where it was: the frame's labels stay valid.

Left out of the test catalogue: ImageNet-C's ``elastic_transform`` moves pixels and not the
labels, and its four validation corruptions (speckle noise, Gaussian blur, spatter, saturate)
are held out there for tuning; they are :data:`HELD_OUT`, which training may use
(``stages.NAME.corruption``) without seeing a test corruption."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

SEVERITIES = (1, 2, 3, 4, 5)


@dataclass(frozen=True)
class Corruption:
    name: str
    family: str  # noise | blur | weather | digital | colour
    apply: Callable[[np.ndarray, int, int], np.ndarray]  # (uint8 HxWx3, severity, seed) -> uint8 HxWx3


def _imagenet_c(name: str, takes_seed: bool = False):
    def apply(image: np.ndarray, severity: int, seed: int) -> np.ndarray:
        from imagecorruptions import corrupt

        # the package draws from numpy's global generator (and, for two corruptions, from a seed
        # argument): seeded here, and the caller's global state restored
        state = np.random.get_state()
        np.random.seed(seed)
        try:
            extra = {"seed": seed} if takes_seed else {}
            return corrupt(image, severity=severity, corruption_name=name, **extra)
        finally:
            np.random.set_state(state)
    return apply


def _as_tensor(image: np.ndarray) -> torch.Tensor:
    return torch.tensor(image).permute(2, 0, 1)[None].float() / 255  # a copy: frames may be read-only


def _as_image(tensor: torch.Tensor) -> np.ndarray:
    return (tensor[0].clamp(0, 1) * 255).round().byte().permute(1, 2, 0).numpy()


def _sign(seed: int) -> float:
    return 1.0 if np.random.default_rng(seed).random() < 0.5 else -1.0


def hue_rotation(image: np.ndarray, severity: int, seed: int) -> np.ndarray:
    """Hue rotated by 18 degrees per severity (up to 90), in a direction drawn from the seed."""
    from kornia.enhance import adjust_hue

    return _as_image(adjust_hue(_as_tensor(image), _sign(seed) * severity * math.pi / 10))


def white_balance(image: np.ndarray, severity: int, seed: int) -> np.ndarray:
    """A colour cast along the blue-yellow axis (colour temperature): CIELAB b* shifted by 8 per
    severity (up to 40), warm or cold as drawn from the seed."""
    from kornia.color import lab_to_rgb, rgb_to_lab

    lab = rgb_to_lab(_as_tensor(image))
    lab[:, 2] += _sign(seed) * 8.0 * severity
    return _as_image(lab_to_rgb(lab, clip=True))


def night(image: np.ndarray, severity: int, seed: int) -> np.ndarray:
    """Night-like darkening: gamma 1 + 0.5 * severity (up to 3.5) and gain 1 - 0.1 * severity
    (down to 0.5): shadows sink faster than highlights, as in an under-exposed frame."""
    from kornia.enhance import adjust_gamma

    return _as_image(adjust_gamma(_as_tensor(image), 1 + 0.5 * severity, 1 - 0.1 * severity))


CORRUPTIONS: dict[str, Corruption] = {c.name: c for c in (
    Corruption("gaussian_noise", "noise", _imagenet_c("gaussian_noise")),
    Corruption("shot_noise", "noise", _imagenet_c("shot_noise")),
    Corruption("impulse_noise", "noise", _imagenet_c("impulse_noise", takes_seed=True)),
    Corruption("defocus_blur", "blur", _imagenet_c("defocus_blur")),
    Corruption("glass_blur", "blur", _imagenet_c("glass_blur", takes_seed=True)),
    Corruption("motion_blur", "blur", _imagenet_c("motion_blur")),
    Corruption("zoom_blur", "blur", _imagenet_c("zoom_blur")),
    Corruption("snow", "weather", _imagenet_c("snow")),
    Corruption("frost", "weather", _imagenet_c("frost")),
    Corruption("fog", "weather", _imagenet_c("fog")),
    Corruption("brightness", "weather", _imagenet_c("brightness")),
    Corruption("contrast", "digital", _imagenet_c("contrast")),
    Corruption("pixelate", "digital", _imagenet_c("pixelate")),
    Corruption("jpeg_compression", "digital", _imagenet_c("jpeg_compression")),
    Corruption("hue_rotation", "colour", hue_rotation),
    Corruption("white_balance", "colour", white_balance),
    Corruption("night", "colour", night),
)}
FAMILIES: tuple[str, ...] = tuple(dict.fromkeys(c.family for c in CORRUPTIONS.values()))
# ImageNet-C's validation corruptions: never in a shifted test set (``resolve_corruptions`` does
# not know them), so training on them leaves every test corruption unseen
HELD_OUT: dict[str, Corruption] = {c.name: c for c in (
    Corruption("speckle_noise", "held-out", _imagenet_c("speckle_noise")),
    Corruption("gaussian_blur", "held-out", _imagenet_c("gaussian_blur")),
    Corruption("spatter", "held-out", _imagenet_c("spatter")),
    Corruption("saturate", "held-out", _imagenet_c("saturate")),
)}


def resolve_corruptions(names) -> list[str]:
    """Corruption names from a list of corruption and family names (``all``: every one), in the
    catalogue's order; a ValueError names what is unknown."""
    names = list(names)
    unknown = sorted(set(names) - set(CORRUPTIONS) - set(FAMILIES) - {"all"})
    if unknown:
        raise ValueError(f"unknown corruptions {unknown}: known are {list(CORRUPTIONS)}, the families "
                         f"{list(FAMILIES)} and 'all'")
    return [c.name for c in CORRUPTIONS.values() if "all" in names or c.name in names or c.family in names]


def corrupt(image: np.ndarray, name: str, severity: int, seed: int = 0) -> np.ndarray:
    """``image`` (uint8 H x W x 3, both sides >= 32) under corruption ``name`` (of
    :data:`CORRUPTIONS` or :data:`HELD_OUT`) at ``severity``."""
    catalogue = {**CORRUPTIONS, **HELD_OUT}
    if name not in catalogue:
        raise ValueError(f"unknown corruption {name!r}: known are {list(catalogue)}")
    if severity not in SEVERITIES:
        raise ValueError(f"severity {severity!r} must be one of {list(SEVERITIES)}")
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3 or min(image.shape[:2]) < 32:
        raise ValueError(f"corruptions take uint8 RGB frames of at least 32 x 32 pixels, got {image.dtype} "
                         f"{image.shape}")
    out = catalogue[name].apply(image, severity, seed)
    if out.shape != image.shape:  # the package returns frames cropped by a pixel for some odd sizes
        raise ValueError(f"corruption {name} returned a {out.shape} frame for a {image.shape} one")
    return np.asarray(out, dtype=np.uint8)
