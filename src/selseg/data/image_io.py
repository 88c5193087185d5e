"""Reading images and label maps, with errors that name the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from selseg.data.errors import DatasetError
from selseg.limits import LIMIT_VARIABLE, max_pixels, oversize

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".webp", ".bmp", ".tif", ".tiff")
# 8-bit modes that convert to RGB without loss of meaning (alpha is dropped, grey replicated).
_RGB_CONVERTIBLE = {"RGB", "RGBA", "L", "LA", "P", "PA", "CMYK", "YCbCr", "RGBX"}
_LABEL_MODES = {"L", "P"}


def open_image(path: Path) -> Image.Image:
    """PIL image at ``path`` (lazy; header only), or a DatasetError naming the file: one that
    cannot be read, or whose header claims more pixels than :func:`selseg.limits.max_pixels`
    (checked before anything is decoded)."""
    try:
        img = Image.open(path)
    except FileNotFoundError:
        raise DatasetError(f"{path}: file not found") from None
    except Image.DecompressionBombError as err:  # PIL's own guard, far above ours: its numbers
        raise DatasetError(f"{path}: too large to decode ({err}); selseg decodes frames of at most "
                           f"{max_pixels() / 1e6:.1f} MPixel ({LIMIT_VARIABLE} moves the limit)") from None
    except (UnidentifiedImageError, OSError) as err:
        raise DatasetError(f"{path}: unreadable image ({err})") from None
    problem = oversize(img.height, img.width)
    if problem is not None:
        img.close()
        raise DatasetError(f"{path}: too large to decode: {problem}")
    return img


VERIFY_LEVELS = ("none", "header", "full")


def image_size(path: Path, verify: str = "header") -> tuple[int, int]:
    """(height, width) of the image at ``path``, from its header; ``verify="full"`` also
    decodes the whole file, so a truncated or corrupt body fails here."""
    with open_image(path) as img:
        if verify == "full":
            try:
                img.load()
            except OSError as err:
                raise DatasetError(f"{path}: truncated or corrupt image ({err})") from None
        return img.height, img.width


def read_rgb(path: Path) -> np.ndarray:
    """[H, W, 3] uint8 RGB. Grey, palette and RGBA images are converted (alpha dropped);
    16-bit and float images are refused rather than silently rescaled."""
    with open_image(path) as img:
        if img.mode not in _RGB_CONVERTIBLE:
            raise DatasetError(f"{path}: image mode {img.mode!r} is not 8-bit; convert it to 8-bit RGB")
        try:
            return np.array(img.convert("RGB"))
        except OSError as err:
            raise DatasetError(f"{path}: truncated or corrupt image ({err})") from None


def open_image_bytes(data: bytes, where: str) -> np.ndarray:
    """[H, W, 3] uint8 RGB of an encoded image held in memory (a bag's CompressedImage);
    ``where`` names it in the DatasetError of an unreadable or non-8-bit image."""
    import io

    try:
        with Image.open(io.BytesIO(data)) as img:
            problem = oversize(img.height, img.width)
            if problem is not None:
                raise DatasetError(f"{where}: too large to decode: {problem}")
            if img.mode not in _RGB_CONVERTIBLE:
                raise DatasetError(f"{where}: image mode {img.mode!r} is not 8-bit")
            return np.array(img.convert("RGB"))
    except (UnidentifiedImageError, OSError, Image.DecompressionBombError) as err:
        raise DatasetError(f"{where}: unreadable image ({err})") from None


def read_label(path: Path) -> np.ndarray:
    """[H, W] uint8 label map from a single-channel (L or P) PNG."""
    with open_image(path) as img:
        if img.mode not in _LABEL_MODES:
            raise DatasetError(f"{path}: label maps must be single-channel 8-bit (mode L or P), got {img.mode!r}")
        try:
            return np.array(img)
        except OSError as err:
            raise DatasetError(f"{path}: truncated or corrupt label map ({err})") from None


def list_images(root: Path, recursive: bool = False, extensions: tuple[str, ...] = IMAGE_EXTENSIONS) -> list[Path]:
    """Sorted image files under ``root`` (extension matched case-insensitively)."""
    if not root.is_dir():
        raise DatasetError(f"{root}: folder not found")
    pattern = "**/*" if recursive else "*"
    return sorted(p for p in root.glob(pattern) if p.is_file() and p.suffix.lower() in extensions)


def resized(array: np.ndarray, size: tuple[int, int], nearest: bool = False) -> np.ndarray:
    """``array`` (an H x W x 3 uint8 frame, or an H x W uint8 / float32 map) at ``size`` (H, W):
    bilinear, or nearest neighbour for label maps; the array itself when it has that size."""
    h, w = size
    if array.shape[:2] == (h, w):
        return array
    return np.asarray(Image.fromarray(array).resize((w, h), Image.NEAREST if nearest else Image.BILINEAR))
