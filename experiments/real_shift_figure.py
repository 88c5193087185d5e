"""docs/figures/idd_predict.png: what rejection does on real shift. Frames of the IDD test part
(experiments/camvid_table1.yaml's test-idd, Indian roads) through ``selseg.predict`` with the
class map camvid:idd_level1, each run at the threshold that reaches 60% coverage on the IDD
validation part (its coverage-idd calibration); columns per run: segmentation (mapped) | score
| rejected (magenta), after the frame and its ground truth. The frames are spaced evenly over
the sorted names of the test part (chosen by name, not by result).

    .venv/bin/python experiments/real_shift_figure.py \\
        --run runs/experiments/camvid-table1-cpu-imagenet/baseline/seed0:max_softmax \\
        --run runs/experiments/camvid-table1-cpu-imagenet/oodcon-domainmix/seed0:ood_decoder \\
        --test-set runs/experiments/camvid-table1-cpu-imagenet/test_sets/test-idd --out docs/figures/idd_predict.png
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image


def main() -> None:
    import selseg
    from selseg.data.class_map import get_class_map
    from selseg.evaluation.calibration import Calibration
    from selseg.evaluation.plots import plot_image_grid

    p = argparse.ArgumentParser()
    p.add_argument("--run", action="append", required=True, metavar="RUN:SCORE",
                   help="an experiment run folder and the score to reject by (repeat for each run)")
    p.add_argument("--test-set", required=True, help="the built test-idd folder (images/, labels/)")
    p.add_argument("--frames", type=int, default=3)
    p.add_argument("--task", default="coverage-idd", help="the task whose calibration gives the threshold")
    p.add_argument("--label-map", default="camvid:idd_level1")
    p.add_argument("--coverage", type=float, default=0.6)
    p.add_argument("--resize", type=int, nargs=2, default=[180, 240], metavar=("H", "W"))
    p.add_argument("--out", default="docs/figures/idd_predict.png")
    args = p.parse_args()
    table = get_class_map(args.label_map).target
    images = sorted((Path(args.test_set) / "images").iterdir())
    picked = [images[round(i)] for i in np.linspace(0, len(images) - 1, args.frames + 2)[1:-1]]
    size = tuple(args.resize)
    columns, titles = [], ["IDD test frame", "ground truth (IDD level 1)"]
    with tempfile.TemporaryDirectory() as tmp:
        for spec in args.run:
            run, score = spec.rsplit(":", 1)
            run = Path(run)
            checkpoint = sorted((run / "checkpoints").glob("stage*.ckpt"))[-1]
            threshold = Calibration.read(run / "eval" / args.task / "calibration.json").coverage_threshold(
                score, args.coverage)
            out = Path(tmp) / run.parent.name
            selseg.predict(checkpoint, picked, out=out, threshold=threshold, score=score, resize=size,
                           label_map=args.label_map)
            columns.append([[np.asarray(Image.open(out / f"{f.stem}{s}.png")) for s in ("_seg", "_ood", "_overlay")]
                            for f in picked])
            name = run.parent.name
            titles += [f"{name}: segmentation", f"{name}: {score}",
                       f"{name}: rejected at IDD-val {args.coverage:.0%} (t={threshold:.3f})"]
    rows = []
    for r, frame in enumerate(picked):
        image = np.asarray(Image.open(frame).convert("RGB").resize(size[::-1], Image.BILINEAR))
        label = np.asarray(Image.open(Path(args.test_set) / "labels" / f"{frame.stem}.png").resize(size[::-1],
                                                                                                   Image.NEAREST))
        rows.append([image, table.colorize(label)] + [panel for column in columns for panel in column[r]])
    plot_image_grid(rows, titles, [f.stem for f in picked], "CamVid-trained networks on Indian roads (IDD Lite test "
                    "part), thresholds from the IDD validation part", Path(args.out), (2.4, 2.0))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
