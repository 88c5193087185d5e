"""``selseg data check``: validate a dataset on disk and summarise it (counts, pairs, frame
sizes, label-id histogram), so a wrong path or a wrong layout shows in seconds.

Every check is the one training runs (the same readers), so a dataset that passes here
loads in training."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
from torch.utils.data import Dataset

from selseg.data.errors import DatasetError
from selseg.data.formats import LABELLED_FORMATS, format_class, format_class_table, labelled_dataset
from selseg.data.image_io import image_size
from selseg.data.labelled import size_histogram, worker_results

FORMATS = (*LABELLED_FORMATS, "images", "coco")


class _Sizes(Dataset):
    def __init__(self, paths: list[Path], verify: str) -> None:
        self.paths, self.verify = paths, verify

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, index: int) -> tuple[int, int] | DatasetError:
        try:
            return image_size(self.paths[index], self.verify)
        except DatasetError as err:
            return err


def frame_sizes(paths: list[Path], verify: str = "header", num_workers: int = 0) -> dict[str, int]:
    """``"HxW"`` -> number of files, most common first, read from the headers
    (``verify="full"``: every file decoded)."""
    return size_histogram(worker_results(_Sizes(paths, verify), num_workers))


def check_labelled_split(fmt: str, root: str | Path, split: str, class_table: str | None = None,
                         verify: str = "header", num_workers: int = 0) -> dict:
    """One split: pairs found, every pair validated, sizes and the raw-id histogram."""
    ds = labelled_dataset(fmt, root, split, class_table)
    raw, sizes = ds.scan_raw(verify, num_workers)  # image headers read once, for the check and the sizes
    table = ds.class_table
    names = {raw_id: name for raw_id, name in zip(table.raw_ids, table.class_names)}
    names.update({v: "void" for v in table.void_ids})
    total = int(raw.sum())
    ids = {int(i): {"name": names[int(i)], "pixels": int(raw[i]), "share": float(raw[i] / total)}
           for i in np.flatnonzero(raw)}
    absent = [n for r, n in zip(table.raw_ids, table.class_names) if raw[r] == 0]
    return {"split": split, "pairs": len(ds), "sizes": sizes,
            "ids": ids, "classes_absent": absent, "void_share": float(sum(raw[v] for v in table.void_ids) / total)}


def check_images(root: str | Path, verify: str = "header", num_workers: int = 0, holdout_fraction: float = 0.2) -> dict:
    """An unlabelled image folder (ImageNet's ``train/``, any folder of natural images), with
    the sizes of its training and held-out parts under the fixed split rule."""
    from selseg.data.image_folder import UnlabelledImageFolder, holdout_part

    ds = UnlabelledImageFolder(root)
    suffixes = Counter(p.suffix for p in ds.files)
    held = sum(holdout_part(p.relative_to(ds.root).as_posix(), holdout_fraction) for p in ds.files)
    return {"images": len(ds), "folders": len({p.parent for p in ds.files}), "extensions": dict(suffixes),
            f"parts (holdout_fraction {holdout_fraction})": {"train": len(ds) - held, "holdout": held},
            "sizes": frame_sizes(ds.files, verify, num_workers)}


def check_coco(annotations: str | Path, images: str | Path | None = None, verify: str = "header",
               num_workers: int = 0) -> dict:
    """A COCO instances file and its image folder (default: ``ROOT/SPLIT`` beside
    ``ROOT/annotations/instances_SPLIT.json``): every referenced image must exist."""
    from selseg.data.object_sources import DRIVING_CATEGORIES, CocoObjects

    annotations = Path(annotations)
    if images is None:
        images = annotations.parent.parent / annotations.stem.removeprefix("instances_")
        if not images.is_dir():
            raise DatasetError(f"{annotations}: no image folder given (--images) and none where COCO keeps it "
                               f"beside the annotations ({images}); pass --images DIR")
    objects = CocoObjects(annotations, images)
    coco = objects.coco
    files = [Path(images) / im["file_name"] for im in coco.loadImgs(coco.getImgIds())]
    missing = [f for f in files if not f.is_file()]
    if missing:
        raise DatasetError(f"{annotations} names {len(missing)} images missing from {images}, e.g. {missing[0]}")
    frame_sizes(files, verify, num_workers)
    names = {c["name"] for c in coco.loadCats(coco.getCatIds())}
    return {"images": len(files), "annotations": len(coco.getAnnIds()), "categories": len(names),
            "excluded_driving_categories": sorted(names & set(DRIVING_CATEGORIES)), "pasteable_instances": len(objects)}


def check_dataset(path: str | Path, fmt: str, splits: list[str] | None = None, class_table: str | None = None,
                  verify: str = "header", num_workers: int = 0, images: str | Path | None = None) -> dict:
    """The summary of ``path`` read as ``fmt``; a split that fails carries its error."""
    if fmt not in FORMATS:
        raise DatasetError(f"unknown dataset format {fmt!r}; known: {list(FORMATS)}")
    if fmt == "images":
        return {"format": fmt, "path": str(path), "summary": check_images(path, verify, num_workers)}
    if fmt == "coco":
        return {"format": fmt, "path": str(path), "summary": check_coco(path, images, verify, num_workers)}
    table = format_class_table(fmt, class_table)
    out = {"format": fmt, "path": str(path), "class_table": table.name, "num_classes": table.num_classes, "splits": {}}
    for split in splits or format_class(fmt).splits:
        try:
            out["splits"][split] = check_labelled_split(fmt, path, split, class_table, verify, num_workers)
        except DatasetError as err:
            out["splits"][split] = {"split": split, "error": str(err)}
    return out


def _sizes_text(sizes: dict[str, int]) -> str:
    return ", ".join(f"{s} ({n})" for s, n in list(sizes.items())[:4]) + (" ..." if len(sizes) > 4 else "")


def format_report(report: dict) -> str:
    """The summary as text for the terminal."""
    head = f"{report['path']} as {report['format']}"
    if "summary" in report:
        s = report["summary"]
        lines = [head] + [f"  {k}: {_sizes_text(v) if k == 'sizes' else v}" for k, v in s.items()]
        return "\n".join(lines)
    lines = [f"{head} (class table {report['class_table']}, {report['num_classes']} classes)"]
    for split, s in report["splits"].items():
        if "error" in s:
            lines.append(f"  {split}: ERROR {s['error']}")
            continue
        lines.append(f"  {split}: {s['pairs']} pairs; sizes {_sizes_text(s['sizes'])}; void {s['void_share']:.1%}")
        ids = sorted(s["ids"].items(), key=lambda kv: -kv[1]["pixels"])
        lines.append("    ids: " + ", ".join(f"{i} {v['name']} {v['share']:.1%}" for i, v in ids))
        if s["classes_absent"]:
            lines.append(f"    classes never labelled: {s['classes_absent']}")
    return "\n".join(lines)


def has_errors(report: dict) -> bool:
    return any("error" in s for s in report.get("splits", {}).values())
