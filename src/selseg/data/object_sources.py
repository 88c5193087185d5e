"""Object cut-outs to paste into test frames: COCO instance masks, a folder of RGBA images, or
natural images cut with random shape masks."""

from __future__ import annotations

from selseg.files import read_json

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
from PIL import Image, ImageDraw

from selseg.data.errors import DatasetError
from selseg.data.image_folder import UnlabelledImageFolder
from selseg.data.image_io import list_images, open_image, read_rgb, resized

# COCO categories that are (parts of) the driving datasets' classes: never pasted as OoD
DRIVING_CATEGORIES = ("person", "bicycle", "car", "motorcycle", "bus", "train", "truck", "traffic light",
                      "stop sign")


def _crop_to_mask(rgb: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``rgb`` (or any array with the mask's leading H, W) and ``mask`` cut to the mask's bounding box."""
    ys, xs = np.nonzero(mask)
    return rgb[ys.min():ys.max() + 1, xs.min():xs.max() + 1], mask[ys.min():ys.max() + 1, xs.min():xs.max() + 1]


class RgbaCutouts:
    """Every png/webp under ``root``; the object is where alpha > 127."""

    def __init__(self, root: str | Path) -> None:
        self.files = list_images(Path(root), recursive=True, extensions=(".png", ".webp"))
        if not self.files:
            raise DatasetError(f"{root}: no png/webp cut-outs found")

    def __len__(self) -> int:
        return len(self.files)

    def describe(self, index: int) -> str:
        return str(self.files[index])

    def __getitem__(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        path = self.files[index]
        with open_image(path) as img:
            if img.mode not in ("RGBA", "LA", "PA") and "transparency" not in img.info:
                raise DatasetError(f"{path}: a cut-out needs an alpha channel, got mode {img.mode!r}")
            rgba = np.array(img.convert("RGBA"))
        mask = rgba[..., 3] > 127
        if not mask.any():
            raise DatasetError(f"{path}: the alpha channel is empty")
        return _crop_to_mask(rgba[..., :3], mask)


class CocoObjects:
    """COCO instances (pycocotools), crowd annotations and ``exclude`` categories left out.

    Args:
        annotations: ``instances_*.json``.
        images: the folder of its images.
        exclude: category names never used; None = the driving classes (those of them the
            file has). An explicit name the file does not have is an error (a typo would
            otherwise paste what was meant to be excluded).
        min_area: smallest instance area in pixels.
    """

    def __init__(self, annotations: str | Path, images: str | Path, exclude: tuple[str, ...] | None = None,
                 min_area: float = 1024) -> None:
        from pycocotools.coco import COCO

        annotations, self.images = Path(annotations), Path(images)
        if not annotations.is_file():
            raise DatasetError(f"{annotations}: COCO annotation file not found")
        if not self.images.is_dir():
            raise DatasetError(f"{self.images}: folder not found")
        data = read_json(annotations, "COCO annotation file (JSON)")
        if not isinstance(data, dict) or not {"images", "annotations", "categories"} <= set(data):
            raise DatasetError(f"{annotations}: not a COCO instances file (needs 'images', 'annotations' and "
                               "'categories')")
        self.coco = COCO()  # pycocotools' own index over the file read once here
        self.coco.dataset = data
        self.coco.createIndex()
        names = {c["name"] for c in self.coco.loadCats(self.coco.getCatIds())}
        unknown = sorted(set(exclude or ()) - names)
        exclude = DRIVING_CATEGORIES if exclude is None else tuple(exclude)
        if unknown:
            raise DatasetError(f"{annotations}: no categories named {unknown} to exclude")
        keep = [c["id"] for c in self.coco.loadCats(self.coco.getCatIds()) if c["name"] not in exclude]
        self.ann_ids = sorted(a["id"] for a in self.coco.loadAnns(self.coco.getAnnIds(catIds=keep, iscrowd=False))
                              if a["area"] >= min_area)
        if not self.ann_ids:
            raise DatasetError(f"{annotations}: no instance of area >= {min_area} outside {list(exclude)}")

    def __len__(self) -> int:
        return len(self.ann_ids)

    def describe(self, index: int) -> str:
        ann = self.coco.loadAnns(self.ann_ids[index])[0]
        return f"coco annotation {ann['id']} ({self.coco.loadCats(ann['category_id'])[0]['name']})"

    def category(self, index: int) -> str:
        ann = self.coco.loadAnns(self.ann_ids[index])[0]
        return self.coco.loadCats(ann["category_id"])[0]["name"]

    def __getitem__(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        ann = self.coco.loadAnns(self.ann_ids[index])[0]
        info = self.coco.loadImgs(ann["image_id"])[0]
        rgb = read_rgb(self.images / info["file_name"])
        mask = self.coco.annToMask(ann).astype(bool)
        if mask.shape != rgb.shape[:2]:
            raise DatasetError(f"{self.images / info['file_name']}: image is {rgb.shape[:2]}, annotation {ann['id']} "
                               f"says {mask.shape}")
        return _crop_to_mask(rgb, mask)


def random_shape_mask(rng: np.random.Generator, height: int, width: int, vertices: tuple[int, int] = (5, 12),
                      roughness: float = 0.35) -> np.ndarray:
    """bool [height, width]: a random star-shaped polygon (radii around the centre varying by
    up to ``roughness``), filling most of the box; never empty."""
    n = int(rng.integers(vertices[0], vertices[1] + 1))
    # evenly spread vertices, each jittered by up to a third of the spacing
    angles = (np.arange(n) + rng.uniform(-1 / 3, 1 / 3, n)) * 2 * np.pi / n + rng.uniform(0, 2 * np.pi)
    radii = 1.0 - rng.uniform(0, roughness, n)
    cy, cx, ry, rx = (height - 1) / 2, (width - 1) / 2, (height - 1) / 2, (width - 1) / 2
    points = [(float(cx + rx * r * np.cos(a)), float(cy + ry * r * np.sin(a))) for a, r in zip(angles, radii)]
    canvas = Image.new("L", (width, height), 0)
    ImageDraw.Draw(canvas).polygon(points, fill=255)
    mask = np.asarray(canvas) > 127
    if not mask.any():
        mask = np.zeros((height, width), bool)
        mask[height // 2, width // 2] = True
    return mask


def random_shape_window(rng: np.random.Generator, frame: tuple[int, int], height: int,
                        aspect: tuple[float, float]) -> tuple[tuple[slice, slice], np.ndarray]:
    """A random ``height``-row window of a ``frame`` (H, W) with width / height in ``aspect``,
    and a :func:`random_shape_mask` for it."""
    w = max(4, min(frame[1], round(height * rng.uniform(*aspect))))
    top, left = int(rng.integers(0, frame[0] - height + 1)), int(rng.integers(0, frame[1] - w + 1))
    return (slice(top, top + height), slice(left, left + w)), random_shape_mask(rng, height, w)


class ShapeCutouts:
    """Natural images (e.g. the held-out part of the OoD pool) cut with random shape masks:
    object ``i`` is image ``i`` (resized to at most ``size`` pixels high) under the polygon
    :func:`random_shape_mask` draws from a generator seeded by ``(seed, i)``. The paper's
    second OoD test: pasted regions whose content is OoD but whose outline says nothing.

    Args:
        images: an :class:`~selseg.data.image_folder.UnlabelledImageFolder` (no transform).
        aspect: width / height range of the shape's box.
    """

    def __init__(self, images, seed: int = 0, size: int = 160, aspect: tuple[float, float] = (0.6, 1.6)) -> None:
        self.images, self.seed, self.size, self.aspect = images, seed, size, aspect

    def __len__(self) -> int:
        return len(self.images)

    def describe(self, index: int) -> str:
        return f"shape cut-out of {self.images.files[index]}"

    def __getitem__(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        rng = np.random.default_rng((self.seed, index))
        rgb = self.images[index].permute(1, 2, 0).numpy()
        window, mask = random_shape_window(rng, rgb.shape[:2], min(self.size, rgb.shape[0]), self.aspect)
        return _crop_to_mask(np.ascontiguousarray(rgb[window]), mask)


class FrameShapeCutouts:
    """In-distribution regions with their labels: object ``i`` is a random-shape cut-out of
    frame ``i`` of ``frames`` (items with uint8 ``image`` [3, H, W] and ``seg``), drawn from a
    generator seeded by ``(seed, i)``. Pasted into other frames they are a seam control: a
    pasted region that is *not* OoD.

    Items are ``(rgb, mask, seg)`` with ``seg`` the train ids of the cut-out (IGNORE_INDEX on void).
    """

    def __init__(self, frames, seed: int = 0, size: float = 0.4, aspect: tuple[float, float] = (0.6, 1.6)) -> None:
        self.frames, self.seed, self.size, self.aspect = frames, seed, size, aspect

    def __len__(self) -> int:
        return len(self.frames)

    def describe(self, index: int) -> str:
        return f"in-distribution shape cut-out of frame {self.frames[index]['name']}"

    def __getitem__(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rng = np.random.default_rng((self.seed, index, 1))
        item = self.frames[index]
        rgb, seg = item["image"].permute(1, 2, 0).numpy(), item["seg"].numpy()
        window, mask = random_shape_window(rng, rgb.shape[:2], max(4, round(self.size * rgb.shape[0])), self.aspect)
        rgb_crop, mask_crop = _crop_to_mask(rgb[window], mask)
        seg_crop, _ = _crop_to_mask(seg[window], mask)
        return np.ascontiguousarray(rgb_crop), mask_crop, np.ascontiguousarray(seg_crop)


def resize_labels(labels: np.ndarray, height: int, width: int) -> np.ndarray:
    """Label map resized with nearest neighbours."""
    return resized(labels.astype(np.uint8), (height, width), nearest=True)


def resize_object(rgb: np.ndarray, mask: np.ndarray, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Object and mask scaled to ``height`` pixels (aspect kept)."""
    width = max(1, round(rgb.shape[1] * height / rgb.shape[0]))
    return resized(rgb, (height, width)), resized(mask.astype(np.uint8) * 255, (height, width)) > 127


@dataclass
class CocoSource:
    """COCO instances as objects: ``annotations`` (instances_*.json) and the ``images`` folder."""

    annotations: str = "???"
    images: str = "???"
    exclude: Optional[list[str]] = None  # None: the driving categories


@dataclass
class ShapeSource:
    """Shape cut-outs of the natural images in ``root``: one ``part`` of the fixed OoD split."""

    root: str = "???"
    part: str = "holdout"
    holdout_fraction: float = 0.2
    half: Optional[int] = None  # 0 / 1: one half of the part (validation and test sets cut from disjoint images)


def object_source(coco: CocoSource | None = None, shapes: ShapeSource | None = None, cutouts: str | None = None,
                  seed: int = 0):
    """The objects a pasted-OoD test set takes, from at most one source (None: the frames alone)."""
    if sum(x is not None for x in (coco, shapes, cutouts)) > 1:
        raise ValueError("one object source at most: COCO instances, shape cut-outs or RGBA cut-outs")
    if coco is not None:
        return CocoObjects(coco.annotations, coco.images, tuple(coco.exclude) if coco.exclude is not None else None)
    if shapes is not None:
        return ShapeCutouts(UnlabelledImageFolder(shapes.root, shapes.part, shapes.holdout_fraction, half=shapes.half),
                            seed=seed)
    return RgbaCutouts(cutouts) if cutouts is not None else None
