"""``selseg select-hardest`` and ``selseg select-for-labelling``."""

from __future__ import annotations

from selseg.conventions import DEFAULT_SCORER, IGNORE_INDEX, OOD_LABEL
from selseg.cli.common import checkpoints_arg, label_map_arg, one_or_list, progress_bar, quiet_arg, size, tta_args


# selseg.evaluation.frame_selection.SELECTION_RULES (written out: --help imports no numpy; a test compares them)
SELECTION_RULES = ("random", "mean-score", "rejected-share", "mutual-information", "k-center")


def add_select_hardest(sub) -> None:
    p = sub.add_parser("select-hardest", help="list (and copy) the N images a checkpoint segments worst")
    checkpoints_arg(p)
    p.add_argument("--images", required=True)
    p.add_argument("--labels", required=True, help="label PNGs (generic labelled format: class ids, --ood-id, --ignore-id)")
    p.add_argument("--count", type=int, required=True)
    p.add_argument("--by", choices=("miou", "pixel_accuracy"), default="miou")
    p.add_argument("--ood-id", type=int, default=OOD_LABEL)
    p.add_argument("--ignore-id", type=int, default=IGNORE_INDEX)
    p.add_argument("--resize", type=int, nargs=2, metavar=("H", "W"))
    p.add_argument("--out", required=True, help="JSON file with the chosen images and their scores")
    p.add_argument("--copy-to", help="also copy them as a new images/ + labels/ test set")
    label_map_arg(p)
    quiet_arg(p)
    p.set_defaults(func=cmd_select_hardest)


def cmd_select_hardest(args) -> int:
    from selseg.api import select_hardest

    with progress_bar(args.quiet) as progress:
        chosen = select_hardest(one_or_list(args.checkpoint), images=args.images, labels=args.labels, count=args.count,
                                out=args.out, by=args.by, ood_id=args.ood_id, ignore_id=args.ignore_id,
                                resize=size(args.resize), copy_to=args.copy_to, label_map=args.label_map,
                                progress=progress)
    print(f"selseg: {len(chosen)} hardest images by {args.by} -> {args.out}")
    return 0


def add_select_for_labelling(sub) -> None:
    p = sub.add_parser("select-for-labelling", help="order a pool of unlabelled frames for labelling by what the "
                                                     "network rejects in them (active learning)")
    checkpoints_arg(p)
    p.add_argument("pool", help="folder of unlabelled frames (searched recursively; give it before --checkpoint)")
    p.add_argument("--count", type=int, required=True, help="the queue's length")
    p.add_argument("--rule", choices=SELECTION_RULES, default="rejected-share",
                   help="rejected-share (default: share of pixels rejected at the calibration's threshold), "
                        "mean-score, mutual-information (an ensemble's), k-center (diverse among the uncertain), "
                        "random (the control)")
    p.add_argument("--score", default=DEFAULT_SCORER, help="the pixel score the rule reads")
    p.add_argument("--calibration", help="rejected-share: a calibration file (its threshold of --score at --coverage); "
                   "without one, the pool's own --coverage quantile of its pixel scores")
    p.add_argument("--coverage", type=float, default=0.6, help="rejected-share: the validation coverage (default 0.6)")
    p.add_argument("--resize", type=int, nargs=2, metavar=("H", "W"))
    p.add_argument("--seed", type=int, default=0, help="random: the permutation's seed")
    p.add_argument("--candidates", type=float, default=4.0,
                   help="k-center: choose among this many times --count most uncertain frames (default 4)")
    p.add_argument("--exclude", nargs="+", default=[], metavar="FRAME",
                   help="frames (paths under the pool) already labelled")
    label_map_arg(p)
    tta_args(p)
    p.add_argument("--out", required=True, help="the queue: a .csv or .json file (rank, frame, rule, value, mean_score)")
    quiet_arg(p)
    p.set_defaults(func=cmd_select_for_labelling)


def cmd_select_for_labelling(args) -> int:
    from selseg.api import select_for_labelling

    with progress_bar(args.quiet) as progress:
        rows = select_for_labelling(one_or_list(args.checkpoint), pool=args.pool, count=args.count, out=args.out,
                                    rule=args.rule, score=args.score, calibration=args.calibration,
                                    coverage=args.coverage, resize=size(args.resize), label_map=args.label_map,
                                    seed=args.seed, candidates=args.candidates, exclude=args.exclude,
                                    tta_scales=args.tta_scales, tta_flip=args.tta_flip, progress=progress)
    print(f"selseg: {len(rows)} frames queued for labelling by {args.rule} -> {args.out}")
    return 0
