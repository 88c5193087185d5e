"""``selseg make-ood-testset``: OoD objects pasted into in-distribution test frames, written in
the generic labelled OoD format (``images/``, ``labels/`` with train ids, the OoD id and the
ignore id), reproducible by seed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

from selseg.data.errors import DatasetError
from selseg.conventions import IGNORE_INDEX, OOD_LABEL
from selseg.data.object_sources import resize_labels, resize_object
from selseg.progress import ProgressCallback, tracked


def paste_objects(image: np.ndarray, seg: np.ndarray, objects, rng: np.random.Generator,
                  count: tuple[int, int], height: tuple[float, float], ood_id: int,
                  ignore_id: int, in_dist_objects=None, in_dist_fraction: float = 0.0,
                  frame_index: int | None = None, feather: float = 0.0) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """Pastes ``count`` (range) objects of height ``height`` (fraction of the frame) at
    uniform positions. Returns the image, the label map (train ids, ``ood_id`` on pasted
    OoD pixels, ``ignore_id`` on void) and what was pasted where.

    ``feather`` > 0 pastes with a soft edge, as a matting tool or a renderer would: the
    object's mask blurred by a Gaussian of that sigma (pixels) is its opacity, the labels
    follow the opacity's 0.5 level (the pasted pixels that are mostly object), so no sharp
    seam marks where the object ends.

    With ``in_dist_objects`` (items ``(rgb, mask, seg)``), each paste is one of them with
    chance ``in_dist_fraction``, labelled with its own train ids: a pasted region that is not
    OoD (never cut from the frame ``frame_index`` itself)."""
    if feather > 0 and in_dist_objects is not None:
        raise ValueError("feathered pastes of in-distribution cut-outs are not supported (their labels would need "
                         "the grown region)")
    image, label = image.copy(), np.where(seg == IGNORE_INDEX, ignore_id, seg).astype(np.uint8)
    h, w = seg.shape
    placed = []
    for _ in range(int(rng.integers(count[0], count[1] + 1))):
        in_dist = in_dist_objects is not None and rng.random() < in_dist_fraction
        source = in_dist_objects if in_dist else objects
        index = int(rng.integers(len(source)))
        if in_dist and frame_index is not None and len(source) > 1 and index == frame_index:
            index = (index + 1) % len(source)
        rgb, mask, *own = source[index]
        oh = max(4, min(h, round(rng.uniform(*height) * h)))
        obj_rgb, obj_mask = resize_object(rgb, mask, oh)
        if obj_rgb.shape[1] > w:  # too wide for the frame: scale to its width
            obj_rgb, obj_mask = resize_object(obj_rgb, obj_mask, max(4, int(oh * w / obj_rgb.shape[1])))
        top, left = int(rng.integers(0, h - obj_rgb.shape[0] + 1)), int(rng.integers(0, w - obj_rgb.shape[1] + 1))
        region = (slice(top, top + obj_rgb.shape[0]), slice(left, left + obj_rgb.shape[1]))
        if feather > 0:  # blend over the box grown by the blur's reach (clipped to the frame)
            region, obj_mask = feathered_paste(image, obj_rgb, obj_mask, top, left, feather)
        else:
            image[region][obj_mask] = obj_rgb[obj_mask]
        if in_dist:
            ids = resize_labels(own[0], *obj_mask.shape)
            label[region][obj_mask] = np.where(ids == IGNORE_INDEX, ignore_id, ids)[obj_mask]
        else:
            label[region][obj_mask] = ood_id
        placed.append({"object": source.describe(index), "in_distribution": in_dist, "top": top, "left": left,
                       "height": int(obj_rgb.shape[0]), "width": int(obj_rgb.shape[1]), "pixels": int(obj_mask.sum())})
    return image, label, placed


def feathered_paste(image: np.ndarray, rgb: np.ndarray, mask: np.ndarray, top: int, left: int,
                    sigma: float) -> tuple[tuple[slice, slice], np.ndarray]:
    """Pastes ``rgb`` [h, w, 3] with opacity = ``mask`` blurred by a Gaussian of ``sigma``
    pixels (scipy's, truncated at 4 sigma) at (top, left) of ``image``, in place. The blur
    reaches beyond the object's box, so the box is grown by that reach (the object's colours
    edge-replicated there) and clipped to the frame. Returns the grown region and the
    opacity's 0.5 level in it (the pixels to label as the object)."""
    from scipy.ndimage import gaussian_filter

    reach = int(4.0 * sigma + 0.5) + 1
    h, w = mask.shape
    alpha = gaussian_filter(np.pad(mask.astype(np.float64), reach), sigma, mode="constant", truncate=4.0)
    colour = np.pad(rgb.astype(np.float64), ((reach, reach), (reach, reach), (0, 0)), mode="edge")
    y0, x0 = max(0, top - reach), max(0, left - reach)
    y1, x1 = min(image.shape[0], top + h + reach), min(image.shape[1], left + w + reach)
    crop = (slice(y0 - top + reach, y1 - top + reach), slice(x0 - left + reach, x1 - left + reach))
    alpha, colour = np.clip(alpha[crop], 0.0, 1.0)[..., None], colour[crop]
    region = (slice(y0, y1), slice(x0, x1))
    image[region] = np.clip(np.round(alpha * colour + (1 - alpha) * image[region]), 0, 255).astype(np.uint8)
    return region, alpha[..., 0] >= 0.5


def make_ood_testset(frames, objects, out: str | Path, seed: int = 0, count: tuple[int, int] = (1, 2),
                     height: tuple[float, float] = (0.15, 0.4), ood_id: int = OOD_LABEL, ignore_id: int = IGNORE_INDEX,
                     limit: int | None = None, in_dist_fraction: float = 0.0, feather: float = 0.0,
                     progress: ProgressCallback | None = None) -> Path:
    """Writes ``out/images/NAME.png``, ``out/labels/NAME.png`` and ``out/manifest.json`` for
    every frame of ``frames`` (items with uint8 ``image`` [3, H, W], ``seg``, ``name``).
    ``in_dist_fraction`` of the pastes are shape cut-outs of other frames of ``frames``,
    keeping their labels (the seam control, :class:`~selseg.data.object_sources.FrameShapeCutouts`)."""
    from selseg.data.object_sources import FrameShapeCutouts

    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    in_dist_objects = FrameShapeCutouts(frames, seed) if in_dist_fraction > 0 else None
    table = getattr(frames, "class_table", None)
    manifest = {"class_table": table.to_dict() if table is not None else None,
                "seed": seed, "ood_id": ood_id, "ignore_id": ignore_id, "count": list(count),
                "height": list(height), "in_dist_fraction": in_dist_fraction, "feather": feather, "frames": {}}
    n = len(frames) if limit is None else min(limit, len(frames))
    for i in tracked(range(n), "pasting objects", n, progress):
        item = frames[i]
        if item["name"] in manifest["frames"]:
            raise DatasetError(f"{out}: two frames of the source are both named {item['name']!r}; a test folder "
                               "needs one name a frame")
        rng = np.random.default_rng((seed, i))
        image, label, placed = paste_objects(item["image"].permute(1, 2, 0).numpy(), item["seg"].numpy(), objects,
                                             rng, count, height, ood_id, ignore_id, in_dist_objects, in_dist_fraction, i,
                                             feather)
        Image.fromarray(image).save(out / "images" / f"{item['name']}.png")
        Image.fromarray(label).save(out / "labels" / f"{item['name']}.png")
        manifest["frames"][item["name"]] = placed
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return out
