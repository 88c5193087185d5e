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

EXPORT_FORMATS = ("smiyc", "fishyscapes")


def smiyc_path(out: Path, method: str, dataset: str, frame: str) -> Path:
    return Path(out) / "anomaly_p" / method / dataset / f"{frame}.hdf5"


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
    out.mkdir(parents=True, exist_ok=True)
    paths = out / f"{frame}_anomaly.npy", out / f"{frame}_segmentation.npy"
    for path, array in zip(paths, (np.asarray(score, dtype=np.float32), np.asarray(classes, dtype=np.int64))):
        with atomic_output(path) as tmp, open(tmp, "wb") as f:
            np.save(f, array)
    return paths
