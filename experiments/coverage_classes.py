"""Which classes a score keeps at a coverage: one line per (row, score) of the runs' coverage
metrics, with the mIoU of the accepted pixels, the pixel risk, the number of classes in that
mIoU and the share of each class's pixels accepted.

    .venv/bin/python experiments/coverage_classes.py runs/experiments/camvid-table1-cpu-imagenet \\
        --rows baseline:max_softmax oodcon-cutmix:ood_decoder oodcon-cutmix:combined [--task coverage] [--coverage 0.6]

ROW is a trained row (a ``scores_of`` row's numbers are its trained row's, under its score:
``oodcon-cutmix:combined``). Reads ``OUT/ROW/seedS/eval/TASK/metrics.json`` (``--seed``,
default 0; the coverage curve points carry
``classes_scored`` and ``accepted_share`` since the evaluation code of 2026-12-15; older files
are reported as lacking them). Prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def point_at(curve: list[dict], coverage: float) -> dict:
    for point in curve:
        if abs(point["coverage"] - coverage) < 1e-9:
            return point
    raise SystemExit(f"coverage {coverage} is not on the curve (its points: {[p['coverage'] for p in curve]})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="the experiment's output folder")
    parser.add_argument("--rows", nargs="+", required=True, metavar="ROW:SCORE")
    parser.add_argument("--task", default="coverage")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--coverage", type=float, default=0.6)
    args = parser.parse_args()
    lines, names = [], None
    for item in args.rows:
        row, colon, score = item.partition(":")
        if not colon or not row or not score:
            raise SystemExit(f"--rows {item!r}: give ROW:SCORE, e.g. baseline:max_softmax")
        path = args.out / row / f"seed{args.seed}" / "eval" / args.task / "metrics.json"
        if not path.is_file():
            raise SystemExit(f"{path}: no such metrics file")
        metrics = json.loads(path.read_text())
        if score not in metrics["scorers"]:
            raise SystemExit(f"{path}: no scorer {score!r} (it has {sorted(metrics['scorers'])})")
        names = names or list(metrics["seg"]["per_class_iou"])
        point = point_at(metrics["scorers"][score]["coverage"]["curve"], args.coverage)
        if "accepted_share" not in point:
            raise SystemExit(f"{path}: written before the curve kept accepted_share; re-evaluate it")
        shares = " | ".join("n/a" if s is None else f"{s:.2f}" for s in point["accepted_share"])
        lines.append(f"| {row} | {score} | {point['miou']:.3f} | {point['risk']:.3f} | {point['classes_scored']} | "
                     f"{shares} |")
    pct = f"{args.coverage:.0%}"
    print(f"| row | score | mIoU@{pct} | risk@{pct} | classes in the mIoU | " + " | ".join(names) + " |")
    print("|" + "---|" * (5 + len(names)))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
