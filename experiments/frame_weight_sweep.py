"""How much the frame's mean confidence should weigh in a rejection score, chosen on a
validation set (issue 16): the pooled mIoU at a coverage of

    score_gamma = 1 - max p x (the frame's mean max p) ** gamma

for each gamma (0: max-softmax; 1: ``frame_max_softmax``). A larger gamma moves the rejection
from the uncertain pixels of every frame to the frames the segmenter is unsure of throughout;
within a frame every gamma ranks pixels as max-softmax does.

    python experiments/frame_weight_sweep.py RUN/checkpoints/stage1/last.ckpt \\
        runs/experiments/camvid-table1/test_sets/val-shifted [--gammas 0 0.5 1 2 4 8] [--coverage 0.6]

The folder is a built test set (``images/``, ``labels/``, ``manifest.json`` with its
``ignore_id``), its frames at the size the network is evaluated at. Prints a markdown table:
gamma, mIoU at the coverage, and AURC (the exact ones of
:func:`selseg.evaluation.selective.coverage_curve`, pooled over the folder's labelled pixels).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from selseg.cli.script import one_line_errors
from selseg.evaluation.scores import frame_weighted


def run() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("folder", type=Path)
    parser.add_argument("--gammas", type=float, nargs="+", default=[0, 0.5, 1, 2, 4, 8])
    parser.add_argument("--coverage", type=float, default=0.6)
    args = parser.parse_args()
    if not 0 < args.coverage <= 1:
        raise SystemExit(f"--coverage {args.coverage}: not in (0, 1]")
    if any(g < 0 for g in args.gammas):
        raise SystemExit(f"--gammas {args.gammas}: a weight is >= 0")
    manifest_path = args.folder / "manifest.json"
    try:
        manifest = json.loads(manifest_path.read_text())
        ignore_id = int(manifest["ignore_id"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise SystemExit(f"{manifest_path}: not a built test set's manifest ({type(err).__name__}: {err})")
    from selseg.data.image_io import read_label, read_rgb
    from selseg.deployment.predictor import Predictor
    from selseg.evaluation.selective import coverage_curve, miou_at
    from selseg.model.checkpoint import CheckpointError

    try:
        predictor = Predictor(args.checkpoint, score="max_softmax")
    except (FileNotFoundError, CheckpointError, ValueError) as err:
        raise SystemExit(str(err))
    k = len(predictor.class_table.class_names)
    images = sorted((args.folder / "images").glob("*.png"))
    if not images:
        raise SystemExit(f"{args.folder / 'images'}: no PNG frames")
    p_maxes, predictions, targets = [], [], []
    for path in images:
        label_path = args.folder / "labels" / path.name
        if not label_path.is_file():
            raise SystemExit(f"{label_path}: missing (the label of {path.name})")
        frame, label = read_rgb(path), torch.from_numpy(read_label(label_path).astype("int64"))
        if tuple(label.shape) != frame.shape[:2]:
            raise SystemExit(f"{label_path}: {label.shape[1]}x{label.shape[0]}, its image "
                             f"{frame.shape[1]}x{frame.shape[0]}")
        out = predictor(frame)
        p_maxes.append(1.0 - torch.from_numpy(out.score).double())
        predictions.append(torch.from_numpy(out.seg_ids.astype("int64")))
        targets.append(label)
    labelled = [t != ignore_id for t in targets]
    pred = torch.cat([p[m] for p, m in zip(predictions, labelled)])
    true = torch.cat([t[m] for t, m in zip(targets, labelled)])
    if int(true.max()) >= k:
        raise SystemExit(f"{args.folder / 'labels'}: class {int(true.max())} in the labels, the model has {k}")
    print(f"{len(images)} frames, {true.numel()} labelled pixels, coverage {args.coverage}\n")
    print(f"| gamma | mIoU@{args.coverage:.0%} | AURC |")
    print("|---|---|---|")
    for gamma in args.gammas:
        score = torch.cat([frame_weighted(p, gamma)[m] for p, m in zip(p_maxes, labelled)])
        result = coverage_curve(score, pred, true, k, coverages=(args.coverage,))
        print(f"| {gamma:g} | {miou_at(result['curve'], args.coverage):.3f} | {result['aurc']:.3f} |")


def main() -> None:
    """:func:`run`, its input problems as one line on stderr and exit status 2."""
    one_line_errors(run, "frame_weight_sweep")


if __name__ == "__main__":
    main()
