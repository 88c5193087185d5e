"""Building labelled test folders: OoD objects pasted into in-distribution frames."""

from __future__ import annotations

from numbers import Integral
from pathlib import Path

from selseg.api.arguments import ArgumentError, check_fraction, check_label_ids, check_non_negative, check_positive
from selseg.conventions import IGNORE_INDEX, OOD_LABEL
from selseg.data.formats import format_class_table, labelled_dataset
from selseg.data.object_sources import CocoSource, ShapeSource, object_source
from selseg.evaluation.ood_testset import make_ood_testset as paste_into_frames
from selseg.progress import ProgressCallback


def make_ood_testset(in_dist: str | Path, *, out: str | Path, format: str = "segnet", class_table: str | None = None,
                     split: str = "test", coco: CocoSource | None = None, shapes: ShapeSource | None = None,
                     cutouts: str | Path | None = None, seed: int = 0, objects: tuple[int, int] = (1, 2),
                     height: tuple[float, float] = (0.15, 0.4), ood_id: int = OOD_LABEL, ignore_id: int = IGNORE_INDEX,
                     limit: int | None = None, in_dist_pastes: float = 0.0,
                     progress: ProgressCallback | None = None) -> Path:
    """Writes ``out/images``, ``out/labels`` (train ids, ``ood_id`` on pasted objects,
    ``ignore_id`` on void) and ``out/manifest.json`` from the ``split`` of the dataset at
    ``in_dist`` (in its ``format``), pasting ``objects`` (min, max) objects per frame from one
    source: COCO instances (``coco``), shape cut-outs of natural images (``shapes``) or RGBA
    cut-outs (``cutouts``); with ``objects=(0, 0)`` and no source, the frames and labels alone.
    ``in_dist_pastes``: this share of the pastes are shape cut-outs of other frames of the
    split, keeping their labels (a control for detectors of seams)."""
    if (len(objects) != 2 or not all(isinstance(n, Integral) and not isinstance(n, bool) for n in objects)
            or not 0 <= objects[0] <= objects[1]):
        raise ArgumentError(f"objects={list(objects)} must be two counts, 0 <= min <= max")
    sources = sum(x is not None for x in (coco, shapes, cutouts))
    if sources > 1 or (sources == 0 and objects[1] > 0):
        raise ArgumentError("give one of coco, shapes, cutouts (or objects=(0, 0): the frames and labels alone, "
                            "e.g. WildDash for the coverage task)")
    if len(height) != 2 or not 0 < height[0] <= height[1] <= 1:
        raise ArgumentError(f"height={list(height)} must be fractions of the frame height, 0 < min <= max <= 1")
    check_fraction(in_dist_pastes, "in_dist_pastes")
    check_non_negative(seed, "seed")
    if limit is not None:
        check_positive(limit, "limit")
    if shapes is not None:
        check_fraction(shapes.holdout_fraction, "shapes.holdout_fraction", zero=False, one=False)
        if shapes.half not in (None, 0, 1):
            raise ArgumentError(f"shapes.half={shapes.half!r} must be None, 0 or 1")
    check_label_ids(ood_id, ignore_id)
    table = format_class_table(format, class_table)
    check_label_ids(ood_id, ignore_id, table.num_classes)
    frames = labelled_dataset(format, in_dist, split, table.name)
    frames.scan()
    source = object_source(coco, shapes, str(cutouts) if cutouts is not None else None, seed=seed)
    return paste_into_frames(frames, source, out, seed, tuple(objects), tuple(height), ood_id, ignore_id, limit,
                             in_dist_pastes, progress=progress)
