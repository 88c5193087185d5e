"""``selseg evaluate``: a checkpoint on a labelled test set."""

from __future__ import annotations

from pathlib import Path

from selseg.conventions import COMPONENT_SIZES, DEFAULT_SCORER, IGNORE_INDEX, OOD_LABEL
from selseg.cli.common import (checkpoints_arg, format_number, label_map_arg, one_or_list, overwrite_arg, progress_bar,
                               quiet_arg, size, test_data, test_data_args, tta_args)


def add_evaluate(sub) -> None:
    p = sub.add_parser("evaluate", help="evaluate a checkpoint on a labelled OoD test folder (images + label PNGs)")
    checkpoints_arg(p)
    test_data_args(p, "folder of images", "folder of label PNGs with the images' stems")
    p.add_argument("--ood-id", type=int, default=OOD_LABEL, help=f"label value of OoD pixels (default {OOD_LABEL})")
    p.add_argument("--ignore-id", type=int, default=IGNORE_INDEX,
                   help=f"label value of void pixels (default {IGNORE_INDEX})")
    p.add_argument("--ood-only", action="store_true", help="labels are 0 in-distribution / ood-id / ignore-id, no classes")
    p.add_argument("--resize", type=int, nargs=2, metavar=("H", "W"), help="evaluate at this size (labels nearest)")
    p.add_argument("--score", default=DEFAULT_SCORER, help="the headline scorer (every scorer is in metrics.json)")
    p.add_argument("--class-table", help="refuse a checkpoint trained on another class table (with --test-set: the "
                                         "labels' table too, by default the format's)")
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--calibration", help="a calibration file from selseg calibrate: also report the test "
                                         "metrics at its validation-chosen thresholds")
    p.add_argument("--bootstrap", type=int, default=0, metavar="N",
                   help="95%% intervals from N resamples of the images (AUROC, AP, FPR95, best IoU, mIoU)")
    p.add_argument("--examples", type=int, default=0, metavar="N",
                   help="also draw the N worst and N best images by mIoU (examples_worst.png, examples_best.png)")
    p.add_argument("--component-sizes", type=int, nargs=2, default=list(COMPONENT_SIZES), metavar=("PRED", "GT"),
                   help="SegmentMeIfYouCan size filters in pixels: predicted components below PRED are dropped, "
                        "ground-truth components below GT become void (benchmark: 500 100 AnomalyTrack, "
                        "50 10 ObstacleTrack, at its resolution)")
    p.add_argument("--group-by", metavar="KEY", help="also per group of images by a key the test set's manifest records "
                                                    "per frame: family, corruption or severity of a make-shifted-testset "
                                                    "folder")
    label_map_arg(p)
    tta_args(p)
    p.add_argument("--out", required=True, help="folder for metrics.json")
    overwrite_arg(p, "an earlier evaluation in --out (refused without it)")
    quiet_arg(p)
    p.set_defaults(func=cmd_evaluate)


def cmd_evaluate(args) -> int:
    from selseg.api import evaluate_checkpoint

    with progress_bar(args.quiet) as progress:
        result = evaluate_checkpoint(
            one_or_list(args.checkpoint), **test_data(args), out=args.out, overwrite=args.overwrite, ood_id=args.ood_id,
            ignore_id=args.ignore_id, ood_only=args.ood_only, resize=size(args.resize), score=args.score,
            class_table=args.class_table, batch_size=args.batch_size, calibration=args.calibration,
            bootstrap=args.bootstrap, examples=args.examples, component_sizes=tuple(args.component_sizes),
            group_by=args.group_by, label_map=args.label_map, tta_scales=args.tta_scales, tta_flip=args.tta_flip,
            progress=progress)
    ood = result.ood or {}
    detection = (f"OoD best IoU {format_number(ood.get('best_iou'))}, AUROC {format_number(ood.get('auroc'))}, AP {format_number(ood.get('ap'))}, "
                 f"FPR95 {format_number(ood.get('fpr95'))}" if format_number(ood.get("auroc")) != "n/a" else "no OoD pixels in the labels")
    at60 = (result.coverage or {}).get("miou_at", {}).get("0.6")
    print(f"selseg: {result.score}: {detection}; seg mIoU {format_number(result.miou)}, mIoU at 60% coverage {format_number(at60)}; "
          f"wrote {Path(args.out) / 'metrics.json'}")
    for name in result.groups or {}:
        group = result.group(name)
        print(f"selseg:   {args.group_by} {name} ({group.manifest['image_count']} images): seg mIoU "
              f"{format_number(group.miou)}, mIoU at 60% coverage {format_number(group.coverage['miou_at']['0.6'])}")
    return 0
