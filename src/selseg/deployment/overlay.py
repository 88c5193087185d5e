"""What a person looks at: a frame with its segmentation blended in and the rejected region in
magenta, the score as a heat map, and both side by side (the panel of an overlay video)."""

from __future__ import annotations

import numpy as np

from selseg.data.class_table import ClassTable

REJECTED_COLOUR = np.array([255, 0, 255], dtype=np.float32)  # magenta: no class of any palette we ship


def heat(score: np.ndarray, threshold: float | None = None) -> np.ndarray:
    """[H, W] score in [0, 1] -> [H, W, 3] uint8 (matplotlib's magma: dark = keep, bright =
    reject). With a ``threshold`` the scale is stretched piecewise linearly so that the
    threshold sits in the middle of the colour map ([0, t] -> [0, 0.5], [t, 1] -> [0.5, 1]):
    a decoder whose scores all lie near 0 still shows which side of the threshold a pixel is."""
    import matplotlib

    s = np.clip(score, 0, 1)
    if threshold is not None and 0 < threshold < 1:
        s = np.where(s < threshold, 0.5 * s / threshold, 0.5 + 0.5 * (s - threshold) / (1 - threshold))
    return (matplotlib.colormaps["magma"](s)[..., :3] * 255).astype(np.uint8)


def overlay(image: np.ndarray, ids: np.ndarray, table: ClassTable, rejected: np.ndarray | None = None) -> np.ndarray:
    """Half image, half palette colour of ``ids``; pixels of ``rejected`` 40% image, 60% magenta."""
    image = image.astype(np.float32)
    out = 0.5 * image + 0.5 * table.colorize(ids)
    if rejected is not None:
        out[rejected] = 0.4 * image[rejected] + 0.6 * REJECTED_COLOUR
    return out.astype(np.uint8)


def panel(image: np.ndarray, ids: np.ndarray, score: np.ndarray, table: ClassTable,
          rejected: np.ndarray | None = None, threshold: float | None = None) -> np.ndarray:
    """[H, 2W, 3]: :func:`overlay` | :func:`heat` of the score (the threshold mid-scale)."""
    return np.concatenate([overlay(image, ids, table, rejected), heat(score, threshold)], axis=1)
