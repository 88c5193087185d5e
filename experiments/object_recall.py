"""Recall of each pasted OoD object by its size: which objects a network's OoD score finds.

    .venv/bin/python experiments/object_recall.py CHECKPOINT TEST_SET [TEST_SET ...] \\
        --calibration RUN/eval/TASK/calibration.json [--score ood_decoder] [--bins 64 128]

TEST_SET is a folder written by ``selseg make-ood-testset`` or an experiment (``images/``,
``labels/`` and ``manifest.json`` with every frame's pasted objects and their boxes). An
object's pixels are the OoD-labelled pixels inside its box (two overlapping OoD objects share
theirs); its recall is the share of them whose score reaches the threshold: the calibration's
``iou_threshold`` (the validation set's best-IoU threshold of ``--score``), or ``--threshold``.
Prints a markdown table: per test set and object-height bin (pixels of the evaluated frame),
the objects, their median height, the pixel-weighted recall, the mean per-object recall and
the share of objects found (recall >= 0.5).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from PIL import Image

from selseg.conventions import OOD_LABEL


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


def main() -> None:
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
    threshold = args.threshold
    if args.calibration is not None:
        try:
            threshold = json.loads(args.calibration.read_text())["scorers"][args.score]["iou_threshold"]
        except (OSError, ValueError, KeyError) as err:
            raise SystemExit(f"{args.calibration}: no iou_threshold of {args.score!r} ({err})")
    from selseg.data.image_io import read_rgb
    from selseg.deployment.predictor import Predictor

    predictor = Predictor(args.checkpoint, score=args.score)
    print(f"threshold {threshold:.4f} ({args.score})\n")
    print("| test set | object height (px) | objects | median height | pixel recall | mean recall | found (>= 0.5) |")
    print("|---|---|---|---|---|---|---|")
    for folder in args.test_sets:
        manifest = json.loads((folder / "manifest.json").read_text())
        ood_id = manifest.get("ood_id", OOD_LABEL)
        recalls = []
        for stem, objects in sorted(manifest["frames"].items()):
            images = [p for p in (folder / "images").glob(f"{stem}.*")]
            if len(images) != 1:
                raise SystemExit(f"{folder / 'images'}: {len(images)} images named {stem}.* (expected one)")
            label = np.asarray(Image.open(folder / "labels" / f"{stem}.png"))
            score = predictor(read_rgb(images[0])).score
            recalls += object_recalls(score, label, objects, threshold, ood_id)
        for row in bin_rows(recalls, args.bins):
            print(f"| {folder.name} | {row['bin']} | {row['objects']} | {row['median_height']:.0f} | "
                  f"{row['pixel_recall']:.3f} | {row['mean_recall']:.3f} | {row['found']:.3f} |")


if __name__ == "__main__":
    main()
