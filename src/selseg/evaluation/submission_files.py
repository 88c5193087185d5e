"""The files the benchmarks' own evaluators take.

- SegmentMeIfYouCan (``road-anomaly-benchmark``'s ``evaluation.py`` / ``paths.py``): one HDF5
  file per frame, ``DIR_OUTPUTS/anomaly_p/METHOD/DATASET/FRAME.hdf5``, holding one dataset
  ``value``: the anomaly score (higher = more anomalous) at the frame's resolution, float16,
  gzip level 9. ``DATASET`` is the split's persistence name (``AnomalyTrack-all`` for the
  AnomalyTrack validation frames, ``ObstacleTrack-all``, ``LostAndFound-test``).
- Fishyscapes (its ``submission.md``): per input ``DDDD_*.png``, ``DDDD_anomaly.npy`` (the
  per-pixel score at input resolution) and ``DDDD_segmentation.npy`` (integer classes).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from selseg.files import atomic_output
from selseg.output_names import check_name, check_relative, confined_path

EXPORT_FORMATS = ("smiyc", "fishyscapes")


def smiyc_path(out: Path, method: str, dataset: str, frame: str) -> Path:
    """``out/anomaly_p/METHOD/DATASET/FRAME.hdf5``; a method or frame name that would lead out
    of ``out`` is an :class:`~selseg.errors.ArgumentError`."""
    check_name(method, "method"), check_name(dataset, "dataset"), check_relative(frame, "frame name")
    return confined_path(out, f"anomaly_p/{method}/{dataset}/{frame}.hdf5", "frame name")


def write_smiyc(out: Path, method: str, dataset: str, frame: str, score: np.ndarray) -> Path:
    import h5py

    path = smiyc_path(out, method, dataset, frame)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp, h5py.File(tmp, "w") as f:
        f.create_dataset("value", data=np.asarray(score, dtype=np.float16), compression=9)
    return path


def read_smiyc(path: Path) -> np.ndarray:
    import h5py

    with h5py.File(path, "r") as f:
        return np.squeeze(f["value"][()])


def write_fishyscapes(out: Path, frame: str, score: np.ndarray, classes: np.ndarray) -> tuple[Path, Path]:
    out = Path(out)
    paths = (confined_path(out, f"{frame}_anomaly.npy", "frame name"),
             confined_path(out, f"{frame}_segmentation.npy", "frame name"))
    paths[0].parent.mkdir(parents=True, exist_ok=True)
    for path, array in zip(paths, (np.asarray(score, dtype=np.float32), np.asarray(classes, dtype=np.int64))):
        with atomic_output(path) as tmp, open(tmp, "wb") as f:
            np.save(f, array)
    return paths
