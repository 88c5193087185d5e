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


def match_hue_value(crop: torch.Tensor, crop_region: torch.Tensor, target: torch.Tensor,
                    target_region: torch.Tensor) -> torch.Tensor:
    """Shift the hue (on the circle) and the value (HSV) of ``crop`` so that their means over
    ``crop_region`` equal the means of ``target`` over ``target_region``.

    The hue is rotated by the difference of circular means (rotation moves the circular mean
    exactly); the value is shifted additively and clipped to [0, 1] (exact unless clipped).

    Args:
        crop, target: [B, 3, H, W] RGB in [0, 1].
        crop_region, target_region: [B, 1, H, W] bool or float weights.

    Returns:
        The adjusted crop, [B, 3, H, W] RGB in [0, 1]; samples with an empty region unchanged.
    """
    cw, tw = crop_region.float(), target_region.float()
    hsv_crop, hsv_target = rgb_to_hsv(crop), rgb_to_hsv(target)
    h, s, v = hsv_crop.split(1, dim=1)
    d_hue = masked_circular_mean(hsv_target[:, :1], tw) - masked_circular_mean(h, cw)
    d_val = masked_mean(hsv_target[:, 2:], tw) - masked_mean(v, cw)
    valid = (cw.sum(dim=(1, 2, 3)) > 0) & (tw.sum(dim=(1, 2, 3)) > 0)
    d_hue, d_val = d_hue * valid, d_val * valid
    h = torch.remainder(h + d_hue[:, None, None, None], 2 * math.pi)
    v = (v + d_val[:, None, None, None]).clamp(0, 1)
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
