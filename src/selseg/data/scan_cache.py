"""Dataset scans recorded once per run: the raw-id pixel counts and frame sizes of each split
(every label map read and checked), keyed by the split's listing (paths, sizes and modification
times of every file, class table, verification mode). Under DDP the ranks that Lightning starts
after rank 0 has scanned read the scans rank 0 wrote into the run folder instead of reading
every label map again; a resumed run does the same. A changed, added or removed file changes
the key, and the split is scanned (and checked) again."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from selseg.files import atomic_write_text

SCANS_FILE = "dataset_scans.json"


def listing_key(dataset, verify: str) -> str:
    """sha256 of what a scan of ``dataset`` (a LabelledDataset) depends on."""
    h = hashlib.sha256()
    h.update(f"{dataset.class_table.name}|{sorted(dataset.class_table.raw_ids)}|{verify}\n".encode())
    for pair in dataset.pairs:
        for path in (pair.image, pair.label):
            st = path.stat()
            h.update(f"{path.resolve()}|{st.st_size}|{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


class ScanRecords:
    """Scans by key, read from a run folder's ``dataset_scans.json`` (when there is one) and
    written there by rank 0 once the run folder is claimed."""

    def __init__(self, path: str | Path | None = None) -> None:
        self.known: dict[str, dict] = {}
        self.used: dict[str, dict] = {}
        self.hits = 0
        if path is not None and Path(path).is_file():
            try:
                known = json.loads(Path(path).read_text())
            except json.JSONDecodeError:
                known = None
            # a damaged record is not trusted: every split it lacks in good form is scanned again
            self.known = {k: v for k, v in known.items() if isinstance(v, dict) and {"raw", "frame_sizes"} <= set(v)
                          and isinstance(v["raw"], list) and len(v["raw"]) == 256} if isinstance(known, dict) else {}

    def scan(self, dataset, verify: str, num_workers: int) -> tuple[np.ndarray, dict[str, int]]:
        """(raw counts [256], frame sizes) of ``dataset``: recorded, or scanned now."""
        key = listing_key(dataset, verify)
        record = self.known.get(key)
        if record is not None:
            self.hits += 1
            raw, sizes = np.asarray(record["raw"], dtype=np.int64), dict(record["frame_sizes"])
        else:
            raw, sizes = dataset.scan_raw(verify, num_workers)
        self.used[key] = {"split": f"{dataset.root}/{dataset.split}", "raw": raw.tolist(), "frame_sizes": sizes}
        return raw, sizes

    def write(self, run_dir: str | Path) -> Path:
        return atomic_write_text(Path(run_dir) / SCANS_FILE, json.dumps(self.used))
