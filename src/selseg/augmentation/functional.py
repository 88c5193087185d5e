"""The functional core of DomainMix: pure tensor functions, batched, on any device.

Images are float RGB in [0, 1], [B, 3, H, W]; masks are [B, 1, H, W].
"""

from __future__ import annotations

import math

import torch
from kornia.color import hsv_to_rgb, rgb_to_hsv
from kornia.enhance import adjust_brightness, adjust_contrast, adjust_hue, adjust_saturation
from kornia.filters import gaussian_blur2d


def translate(images: torch.Tensor, dy: torch.Tensor, dx: torch.Tensor) -> torch.Tensor:
    """Shift each image by (dy[b], dx[b]) pixels: ``out[b, :, y, x] = images[b, :, y - dy, x - dx]``,
    with the border replicated where ``y - dy`` or ``x - dx`` falls outside the image.

    Works for images and, with a channel dimension, label maps ([B, C, H, W], any dtype).
    """
    b, c, h, w = images.shape
    ys = (torch.arange(h, device=images.device)[None, :] - dy[:, None]).clamp(0, h - 1)
    xs = (torch.arange(w, device=images.device)[None, :] - dx[:, None]).clamp(0, w - 1)
    rows = torch.gather(images, 2, ys[:, None, :, None].expand(b, c, h, w))
    return torch.gather(rows, 3, xs[:, None, None, :].expand(b, c, h, w))


def box_mask(top: torch.Tensor, left: torch.Tensor, height: torch.Tensor, width: torch.Tensor,
             size: tuple[int, int]) -> torch.Tensor:
    """bool [B, 1, H, W], True inside each sample's box (all arguments [B] int)."""
    ys = torch.arange(size[0], device=top.device)[None, :, None]
    xs = torch.arange(size[1], device=top.device)[None, None, :]
    inside = ((ys >= top[:, None, None]) & (ys < (top + height)[:, None, None])
              & (xs >= left[:, None, None]) & (xs < (left + width)[:, None, None]))
    return inside[:, None]


def gaussian_alpha(hard: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """Soft alpha [B, 1, H, W] = the hard mask blurred with a Gaussian of std ``sigma[b]``
    pixels (kornia ``gaussian_blur2d``, reflect border). ``sigma[b] <= 0`` keeps the hard mask."""
    hard = hard.float()
    soft = sigma > 0
    if not bool(soft.any()):
        return hard
    k = 2 * math.ceil(3 * float(sigma.max())) + 1
    k = min(k, 2 * (min(hard.shape[-2:]) // 2) - 1)  # the kernel must fit the image (reflect padding)
    blurred = gaussian_blur2d(hard, (k, k), sigma.clamp(min=1e-3)[:, None].expand(-1, 2).float())
    return torch.where(soft[:, None, None, None], blurred, hard)


def masked_circular_mean(angle: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Per-sample circular mean [B] of ``angle`` [B, 1, H, W] (radians) over ``weight``."""
    s = (torch.sin(angle) * weight).sum(dim=(1, 2, 3))
    c = (torch.cos(angle) * weight).sum(dim=(1, 2, 3))
    return torch.atan2(s, c)


def masked_mean(values: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Per-sample mean [B] of ``values`` [B, 1, H, W] over ``weight`` (0 where it is empty)."""
    return (values * weight).sum(dim=(1, 2, 3)) / weight.sum(dim=(1, 2, 3)).clamp(min=1e-8)


HUE_VALUE_METHODS = ("shift", "chroma_gamma")
# chroma_gamma: a region whose mean chroma vector is shorter than this is (close to) grey: the
# hue rotation is scaled down in proportion, to none for exact greys
GREY_CHROMA = 0.05


def mean_chroma_vector(hue: torch.Tensor, chroma: torch.Tensor, region: torch.Tensor) -> torch.Tensor:
    """Per-sample mean of ``chroma x (cos hue, sin hue)`` over ``region`` [B, 1, H, W]:
    [B, 2]. Its angle is the chroma-weighted mean hue, its length how colourful and how
    concentrated in hue the region is (0 for grey)."""
    n = region.sum(dim=(1, 2, 3)).clamp(min=1e-8)
    w = chroma * region
    return torch.stack([(w * torch.cos(hue)).sum(dim=(1, 2, 3)), (w * torch.sin(hue)).sum(dim=(1, 2, 3))], 1) / n[:, None]


def gamma_for_mean(values: torch.Tensor, weight: torch.Tensor, target: torch.Tensor,
                   steps: int = 40, log_range: float = math.log(16.0)) -> torch.Tensor:
    """Per-sample gamma [B] such that the weighted mean of ``values ** gamma`` over ``weight``
    equals ``target`` [B], for ``values`` [B, 1, H, W] in [0, 1]: bisection on log(gamma) in
    [-log_range, log_range] (the mean of v**gamma falls as gamma grows). Targets out of reach
    (e.g. a black crop) give the nearest end of the range."""
    v = values.clamp(0.0, 1.0)
    lo = torch.full_like(target, -log_range)
    hi = torch.full_like(target, log_range)
    for _ in range(steps):
        mid = (lo + hi) / 2
        too_bright = masked_mean(v ** mid.exp()[:, None, None, None], weight) > target
        lo, hi = torch.where(too_bright, mid, lo), torch.where(too_bright, hi, mid)
    return ((lo + hi) / 2).exp()


def match_hue_value(crop: torch.Tensor, crop_region: torch.Tensor, target: torch.Tensor,
                    target_region: torch.Tensor, method: str = "shift") -> torch.Tensor:
    """Move the mean hue and mean value (HSV) of ``crop`` over ``crop_region`` to the means of
    ``target`` over ``target_region``.

    ``shift`` (the paper's words taken literally): the hue is rotated by the difference of the
    plain circular means (every pixel counts alike, grey ones too, whose hue is noise or 0),
    and the value shifted additively, clipped to [0, 1] (exact unless clipped).

    ``chroma_gamma`` (ours): the value is matched by a gamma curve ``v ** gamma``
    (:func:`gamma_for_mean`): monotone, never clipped, black stays black, where ``shift`` would
    wash a crop out to white or crush it to black. Then the hue means are weighted by each
    pixel's chroma (saturation x value, the crop's after the gamma), so grey pixels, whose hue
    is undefined, do not pull them: the rotation aligns the mean chroma vectors
    (:func:`mean_chroma_vector`), in full when both are at least ``GREY_CHROMA`` long, scaled
    down in proportion below, none when either region is exactly grey.

    Args:
        crop, target: [B, 3, H, W] RGB in [0, 1].
        crop_region, target_region: [B, 1, H, W] bool or float weights.
        method: ``shift`` or ``chroma_gamma``.

    Returns:
        The adjusted crop, [B, 3, H, W] RGB in [0, 1]; samples with an empty region unchanged.
    """
    if method not in HUE_VALUE_METHODS:
        raise ValueError(f"hue/value matching method must be one of {HUE_VALUE_METHODS}, got {method!r}")
    cw, tw = crop_region.float(), target_region.float()
    hsv_crop, hsv_target = rgb_to_hsv(crop), rgb_to_hsv(target)
    h, s, v = hsv_crop.split(1, dim=1)
    t_h, t_s, t_v = hsv_target.split(1, dim=1)
    valid = (cw.sum(dim=(1, 2, 3)) > 0) & (tw.sum(dim=(1, 2, 3)) > 0)
    if method == "shift":
        d_hue = masked_circular_mean(t_h, tw) - masked_circular_mean(h, cw)
        d_val = masked_mean(t_v, tw) - masked_mean(v, cw)
        h = torch.remainder(h + (d_hue * valid)[:, None, None, None], 2 * math.pi)
        v = (v + (d_val * valid)[:, None, None, None]).clamp(0, 1)
    else:
        gamma = torch.where(valid, gamma_for_mean(v, cw, masked_mean(t_v, tw)), torch.ones(()))
        v = v.clamp(0, 1) ** gamma[:, None, None, None]
        z_crop, z_target = mean_chroma_vector(h, s * v, cw), mean_chroma_vector(t_h, t_s * t_v, tw)
        d_hue = torch.atan2(z_target[:, 1], z_target[:, 0]) - torch.atan2(z_crop[:, 1], z_crop[:, 0])
        d_hue = torch.remainder(d_hue + math.pi, 2 * math.pi) - math.pi  # the short way round
        strength = (torch.minimum(z_crop.norm(dim=1), z_target.norm(dim=1)) / GREY_CHROMA).clamp(max=1)
        h = torch.remainder(h + (d_hue * strength * valid)[:, None, None, None], 2 * math.pi)
    return hsv_to_rgb(torch.cat([h, s, v], dim=1)).clamp(0, 1)


def blend(background: torch.Tensor, layer: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """``background x (1 - alpha) + layer x alpha``."""
    return background * (1 - alpha) + layer * alpha


def colour_jitter(images: torch.Tensor, brightness: torch.Tensor, contrast: torch.Tensor,
                  saturation: torch.Tensor, hue: torch.Tensor) -> torch.Tensor:
    """Per-sample colour jitter with given factors (kornia.enhance), in this order:
    brightness (additive offset), contrast (multiplicative), saturation (multiplicative),
    hue (radians). Factors are [B]; identity = 0, 1, 1, 0."""
    out = adjust_brightness(images, brightness)
    out = adjust_contrast(out, contrast)
    out = adjust_saturation(out, saturation)
    return adjust_hue(out, hue).clamp(0, 1)
