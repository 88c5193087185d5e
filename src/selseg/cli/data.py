"""``selseg data check``: a dataset in its official layout validated and summarised."""

from __future__ import annotations

from pathlib import Path

from selseg.errors import ArgumentError
from selseg.cli.common import check_non_negative


def add_data(sub) -> None:
    p = sub.add_parser("data", help="dataset tools")
    data_sub = p.add_subparsers(dest="data_command", required=True)
    c = data_sub.add_parser("check", help="validate a dataset in its official layout and summarise it (pairs, "
                                          "frame sizes, label-id histogram)")
    c.add_argument("path", help="dataset root (coco: the instances_*.json file)")
    c.add_argument("--format", required=True, help="segnet (CamVid), cityscapes, bdd100k, wilddash, idd_lite, idd, images "
                                                   "(ImageNet or any image folder), coco")
    c.add_argument("--splits", nargs="+", help="splits to check (default: every split the format has)")
    c.add_argument("--class-table", help="the label maps' class table (default: the format's own)")
    c.add_argument("--verify", default="full", choices=("header", "full"),
                   help="images: decode every file (default: a truncated or corrupt image is found here, not in "
                        "training) or only open the headers (faster)")
    c.add_argument("--workers", type=int, default=2, help="reader processes (default 2)")
    c.add_argument("--images", help="coco: the image folder (default: ROOT/SPLIT beside ROOT/annotations/)")
    c.add_argument("--json", help="also write the summary to this JSON file")
    c.set_defaults(func=cmd_data_check)


def cmd_data_check(args) -> int:
    import json

    from selseg.data.check import check_dataset, format_report, has_errors

    from selseg.api.paths import check_input_file, check_input_folder, check_output_file

    check_non_negative(args.workers, "--workers")
    if args.format == "coco":
        check_input_file(args.path, "path", "COCO annotation file")
    else:
        check_input_folder(args.path, "path")
    if args.images is not None and args.format != "coco":
        raise ArgumentError(f"--images {args.images} is for --format coco (the image folder of an annotation file)")
    if args.json:
        check_output_file(args.json, "--json")
    report = check_dataset(args.path, args.format, args.splits, args.class_table, args.verify, args.workers, args.images)
    print(format_report(report))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=2))
    return 1 if has_errors(report) else 0
