"""Random crop boxes and their pixel masks."""

from __future__ import annotations

import math

import torch

from selseg.augmentation.functional import box_mask


def sample_boxes(batch: int, height: int, width: int, max_crops: int, probability: float,
                 area: tuple[float, float], aspect: tuple[float, float],
                 generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Up to ``max_crops`` boxes per sample, inside the image.

    Each sample gets crops with ``probability``; then 1..max_crops of them (uniform), each of
    area fraction ~ U(area) and aspect ratio (width / height) log-uniform in ``aspect``,
    clipped to the image, at a uniform position.

    Returns:
        ``boxes`` int64 [B, M, 4] as (top, left, height, width) and ``active`` bool [B, M].
    """
    g = generator
    shape = (batch, max_crops)
    pasted = torch.rand(batch, generator=g) < probability
    count = torch.randint(1, max_crops + 1, (batch,), generator=g)
    active = pasted[:, None] & (torch.arange(max_crops)[None, :] < count[:, None])
    frac = area[0] + (area[1] - area[0]) * torch.rand(shape, generator=g)
    log_lo, log_hi = math.log(aspect[0]), math.log(aspect[1])
    ratio = torch.exp(log_lo + (log_hi - log_lo) * torch.rand(shape, generator=g))
    h = torch.sqrt(frac * height * width / ratio).round().clamp(1, height).long()
    w = (h * ratio).round().clamp(1, width).long()
    top = (torch.rand(shape, generator=g) * (height - h + 1)).floor().long()
    left = (torch.rand(shape, generator=g) * (width - w + 1)).floor().long()
    return torch.stack([top, left, h, w], dim=-1), active


def box_masks(boxes: torch.Tensor, active: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """bool [B, M, H, W]: pixel (y, x) is inside box m of sample b (and the box is active)."""
    b, m, _ = boxes.shape
    flat = boxes.reshape(b * m, 4).unbind(-1)
    inside = box_mask(*flat, (height, width)).reshape(b, m, height, width)
    return inside & active[..., None, None]
