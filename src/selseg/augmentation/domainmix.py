"""DomainMix (paper, "Using OoD Data" and "Data Augmentation"): crops pasted between the
in-distribution and the OoD dataset in both directions and within each dataset, blended with
a Gaussian kernel, hue/value matched to the region they replace, and colour-jittered."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from selseg.augmentation.boxes import sample_boxes
from selseg.augmentation.functional import (HUE_VALUE_METHODS, blend, box_mask, colour_jitter, gaussian_alpha,
                                            match_hue_value, translate)
from selseg.conventions import IGNORE_INDEX, OOD


@dataclass
class DomainMixParams:
    """One draw for a batch of B samples with up to M crops each.

    ``src_index`` indexes the pool ``[in-dist images 0..B-1, OoD images B..2B-1]``.
    """

    background_is_ood: torch.Tensor  # bool [B]: the sample's background is its OoD image
    src_index: torch.Tensor  # int64 [B, M]
    src_box: torch.Tensor  # int64 [B, M, 4]: (top, left, height, width) in the source
    dst_pos: torch.Tensor  # int64 [B, M, 2]: (top, left) in the destination
    active: torch.Tensor  # bool [B, M]
    same_dataset: torch.Tensor  # bool [B, M]: the crop comes from the background's dataset
    sigma: torch.Tensor  # float [B, M]: Gaussian blend std in pixels (0 = hard paste)
    jitter: torch.Tensor  # float [B, 4]: brightness offset, contrast, saturation factors, hue (radians)


class DomainMix:
    """Sample, then apply.

    The batch is a dict with ``image`` [B, 3, H, W] (uint8 or float in [0, 1]), ``seg``
    [B, H, W] train ids, ``ood_target`` [B, H, W] (0, 1, IGNORE_INDEX) and ``ood_image``
    [B, 3, H, W], the sample's image from the OoD dataset, same size. OoD pixels carry
    seg = IGNORE_INDEX and ood_target = OOD; in-distribution pixels carry their labels.

    Args:
        probability: chance that a sample gets crops at all (then 1..max_crops of them).
        max_crops, crop_area, crop_aspect: crop count, area fraction and width/height range.
        ood_background_probability: chance that a sample's background is its OoD image
            (in-distribution crops pasted into an OoD image).
        same_dataset_probability: chance that a crop comes from the background's own dataset
            (another sample's image), so the origin of a crop is no shortcut.
        blend_sigma: range of the Gaussian blend's std in pixels; (0, 0) = hard paste.
        match_hue_value: move each crop's mean hue and value to those of the region it replaces.
        hue_value_method: how (:func:`~selseg.augmentation.functional.match_hue_value`):
            ``shift`` (plain means, additive clipped value; the paper's words) or
            ``chroma_gamma`` (chroma-weighted hue means, gamma curve for the value; ours).
        jitter: (brightness, contrast, saturation, hue) strengths: offsets ~ U(-b, b),
            factors ~ U(1 - c, 1 + c), U(1 - s, 1 + s), hue ~ U(-h, h) turns; zeros disable.
        border_label: ``hard`` (labels follow the hard crop rectangle; blended pixels outside
            it keep the background's label) or ``ignore`` (pixels whose alpha lies inside
            ``border_band`` get IGNORE_INDEX for segmentation and OoD).
    """

    def __init__(self, probability: float = 1.0, max_crops: int = 3, crop_area: tuple[float, float] = (0.02, 0.2),
                 crop_aspect: tuple[float, float] = (0.5, 2.0), ood_background_probability: float = 0.25,
                 same_dataset_probability: float = 0.25, blend_sigma: tuple[float, float] = (1.0, 3.0),
                 match_hue_value: bool = True, jitter: tuple[float, float, float, float] = (0.2, 0.2, 0.2, 0.05),
                 border_label: str = "hard", border_band: tuple[float, float] = (0.1, 0.9),
                 hue_value_method: str = "shift") -> None:
        if hue_value_method not in HUE_VALUE_METHODS:
            raise ValueError(f"hue_value_method must be one of {HUE_VALUE_METHODS}, got {hue_value_method!r}")
        if border_label not in ("hard", "ignore"):
            raise ValueError(f"border_label must be 'hard' or 'ignore', got {border_label!r}")
        self.probability, self.max_crops = probability, max_crops
        self.crop_area, self.crop_aspect = tuple(crop_area), tuple(crop_aspect)
        self.ood_background_probability = ood_background_probability
        self.same_dataset_probability = same_dataset_probability
        self.blend_sigma = tuple(blend_sigma)
        self.match_hue_value, self.hue_value_method = match_hue_value, hue_value_method
        self.jitter = tuple(jitter)
        self.border_label, self.border_band = border_label, tuple(border_band)

    def sample(self, batch: int, height: int, width: int, generator: torch.Generator | None = None) -> DomainMixParams:
        g, m = generator, self.max_crops
        boxes, active = sample_boxes(batch, height, width, m, self.probability, self.crop_area, self.crop_aspect, g)
        h, w = boxes[..., 2], boxes[..., 3]
        dst = torch.stack([(torch.rand(batch, m, generator=g) * (height - h + 1)).floor().long(),
                           (torch.rand(batch, m, generator=g) * (width - w + 1)).floor().long()], dim=-1)
        bg_ood = torch.rand(batch, generator=g) < self.ood_background_probability
        same = torch.rand(batch, m, generator=g) < self.same_dataset_probability
        offset = torch.randint(1, max(batch, 2), (batch, m), generator=g) if batch > 1 else torch.zeros(batch, m, dtype=torch.long)
        own = torch.arange(batch)[:, None].expand(batch, m)
        src_sample = torch.where(same, (own + offset) % batch, own)
        src_is_ood = bg_ood[:, None] ^ ~same
        lo, hi = self.blend_sigma
        sigma = lo + (hi - lo) * torch.rand(batch, m, generator=g)
        b, c, s, hue = self.jitter
        u = torch.rand(batch, 4, generator=g) * 2 - 1
        jitter = torch.stack([b * u[:, 0], 1 + c * u[:, 1], 1 + s * u[:, 2], 2 * math.pi * hue * u[:, 3]], dim=1)
        return DomainMixParams(bg_ood, src_sample + batch * src_is_ood.long(), boxes, dst, active, same, sigma, jitter)

    def apply(self, params: DomainMixParams, batch: dict) -> dict:
        image, ood_image = batch["image"], batch["ood_image"]
        if image.ndim != 4 or image.shape[1] != 3 or ood_image.shape != image.shape:
            raise ValueError(f"DomainMix needs image and ood_image both [B, 3, H, W] of one size, got "
                             f"{tuple(image.shape)} and {tuple(ood_image.shape)}")
        n, _, height, width = image.shape
        dev = image.device
        p = {k: v.to(dev) for k, v in vars(params).items()}
        to_float = (lambda x: x.float() / 255.0) if image.dtype == torch.uint8 else (lambda x: x.float())
        pool = torch.cat([to_float(image), to_float(ood_image)])
        pool_seg = torch.cat([batch["seg"], torch.full_like(batch["seg"], IGNORE_INDEX)])[:, None]
        pool_ood = torch.cat([batch["ood_target"], torch.full_like(batch["ood_target"], OOD)])[:, None]
        background = torch.arange(n, device=dev) + n * p["background_is_ood"].long()
        out, seg, ood = pool[background], pool_seg[background], pool_ood[background]
        pasted = torch.zeros(n, 1, height, width, dtype=torch.bool, device=dev)
        band = torch.zeros_like(pasted)
        for m in range(p["active"].shape[1]):
            active = p["active"][:, m]
            if not bool(active.any()):
                continue
            src = p["src_index"][:, m]
            top, left, h, w = p["src_box"][:, m].unbind(-1)
            dtop, dleft = p["dst_pos"][:, m].unbind(-1)
            dy, dx = dtop - top, dleft - left
            layer = translate(pool[src], dy, dx)
            hard = box_mask(dtop, dleft, h, w, (height, width)) & active[:, None, None, None]
            if self.match_hue_value:
                layer = match_hue_value(layer, hard, out, hard, self.hue_value_method)
            alpha = gaussian_alpha(hard, p["sigma"][:, m] * active)
            out = blend(out, layer, alpha)
            seg = torch.where(hard, translate(pool_seg[src], dy, dx), seg)
            ood = torch.where(hard, translate(pool_ood[src], dy, dx), ood)
            pasted |= hard
            lo, hi = self.border_band
            band = (band & ~hard) | ((alpha > lo) & (alpha < hi))
        if self.border_label == "ignore":
            seg, ood = seg.masked_fill(band, IGNORE_INDEX), ood.masked_fill(band, IGNORE_INDEX)
        j = p["jitter"]
        out = colour_jitter(out, j[:, 0], j[:, 1], j[:, 2], j[:, 3])
        result = dict(batch)
        result.update(image=out, seg=seg[:, 0], ood_target=ood[:, 0], pasted=pasted[:, 0])
        return result

    def __call__(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        b, _, h, w = batch["image"].shape
        return self.apply(self.sample(b, h, w, generator), batch)
