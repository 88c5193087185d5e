"""An unlabelled image folder: the OoD dataset (ImageNet, or any folder of natural images)."""

from __future__ import annotations

import zlib
from pathlib import Path

import torch
from torch.utils.data import Dataset

from selseg.data.errors import DatasetError
from selseg.data.image_io import image_size, list_images, read_rgb

OOD_EXTENSIONS = (".jpg", ".jpeg", ".png", ".webp")


def holdout_part(relative_path: str, holdout_fraction: float) -> bool:
    """The fixed split rule of the OoD pool: a file is held out when the CRC32 of its path
    relative to the folder root, modulo 10000, falls below ``holdout_fraction x 10000``.
    Independent of file order, of the machine, and stable when files are added."""
    return zlib.crc32(relative_path.encode()) % 10000 < round(holdout_fraction * 10000)


def half_of(relative_path: str) -> int:
    """A second fixed rule, independent of :func:`holdout_part`: 0 or 1 by the CRC32 of
    ``"half:" + path``. Splits a held-out part into a validation and a test half."""
    return zlib.crc32(("half:" + relative_path).encode()) % 2


class UnlabelledImageFolder(Dataset):
    """Every jpg/png/webp under ``root`` (recursive), labels ignored.

    Args:
        root: folder of images (nested folders such as ImageNet's ``n01440764/`` are fine).
        part: ``all``, ``train`` or ``holdout`` (see :func:`holdout_part`).
        holdout_fraction: share of files in the held-out part.
        transform: callable on a uint8 [3, H, W] tensor.
        half: only the files of this half (0 or 1) of the part, e.g. validation / test.

    Items are uint8 [3, H, W] RGB tensors after ``transform``.
    """

    def __init__(self, root: str | Path, part: str = "all", holdout_fraction: float = 0.2, transform=None,
                 half: int | None = None) -> None:
        if part not in ("all", "train", "holdout"):
            raise ValueError(f"part must be 'all', 'train' or 'holdout', got {part!r}")
        self.root = Path(root)
        files = list_images(self.root, recursive=True, extensions=OOD_EXTENSIONS)
        if part != "all":
            want_holdout = part == "holdout"
            files = [f for f in files
                     if holdout_part(f.relative_to(self.root).as_posix(), holdout_fraction) == want_holdout]
        if half is not None:  # one half of the part, by :func:`half_of`
            files = [f for f in files if half_of(f.relative_to(self.root).as_posix()) == half]
        if not files:
            raise DatasetError(f"{self.root}: no {'/'.join(e[1:] for e in OOD_EXTENSIONS)} images "
                               f"found (part {part!r}{'' if half is None else f', half {half}'})")
        self.files = files
        self.transform = transform

    def __len__(self) -> int:
        return len(self.files)

    def verify(self, level: str = "header") -> None:
        """Opens every file's header (``header``) or decodes every file (``full``), so an
        unreadable file fails before training; ``none`` skips the check."""
        if level == "none":
            return
        for path in self.files:
            image_size(path, level)

    def __getitem__(self, index: int) -> torch.Tensor:
        image = torch.from_numpy(read_rgb(self.files[index])).permute(2, 0, 1).contiguous()
        return image if self.transform is None else self.transform(image)
