"""docs/figures/shifted_predict.png: what rejection does on shifted frames. One CamVid test
frame under a few corruptions (selseg.evaluation.corruptions), run through ``selseg.predict``
with the threshold that reaches 60% coverage on CamVid val (the coverage task's calibration of
an experiment run); columns: shifted frame | segmentation | OoD score | rejected (magenta).

    .venv/bin/python experiments/shifted_predict_figure.py \\
        --run runs/experiments/camvid-table1-cpu-imagenet/oodcon-cutmix/seed0 --score ood_decoder \\
        --out docs/figures/shifted_predict.png
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image


def main() -> None:
    import selseg
    from selseg.evaluation.calibration import Calibration
    from selseg.evaluation.corruptions import corrupt
    from selseg.evaluation.plots import plot_image_grid

    p = argparse.ArgumentParser()
    p.add_argument("--run", required=True, help="an experiment run folder (its eval/coverage/calibration.json)")
    p.add_argument("--score", default="ood_decoder")
    p.add_argument("--frame", default="../shared/data/camvid/test/0001TP_008550.jpg")
    p.add_argument("--corruptions", nargs="+", default=["none", "fog", "gaussian_noise", "night"])
    p.add_argument("--severity", type=int, default=3)
    p.add_argument("--coverage", type=float, default=0.6)
    p.add_argument("--out", default="docs/figures/shifted_predict.png")
    args = p.parse_args()
    run = Path(args.run)
    checkpoint = run / "checkpoints" / "stage2.ckpt"
    if not checkpoint.is_file():
        checkpoint = sorted((run / "checkpoints").glob("*.ckpt"))[-1]
    threshold = Calibration.read(run / "eval" / "coverage" / "calibration.json").coverage_threshold(args.score,
                                                                                                 args.coverage)
    frame = np.asarray(Image.open(args.frame).convert("RGB").resize((240, 180), Image.BILINEAR))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.corruptions:
            shifted = frame if name == "none" else corrupt(frame, name, args.severity, seed=0)
            path = Path(tmp) / f"{name}.png"
            Image.fromarray(shifted).save(path)
            selseg.predict(checkpoint, [path], out=Path(tmp) / "pred", threshold=threshold, score=args.score)
            read = [np.asarray(Image.open(Path(tmp) / "pred" / f"{name}{s}.png")) for s in ("_seg", "_ood", "_overlay")]
            rows.append((name, shifted, *read))
    titles = ("frame", "segmentation", f"OoD score ({args.score})", f"rejected at the val {args.coverage:.0%}-coverage threshold")
    plot_image_grid([panels for _, *panels in rows], list(titles),
                    ["clean" if name == "none" else f"{name} s{args.severity}" for name, *_ in rows],
                    f"{run} ({args.score}; threshold {threshold:.3f} from CamVid val)", Path(args.out), (3.0, 2.3))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
