"""Recall of each pasted OoD object by its size: which objects a network's OoD score finds.

    .venv/bin/python experiments/object_recall.py CHECKPOINT TEST_SET [TEST_SET ...] \\
        --calibration RUN/eval/TASK/calibration.json [--score ood_decoder] [--bins 64 128]

TEST_SET is a folder written by ``selseg make-ood-testset`` or an experiment (``images/``,
``labels/`` and ``manifest.json`` with every frame's pasted objects and their boxes). An
object's pixels are the OoD-labelled pixels inside its box (two overlapping OoD objects share
theirs); its recall is the share of them whose score reaches the threshold: the calibration's
``iou_threshold`` (the validation set's best-IoU threshold of ``--score``; the frames must be
at the size it was chosen at, as an experiment's built sets are), or ``--threshold``.
Prints a markdown table: per test set and object-height bin (pixels of the evaluated frame),
the objects, their median height, the pixel-weighted recall, the mean per-object recall and
the share of objects found (recall >= 0.5).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from selseg.cli.script import one_line_errors
from selseg.conventions import OOD_LABEL


OBJECT_KEYS = ("in_distribution", "top", "left", "height", "width")


def frames_of(manifest: dict, path: Path) -> dict[str, list[dict]]:
    """The manifest's frames -> pasted objects, checked: a shifted or hardest set's manifest
    (frames -> corruption records, or a list) is not a pasted-object test set."""
    frames = manifest.get("frames")
    if not isinstance(frames, dict) or not all(
            isinstance(objects, list) and all(isinstance(o, dict) and all(k in o for k in OBJECT_KEYS) for o in objects)
            for objects in frames.values()):
        raise SystemExit(f"{path}: not a pasted-object test set (its frames must list objects with "
                         f"{', '.join(OBJECT_KEYS)}: a make-ood-testset folder)")
    return frames


def check_edges(edges: list[int]) -> list[int]:
    if not edges or edges[0] <= 0 or any(b <= a for a, b in zip(edges, edges[1:])):
        raise SystemExit(f"--bins {edges}: give positive, strictly increasing heights in pixels")
    return edges


def object_recalls(score: np.ndarray, label: np.ndarray, objects: list[dict], threshold: float,
                   ood_id: int = OOD_LABEL) -> list[tuple[int, int, int]]:
    """(height, OoD pixels in the box, of them scored >= threshold) of each OoD object of a frame."""
    found = []
    for obj in objects:
        if obj["in_distribution"]:
            continue
        box = (slice(obj["top"], obj["top"] + obj["height"]), slice(obj["left"], obj["left"] + obj["width"]))
        mask = label[box] == ood_id
        found.append((obj["height"], int(mask.sum()), int((score[box][mask] >= threshold).sum())))
    return found


def bin_rows(recalls: list[tuple[int, int, int]], edges: list[int]) -> list[dict]:
    """Per height bin [edges[i-1], edges[i]): objects, median height, pixel-weighted recall,
    mean per-object recall, share of objects with recall >= 0.5 (objects without pixels left out)."""
    bounds = [0, *edges, None]
    rows = []
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        members = [r for r in recalls if r[1] > 0 and r[0] >= lo and (hi is None or r[0] < hi)]
        if not members:
            continue
        per_object = np.array([hit / pixels for _, pixels, hit in members])
        rows.append({"bin": f"{lo}-{hi - 1}" if hi is not None else f">= {lo}", "objects": len(members),
                     "median_height": float(np.median([h for h, _, _ in members])),
                     "pixel_recall": sum(h for _, _, h in members) / sum(p for _, p, _ in members),
                     "mean_recall": float(per_object.mean()), "found": float((per_object >= 0.5).mean())})
    return rows


def run() -> None:
    """The command; a problem with its input is a SystemExit carrying one line."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("test_sets", type=Path, nargs="+")
    parser.add_argument("--calibration", type=Path, help="calibration.json whose iou_threshold of --score is used")
    parser.add_argument("--threshold", type=float, help="the threshold itself (instead of --calibration)")
    parser.add_argument("--score", default="ood_decoder")
    parser.add_argument("--bins", type=int, nargs="+", default=[64, 128], metavar="PX",
                        help="object-height bin edges in pixels (default: 64 128)")
    args = parser.parse_args()
    if (args.calibration is None) == (args.threshold is None):
        raise SystemExit("give one of --calibration and --threshold")
    check_edges(args.bins)
    from selseg.data.image_io import read_label, read_rgb
    from selseg.deployment.predictor import Predictor
    from selseg.evaluation.calibration import Calibration
    from selseg.evaluation.result import ResultFileError

    threshold, calibration = args.threshold, None
    if args.calibration is not None:
        try:
            calibration = Calibration.read(args.calibration)
        except (FileNotFoundError, ResultFileError) as err:
            raise SystemExit(str(err))
        threshold = calibration.scorers.get(args.score, {}).get("iou_threshold")
        if threshold is None:
            raise SystemExit(f"{args.calibration}: no iou_threshold of {args.score!r} "
                             f"(it has the scorers {sorted(calibration.scorers)})")

    for folder in args.test_sets:  # every folder checked before the first frame is scored
        if not (folder / "manifest.json").is_file():
            raise SystemExit(f"{folder}: no manifest.json (not a test set folder)")
    from selseg.model.checkpoint import CheckpointError

    try:
        predictor = Predictor(args.checkpoint, score=args.score)
    except (FileNotFoundError, CheckpointError, ValueError) as err:
        raise SystemExit(str(err))
    if calibration is not None and calibration.class_table != predictor.class_table.name:
        raise SystemExit(f"{args.calibration}: calibrated for class table {calibration.class_table!r}, "
                         f"{args.checkpoint} has {predictor.class_table.name!r}")
    size = calibration.resize if calibration is not None else None  # a threshold holds at its size
    print(f"threshold {threshold:.4f} ({args.score})\n")
    print("| test set | object height (px) | objects | median height | pixel recall | mean recall | found (>= 0.5) |")
    print("|---|---|---|---|---|---|---|")
    for folder in args.test_sets:
        try:
            manifest = json.loads((folder / "manifest.json").read_text())
        except (OSError, ValueError) as err:
            raise SystemExit(f"{folder / 'manifest.json'}: not readable ({err})")
        ood_id = manifest.get("ood_id", OOD_LABEL)
        recalls = []
        for stem, objects in sorted(frames_of(manifest, folder / "manifest.json").items()):
            images = [p for p in (folder / "images").glob(f"{stem}.*")]
            if len(images) != 1:
                raise SystemExit(f"{folder / 'images'}: {len(images)} images named {stem}.* (expected one)")
            label_path = folder / "labels" / f"{stem}.png"
            if not label_path.is_file():
                raise SystemExit(f"{label_path}: missing (the label of {images[0].name})")
            frame, label = read_rgb(images[0]), read_label(label_path)
            if label.shape != frame.shape[:2]:
                raise SystemExit(f"{label_path}: {label.shape[1]}x{label.shape[0]}, its image "
                                 f"{frame.shape[1]}x{frame.shape[0]}")
            if size is not None and list(frame.shape[:2]) != list(size):
                raise SystemExit(f"{images[0]}: {frame.shape[0]}x{frame.shape[1]}, but the threshold of "
                                 f"{args.calibration} was chosen at {size[0]}x{size[1]}: use a test set built at "
                                 "that size (an experiment builds its sets at its evaluation size)")
            score = predictor(frame).score
            recalls += object_recalls(score, label, objects, threshold, ood_id)
        rows = bin_rows(recalls, args.bins)
        if not rows:
            print(f"| {folder.name} | (no OoD object with pixels) | 0 | | | | |")
        for row in rows:
            print(f"| {folder.name} | {row['bin']} | {row['objects']} | {row['median_height']:.0f} | "
                  f"{row['pixel_recall']:.3f} | {row['mean_recall']:.3f} | {row['found']:.3f} |")


def main() -> None:
    """:func:`run`, its input problems as one line on stderr and exit status 2."""
    one_line_errors(run, "object_recall")


if __name__ == "__main__":
    main()
