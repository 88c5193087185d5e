"""``selseg make-ood-testset``: OoD objects pasted into in-distribution test frames, written in
the generic labelled OoD format (``images/``, ``labels/`` with train ids, the OoD id and the
ignore id), reproducible by seed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

from selseg.conventions import IGNORE_INDEX
from selseg.data.object_sources import resize_object


def paste_objects(image: np.ndarray, seg: np.ndarray, objects, rng: np.random.Generator,
                  count: tuple[int, int], height: tuple[float, float], ood_id: int,
                  ignore_id: int) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """Pastes ``count`` (range) objects of height ``height`` (fraction of the frame) at
    uniform positions. Returns the image, the label map (train ids, ``ood_id`` on pasted
    pixels, ``ignore_id`` on void) and what was pasted where."""
    image, label = image.copy(), np.where(seg == IGNORE_INDEX, ignore_id, seg).astype(np.uint8)
    h, w = seg.shape
    placed = []
    for _ in range(int(rng.integers(count[0], count[1] + 1))):
        index = int(rng.integers(len(objects)))
        rgb, mask = objects[index]
        oh = max(4, min(h, round(rng.uniform(*height) * h)))
        rgb, mask = resize_object(rgb, mask, oh)
        if rgb.shape[1] > w:  # too wide for the frame: scale to its width
            rgb, mask = resize_object(rgb, mask, max(4, int(oh * w / rgb.shape[1])))
        top, left = int(rng.integers(0, h - rgb.shape[0] + 1)), int(rng.integers(0, w - rgb.shape[1] + 1))
        region = (slice(top, top + rgb.shape[0]), slice(left, left + rgb.shape[1]))
        image[region][mask] = rgb[mask]
        label[region][mask] = ood_id
        placed.append({"object": objects.describe(index), "top": top, "left": left,
                       "height": int(rgb.shape[0]), "width": int(rgb.shape[1]), "pixels": int(mask.sum())})
    return image, label, placed


def make_ood_testset(frames, objects, out: str | Path, seed: int = 0, count: tuple[int, int] = (1, 2),
                     height: tuple[float, float] = (0.15, 0.4), ood_id: int = 254, ignore_id: int = 255,
                     limit: int | None = None) -> Path:
    """Writes ``out/images/NAME.png``, ``out/labels/NAME.png`` and ``out/manifest.json`` for
    every frame of ``frames`` (items with uint8 ``image`` [3, H, W], ``seg``, ``name``)."""
    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    manifest = {"seed": seed, "ood_id": ood_id, "ignore_id": ignore_id, "count": list(count),
                "height": list(height), "frames": {}}
    n = len(frames) if limit is None else min(limit, len(frames))
    for i in range(n):
        item = frames[i]
        rng = np.random.default_rng((seed, i))
        image, label, placed = paste_objects(item["image"].permute(1, 2, 0).numpy(), item["seg"].numpy(), objects,
                                             rng, count, height, ood_id, ignore_id)
        Image.fromarray(image).save(out / "images" / f"{item['name']}.png")
        Image.fromarray(label).save(out / "labels" / f"{item['name']}.png")
        manifest["frames"][item["name"]] = placed
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return out
