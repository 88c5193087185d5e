"""Building labelled test folders: OoD objects pasted into in-distribution frames, and frames
under distribution shifts."""

from __future__ import annotations

from numbers import Integral
from pathlib import Path

from selseg.api.paths import (check_fresh_output_folder, check_input_file, check_input_folder, check_output_file,
                               clear_output_folder)
from selseg.api.arguments import (ArgumentError, check_fraction, check_label_ids, check_non_negative,
                                  check_non_negative_real, check_positive, check_resize)
from selseg.conventions import IGNORE_INDEX, OOD_LABEL
from selseg.data.class_table import get_class_table
from selseg.data.formats import format_class_table, labelled_dataset
from selseg.data.labelled import PARTS
from selseg.data.object_sources import CocoSource, ShapeSource, object_source
from selseg.evaluation.corruptions import SEVERITIES, resolve_corruptions
from selseg.evaluation.ood_testset import make_ood_testset as paste_into_frames
from selseg.evaluation.shifted_testset import DatasetFrames, FolderFrames
from selseg.evaluation.shifted_testset import make_shifted_testset as shift_frames
from selseg.evaluation.shifted_testset import preview_corruptions as draw_preview
from selseg.progress import ProgressCallback


def make_ood_testset(in_dist: str | Path, *, out: str | Path, format: str = "segnet", class_table: str | None = None,
                     split: str = "test", coco: CocoSource | None = None, shapes: ShapeSource | None = None,
                     cutouts: str | Path | None = None, seed: int = 0, objects: tuple[int, int] = (1, 2),
                     height: tuple[float, float] = (0.15, 0.4), ood_id: int = OOD_LABEL, ignore_id: int = IGNORE_INDEX,
                     limit: int | None = None, in_dist_pastes: float = 0.0, feather: float = 0.0,
                     part: str | None = None, overwrite: bool = False, progress: ProgressCallback | None = None) -> Path:
    """Writes ``out/images``, ``out/labels`` (train ids, ``ood_id`` on pasted objects,
    ``ignore_id`` on void) and ``out/manifest.json`` from the ``split`` of the dataset at
    ``in_dist`` (in its ``format``), pasting ``objects`` (min, max) objects per frame from one
    source: COCO instances (``coco``), shape cut-outs of natural images (``shapes``) or RGBA
    cut-outs (``cutouts``); with ``objects=(0, 0)`` and no source, the frames and labels alone.
    ``in_dist_pastes``: this share of the pastes are shape cut-outs of other frames of the
    split, keeping their labels (a control for detectors of seams). ``feather`` > 0: soft-edged
    pastes, the mask blurred by a Gaussian of that sigma in pixels is the opacity and the labels
    follow its 0.5 level (no seam to detect). ``part`` (``val`` or ``test``): only that fixed
    part of the split (:meth:`~selseg.data.labelled.LabelledDataset.part`: whole sequences on one
    side), for a domain of which one labelled split is at hand. An ``out`` that holds files is
    refused unless ``overwrite``."""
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
    check_non_negative_real(feather, "feather")
    if feather > 0 and in_dist_pastes > 0:
        raise ArgumentError("feather and in_dist_pastes cannot be combined (the seam control pastes hard-edged "
                            "frame cut-outs)")
    check_non_negative(seed, "seed")
    if limit is not None:
        check_positive(limit, "limit")
    if shapes is not None:
        check_fraction(shapes.holdout_fraction, "shapes.holdout_fraction", zero=False, one=False)
        if shapes.half not in (None, 0, 1):
            raise ArgumentError(f"shapes.half={shapes.half!r} must be None, 0 or 1")
    check_label_ids(ood_id, ignore_id)
    check_input_folder(in_dist, "in_dist")
    check_fresh_output_folder(out, overwrite=overwrite, inputs=(in_dist, cutouts, shapes.root if shapes else None,
                                                                  *((coco.annotations, coco.images) if coco else ())))
    table = format_class_table(format, class_table)
    check_label_ids(ood_id, ignore_id, table.num_classes)
    frames = labelled_dataset(format, in_dist, split, table.name)
    if part is not None:
        if part not in PARTS:
            raise ArgumentError(f"part={part!r} must be one of {list(PARTS)} (or None: the whole split)")
        frames = frames.part(part)
    frames.scan()
    source = object_source(coco, shapes, str(cutouts) if cutouts is not None else None, seed=seed)
    clear_output_folder(out)  # empty unless overwrite: the new build only
    return paste_into_frames(frames, source, out, seed, tuple(objects), tuple(height), ood_id, ignore_id, limit,
                             in_dist_pastes, feather, progress=progress)


def _checked_shifts(corruptions, severities, distinct: bool) -> list[str]:
    """The corruption names ``corruptions`` (names, families, ``all``) stand for, after checking
    them and ``severities`` (values of 1-5; ``distinct``: each once)."""
    try:
        names = resolve_corruptions(corruptions)
    except ValueError as err:
        raise ArgumentError(f"corruptions: {err}") from None
    bad = [s for s in severities if isinstance(s, bool) or s not in SEVERITIES]
    if bad or not severities or (distinct and len(set(severities)) != len(severities)):
        raise ArgumentError(f"severities={list(severities)} must be {'distinct ' if distinct else ''}values of "
                            f"{list(SEVERITIES)}")
    return names


def make_shifted_testset(*, out: str | Path, images: str | Path | None = None, labels: str | Path | None = None,
                         in_dist: str | Path | None = None, format: str = "segnet", class_table: str | None = None,
                         split: str = "test", corruptions: tuple[str, ...] = ("all",),
                         severities: tuple[int, ...] = SEVERITIES, copies: int | None = None, seed: int = 0,
                         resize: tuple[int, int] | None = None, ood_id: int | None = None,
                         ignore_id: int | None = None, limit: int | None = None, overwrite: bool = False,
                         progress: ProgressCallback | None = None) -> Path:
    """Writes the frames of a labelled source under distribution shifts (selseg.evaluation.corruptions:
    ImageNet-C's noise, blur, weather and digital corruptions and the colour shifts) to
    ``out/images``, ``out/labels`` (labels unchanged) and ``out/manifest.json`` (source,
    corruption, family and severity of every frame).

    The source is a labelled folder (``images`` + ``labels``, e.g. a pasted-OoD test set, whose
    manifest's class table and ids carry over) or the ``split`` of the dataset at ``in_dist``
    (its ``format``; labels written as train ids, void as ``ignore_id``, default 255).
    ``corruptions``: names or families (``noise``, ``blur``, ``weather``, ``digital``,
    ``colour``) or ``all``; every (corruption, severity) pair for each frame, or with
    ``copies`` that many pairs per frame, dealt evenly over the pool. ``resize`` (H, W): the
    size frames are corrupted (and written) at: the size the model is evaluated at. An ``out``
    that holds files is refused unless ``overwrite``."""
    if (images is None) != (labels is None) or (images is None) == (in_dist is None):
        raise ArgumentError("give images and labels (a labelled folder) or in_dist (a dataset, with format and split)")
    names = _checked_shifts(corruptions, severities, distinct=True)
    if copies is not None and not 1 <= check_positive(copies, "copies") <= len(names) * len(severities):
        raise ArgumentError(f"copies={copies} is more than the {len(names) * len(severities)} (corruption, "
                            "severity) pairs")
    check_non_negative(seed, "seed")
    resize = check_resize(resize)
    if resize is not None and min(resize) < 32:
        raise ArgumentError(f"resize={list(resize)}: the corruptions need frames of at least 32 x 32 pixels")
    if limit is not None:
        check_positive(limit, "limit")
    check_label_ids(OOD_LABEL if ood_id is None else ood_id, IGNORE_INDEX if ignore_id is None else ignore_id)
    check_fresh_output_folder(out, overwrite=overwrite, inputs=(images, labels, in_dist))
    table = None
    if in_dist is not None:
        check_input_folder(in_dist, "in_dist")
        table = format_class_table(format, class_table)
        dataset = labelled_dataset(format, in_dist, split, table.name)
        dataset.scan()
        ignore = IGNORE_INDEX if ignore_id is None else ignore_id
        ood_id = OOD_LABEL if ood_id is None else ood_id
        frames = DatasetFrames(dataset, ignore, {"in_dist": str(in_dist), "format": format, "split": split})
    else:
        for path, what in ((images, "images"), (labels, "labels")):
            if not Path(path).is_dir():
                raise ArgumentError(f"{what}={str(path)!r} is not a folder")
        frames = FolderFrames(images, labels)
        if class_table is not None:
            table = get_class_table(class_table)
    if len(frames) == 0:
        raise ArgumentError("the source has no frames")
    clear_output_folder(out)
    return shift_frames(frames, out, names, tuple(severities), copies, seed, resize,
                        table.to_dict() if table is not None else None, ood_id, ignore_id, limit, progress)


def preview_corruptions(image: str | Path, *, out: str | Path, corruptions: tuple[str, ...] = ("all",),
                        severities: tuple[int, ...] = (1, 3, 5), resize: tuple[int, int] | None = None,
                        seed: int = 0) -> Path:
    """A PNG grid of one frame under every corruption (rows) at ``severities`` (columns)."""
    from selseg.data.image_io import read_rgb, resized

    names = _checked_shifts(corruptions, severities, distinct=False)
    resize = check_resize(resize)
    check_input_file(image, "image", "image file")
    check_output_file(out)
    frame = read_rgb(Path(image))
    if resize is not None:
        frame = resized(frame, resize)
    if min(frame.shape[:2]) < 32:
        raise ArgumentError(f"{image}: {frame.shape[:2]} is smaller than the corruptions' 32 x 32 pixels")
    return draw_preview(frame, out, names, tuple(severities), seed, title=Path(image).name)
