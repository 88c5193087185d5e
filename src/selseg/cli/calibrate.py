"""``selseg calibrate``: operating points (and certified risks) chosen on validation frames."""

from __future__ import annotations

from selseg.conventions import DEFAULT_SCORER, DEFAULT_TPR, IGNORE_INDEX, OOD_LABEL, REPORTED_COVERAGES
from selseg.cli.common import (checkpoints_arg, label_map_arg, one_or_list, overwrite_arg, progress_bar, quiet_arg,
                               size, test_data, test_data_args, tta_args)


def add_calibrate(sub) -> None:
    p = sub.add_parser("calibrate", help="choose thresholds on a validation set (95%% TPR, target coverages)")
    checkpoints_arg(p)
    test_data_args(p, "validation images (generic labelled OoD format)", "their label PNGs")
    p.add_argument("--class-table", help="refuse a checkpoint trained on another class table (with --test-set: the "
                                         "labels' table too, by default the format's)")
    p.add_argument("--ood-id", type=int, default=OOD_LABEL)
    p.add_argument("--ignore-id", type=int, default=IGNORE_INDEX)
    p.add_argument("--ood-only", action="store_true")
    p.add_argument("--resize", type=int, nargs=2, metavar=("H", "W"))
    p.add_argument("--tpr", type=float, default=DEFAULT_TPR)
    p.add_argument("--coverages", type=float, nargs="+", default=list(REPORTED_COVERAGES))
    p.add_argument("--out", help="calibration file (default: CHECKPOINT.calibration.json)")
    overwrite_arg(p, "an earlier calibration file (refused without it)")
    p.add_argument("--risk", type=float, nargs="+", default=[], metavar="ALPHA",
                   help="certify thresholds for these error rates of accepted pixels, the frames as exchangeable "
                        "units (docs/evaluation.md, \"Certified risk\"); predict --risk ALPHA uses them")
    p.add_argument("--delta", type=float, default=0.1,
                   help="with --risk (Learn then Test): the guarantee holds with probability >= 1 - DELTA")
    p.add_argument("--risk-method", default=None, choices=("ltt", "ltt-wsr", "crc"),
                   help="ltt-wsr (default): Learn then Test with Waudby-Smith-Ramdas betting p-values, risk <= "
                        "ALPHA with probability >= 1 - DELTA; ltt: the same with Hoeffding-Bentkus p-values "
                        "(the default with --per-class-risk); crc: conformal risk control, the expected error "
                        "<= ALPHA")
    p.add_argument("--per-class-risk", action="store_true", help="certify the worst class's error rate (ltt)")
    label_map_arg(p)
    tta_args(p)
    quiet_arg(p)
    p.set_defaults(func=cmd_calibrate)


def cmd_calibrate(args) -> int:
    from selseg.api import calibrate

    with progress_bar(args.quiet) as progress:
        cal = calibrate(one_or_list(args.checkpoint), **test_data(args), class_table=args.class_table, ood_id=args.ood_id,
                        ignore_id=args.ignore_id, ood_only=args.ood_only, resize=size(args.resize), tpr=args.tpr,
                        coverages=tuple(args.coverages), out=args.out, overwrite=args.overwrite, label_map=args.label_map,
                        tta_scales=args.tta_scales, tta_flip=args.tta_flip, risks=tuple(args.risk), delta=args.delta,
                        risk_method=args.risk_method, per_class=args.per_class_risk, progress=progress)
    for name in (DEFAULT_SCORER, "max_softmax"):
        for entry in cal.certified.get(name, []):
            if entry.get("certified", True):
                print(f"selseg: {name}: risk {entry['alpha']} certified ({entry['method']}"
                      f"{', delta ' + str(entry['delta']) if entry['delta'] is not None else ''}, {entry['frames']} "
                      f"frames): threshold {entry['threshold']:.4g}, coverage {entry['coverage']:.3f}")
            else:
                print(f"selseg: {name}: risk {entry['alpha']} not certifiable; the smallest certifiable risk is "
                      f"{entry['smallest_alpha']}")
    print(f"selseg: wrote {cal.path}")
    return 0
