"""Training frames decoded once per run: uint8 arrays in memory-mapped files of the run folder.

Decoding a JPEG frame, mapping its label ids and resizing both to ``data.resize`` cost about
5 ms a CamVid frame on this project's CPUs, repeated for every sample of every step; in loader
worker processes that work also takes the cores the network's threads need
(docs/performance.md, "Training throughput"). :class:`CachedFrames` does the deterministic part
once, when training starts, and keeps only the random part (scale jitter, crop, flip; the OoD
images' random resized crop) per sample: the same items as without it, draw for draw.

The cache is keyed by every file's path, size and modification time, the class table's id
lookup and the deterministic transform: a changed, added or removed file builds it anew.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch.utils.data import Dataset

from selseg.data.errors import DatasetError
from selseg.data.labelled import worker_results

CACHE_VERSION = 1


def file_stamp(path: Path) -> list:
    """What the cache key knows of a file: path, size, modification time (ns)."""
    stat = Path(path).stat()
    return [str(path), stat.st_size, stat.st_mtime_ns]


def cache_key(kind: str, files: list[Path], extra) -> str:
    text = json.dumps([CACHE_VERSION, kind, extra, [file_stamp(f) for f in files]])
    return hashlib.sha256(text.encode()).hexdigest()[:20]


class DecodedArrays:
    """N items, each a tuple of uint8 arrays, in one flat file ``NAME-KEY.u8`` with the shapes
    and offsets in ``NAME-KEY.json``; opened memory-mapped (lazily, so that loader workers each
    open their own map instead of receiving a copy)."""

    def __init__(self, data_path: Path, index: dict) -> None:
        self.data_path, self.index = data_path, index
        self._data: np.memmap | None = None

    @classmethod
    def build(cls, folder: Path, name: str, key: str, items, count: int) -> "DecodedArrays":
        """Writes ``count`` items (an iterable of tuples of uint8 arrays) unless the files of
        ``key`` are there; written under temporary names and renamed, so a crash leaves no
        half-written cache and processes building the same cache do not see each other's."""
        folder.mkdir(parents=True, exist_ok=True)
        data_path, index_path = folder / f"{name}-{key}.u8", folder / f"{name}-{key}.json"
        if index_path.is_file() and data_path.is_file():
            return cls(data_path, json.loads(index_path.read_text()))
        tmp = f".tmp-{os.getpid()}"
        partial = data_path.with_name(data_path.name + tmp)
        shapes, offsets, position = [], [], 0
        try:
            # the loader that decodes draws its seed from torch's stream: a run's draws stay those
            # of a run without the cache
            with torch.random.fork_rng(devices=[]), open(partial, "wb") as out:
                for arrays in items:
                    arrays = [np.asarray(a) for a in arrays]
                    shapes.append([list(a.shape) for a in arrays])
                    offsets.append(position)
                    for a in arrays:
                        if a.dtype != np.uint8:
                            raise TypeError(f"frame cache {name}: arrays must be uint8, got {a.dtype}")
                        out.write(np.ascontiguousarray(a).tobytes())
                        position += a.size
            if len(shapes) != count:
                raise RuntimeError(f"frame cache {name}: {len(shapes)} items written, {count} expected")
        except BaseException:
            partial.unlink(missing_ok=True)
            raise
        index = {"key": key, "count": count, "shapes": shapes, "offsets": offsets, "bytes": position}
        Path(str(index_path) + tmp).write_text(json.dumps(index))
        os.replace(partial, data_path)
        os.replace(str(index_path) + tmp, index_path)
        return cls(data_path, index)

    def __len__(self) -> int:
        return self.index["count"]

    def __getitem__(self, i: int) -> tuple[np.ndarray, ...]:
        if self._data is None:
            self._data = np.memmap(self.data_path, dtype=np.uint8, mode="r", shape=(max(1, self.index["bytes"]),))
        position, out = self.index["offsets"][i], []
        for shape in self.index["shapes"][i]:
            size = int(np.prod(shape))
            out.append(self._data[position: position + size].reshape(shape))
            position += size
        return tuple(out)

    def __getstate__(self) -> dict:  # workers map the file themselves
        return {**self.__dict__, "_data": None}


class _Decoded(Dataset):
    """The items of ``dataset`` as tuples of uint8 numpy arrays (for :func:`worker_results`)."""

    def __init__(self, dataset: Dataset, arrays: Callable) -> None:
        self.dataset, self.arrays = dataset, arrays

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i: int):
        try:
            return self.arrays(self.dataset[i])
        except DatasetError as err:  # returned: raised in the main process with its own message
            return err


def _labelled_arrays(item: dict) -> tuple[np.ndarray, np.ndarray]:
    return item["image"].numpy(), item["seg"].numpy()


def _image_arrays(image: torch.Tensor) -> tuple[np.ndarray]:
    return (image.numpy(),)


class CachedFrames(Dataset):
    """The items of a labelled dataset whose transform is deterministic (its resize), decoded
    once into ``folder``, with ``transform`` (the random part: scale jitter, crop, flip)
    applied per item: ``{"image", "seg", "name"}`` as the dataset gives them.

    ``num_workers`` processes decode the frames when the cache is built."""

    def __init__(self, dataset, transform, folder: str | Path, resize, num_workers: int = 0) -> None:
        self.transform = transform
        self.names = [dataset.name_of(p) for p in dataset.pairs]
        files = [f for p in dataset.pairs for f in (p.image, p.label)]
        extra = [type(dataset).__name__, dataset.class_table.name, hashlib.sha256(dataset._lookup.tobytes()).hexdigest(),
                 None if resize is None else list(resize)]
        key = cache_key("labelled", files, extra)
        self.arrays = DecodedArrays.build(Path(folder), "frames", key,
                                          worker_results(_Decoded(dataset, _labelled_arrays), num_workers),
                                          len(dataset))

    def __len__(self) -> int:
        return len(self.arrays)

    def __getitem__(self, index: int) -> dict:
        image, seg = (torch.from_numpy(np.array(a)) for a in self.arrays[index])
        if self.transform is not None:
            image, seg = self.transform(image, seg)
        return {"image": image, "seg": seg, "name": self.names[index]}


class CachedImages(Dataset):
    """The decoded images of an :class:`~selseg.data.image_folder.UnlabelledImageFolder` (its
    transform set aside) in ``folder``, with ``transform`` applied per item."""

    def __init__(self, images, folder: str | Path, num_workers: int = 0) -> None:
        self.transform = images.transform
        plain = copy.copy(images)
        plain.transform = None
        key = cache_key("images", list(images.files), [])
        self.arrays = DecodedArrays.build(Path(folder), "images", key,
                                          worker_results(_Decoded(plain, _image_arrays), num_workers), len(plain))

    def __len__(self) -> int:
        return len(self.arrays)

    def __getitem__(self, index: int) -> torch.Tensor:
        image = torch.from_numpy(np.array(self.arrays[index][0]))
        return image if self.transform is None else self.transform(image)
