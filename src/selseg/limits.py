"""The one limit on a frame's size, for every frame selseg decodes or runs a network at.

A valid PNG of half a megabyte can hold 13000 x 13000 pixels (500 MB decoded, tens of GB of
activations), and a header can claim 60000 x 60000: every reader checks a frame's size from its
header (or a bag message's fields, a video stream's parameters) before decoding it, and every
size option before any work, against :func:`max_pixels`: 16.8 MPixel (4096 x 4096, 8x a
Cityscapes frame) unless the environment's ``SELSEG_MAX_PIXELS`` moves it.
"""

from __future__ import annotations

import os

from selseg.errors import ArgumentError

MAX_PIXELS = 4096 * 4096  # 16.8 MPixel: 8x a Cityscapes frame; SELSEG_MAX_PIXELS moves it
LIMIT_VARIABLE = "SELSEG_MAX_PIXELS"


def max_pixels() -> int:
    """The largest frame (H x W) selseg decodes or runs a network at: :data:`MAX_PIXELS`, or
    the environment's ``SELSEG_MAX_PIXELS``."""
    value = os.environ.get(LIMIT_VARIABLE)
    if value is None:
        return MAX_PIXELS
    if not (value.isascii() and value.isdigit()) or int(value) < 1:
        raise ArgumentError(f"{LIMIT_VARIABLE}={value!r} must be a whole number of pixels >= 1")
    return int(value)


def oversize(height: int, width: int) -> str | None:
    """Why a frame of ``height`` x ``width`` is refused (above :func:`max_pixels`), or None."""
    limit = max_pixels()
    if height * width <= limit:
        return None
    return (f"{height}x{width} is {height * width / 1e6:.1f} MPixel, above the {limit / 1e6:.1f} MPixel selseg "
            f"decodes (set {LIMIT_VARIABLE} to a number of pixels to go past it)")
