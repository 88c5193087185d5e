"""The demo's embedded dataset, generated on the fly: procedural street scenes in the SegNet
layout (class table ``synthetic_streets``) and an OoD folder of real photographs bundled with
scikit-image."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

SKY, BUILDING, ROAD, VEGETATION, CAR, VOID = range(6)
# colour photographs shipped inside scikit-image (no download)
SKIMAGE_PHOTOS = ("astronaut", "chelsea", "coffee", "rocket", "hubble_deep_field", "ihc", "motorcycle_left",
                  "motorcycle_right", "retina", "color", "immunohistochemistry", "brick", "grass", "gravel",
                  "camera", "coins", "moon", "page", "horse", "text", "cell", "clock", "logo")


def _jitter(rng: np.random.Generator, colour, spread: float = 25.0) -> np.ndarray:
    return np.clip(np.asarray(colour, float) + rng.normal(0, spread, 3), 0, 255)


def render_scene(rng: np.random.Generator, height: int = 96, width: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """One street-like scene: sky, buildings with windows, a road in perspective, trees,
    cars, and a few void objects. Returns (image uint8 [H, W, 3], raw label uint8 [H, W])."""
    ys, xs = np.mgrid[0:height, 0:width]
    image = np.zeros((height, width, 3))
    label = np.full((height, width), SKY, np.uint8)
    horizon = int(rng.uniform(0.38, 0.55) * height)
    top, bottom = _jitter(rng, (90, 140, 210), 20), _jitter(rng, (190, 215, 240), 15)
    t = (ys / max(horizon, 1))[..., None].clip(0, 1)
    image[:] = top * (1 - t) + bottom * t
    x = 0
    while x < width:  # a row of buildings standing on the horizon
        w = int(rng.uniform(0.12, 0.3) * width)
        h = int(rng.uniform(0.15, 0.42) * height)
        region = (xs >= x) & (xs < x + w) & (ys >= horizon - h) & (ys < horizon + 2)
        wall = _jitter(rng, rng.choice([(120, 110, 100), (150, 90, 70), (100, 100, 110)]), 20)
        image[region] = wall
        windows = region & ((ys // 4) % 2 == 0) & ((xs // 3) % 3 == 1)
        image[windows] = wall * 0.45
        label[region] = BUILDING
        x += w + int(rng.integers(0, 6))
    vanish = rng.uniform(0.35, 0.65) * width
    depth = (ys - horizon) / max(height - horizon, 1)
    half = 0.04 * width + depth * rng.uniform(0.45, 0.7) * width
    below = ys >= horizon
    road = below & (np.abs(xs - vanish) < half)
    image[below] = _jitter(rng, (95, 150, 60), 15)
    label[below] = VEGETATION
    image[road] = _jitter(rng, (90, 90, 95), 10)
    label[road] = ROAD
    for _ in range(int(rng.integers(1, 4))):  # trees
        cx, cy = rng.uniform(0, width), rng.uniform(horizon - 0.25 * height, horizon)
        r = rng.uniform(0.05, 0.12) * height
        crown = (xs - cx) ** 2 + (ys - cy) ** 2 < r ** 2
        image[crown] = _jitter(rng, (40, 110, 40), 15)
        label[crown] = VEGETATION
    for _ in range(int(rng.integers(0, 4))):  # cars on the road
        cy = rng.uniform(horizon + 0.1 * (height - horizon), height - 2)
        scale = 0.3 + (cy - horizon) / max(height - horizon, 1)
        w, h = 0.22 * width * scale, 0.1 * height * scale
        cx = vanish + rng.uniform(-0.6, 0.6) * (0.04 * width + (cy - horizon) / max(height - horizon, 1) * 0.5 * width)
        body = (np.abs(xs - cx) < w / 2) & (ys > cy - h) & (ys <= cy)
        image[body] = _jitter(rng, rng.choice([(180, 30, 30), (30, 60, 170), (220, 220, 220), (30, 30, 30)]), 20)
        image[body & (ys < cy - 0.6 * h)] *= 0.6  # windows
        label[body] = CAR
    for _ in range(int(rng.integers(0, 3))):  # void clutter: unlabelled objects
        cx, cy = rng.uniform(0, width), rng.uniform(horizon, height)
        r = rng.uniform(0.02, 0.05) * height
        blob = (np.abs(xs - cx) < r) & (np.abs(ys - cy) < 2 * r)
        image[blob] = rng.uniform(0, 255, 3)
        label[blob] = VOID
    shade = rng.uniform(0.75, 1.15)
    image = image * shade + rng.normal(0, 6, image.shape)
    return np.clip(image, 0, 255).astype(np.uint8), label


def write_street_dataset(root: str | Path, splits: dict[str, int], size: tuple[int, int] = (96, 128),
                         seed: int = 0, ext: str = ".png", prefix: str | None = None) -> Path:
    """Writes ``{split}/{prefix}NNNN{ext}`` frames and ``{split}annot/{prefix}NNNN.png``
    labels for each split (prefix defaults to ``{split}_``)."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    for split, count in splits.items():
        (root / split).mkdir(parents=True, exist_ok=True)
        (root / f"{split}annot").mkdir(parents=True, exist_ok=True)
        stem = f"{split}_" if prefix is None else prefix
        for i in range(count):
            image, label = render_scene(rng, *size)
            Image.fromarray(image).save(root / split / f"{stem}{i:04d}{ext}")
            Image.fromarray(label).save(root / f"{split}annot" / f"{stem}{i:04d}.png")
    return root


def write_ood_photos(root: str | Path, max_side: int = 160) -> Path:
    """Writes scikit-image's bundled photographs (those present) as RGB JPEGs; falls back to
    procedural textures if none can be loaded."""
    from skimage import data as skdata

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    written = 0
    for name in SKIMAGE_PHOTOS:
        loader = getattr(skdata, name, None)
        if loader is None:
            continue
        try:
            array = np.asarray(loader())
        except Exception:  # noqa: BLE001 - an image that needs a download is simply not bundled
            continue
        if array.ndim != 2 and not (array.ndim == 3 and array.shape[2] in (3, 4)):
            continue
        if array.dtype != np.uint8:
            a = array.astype(float)
            array = (255 * (a - a.min()) / max(float(a.max() - a.min()), 1e-9)).astype(np.uint8)
        img = Image.fromarray(array).convert("RGB")
        img.thumbnail((max_side, max_side))
        img.save(root / f"{name}.jpg", quality=92)
        written += 1
    rng = np.random.default_rng(1)
    for i in range(max(0, 12 - written)):  # procedural fallback: coloured noise textures
        base = rng.uniform(0, 255, (8, 8, 3)).astype(np.uint8)
        Image.fromarray(base).resize((max_side, max_side), Image.BICUBIC).save(root / f"texture_{i:02d}.jpg")
    return root
