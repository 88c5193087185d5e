"""``selseg export``: a checkpoint (or an ensemble) as an ONNX graph, fp32 or int8."""

from __future__ import annotations

from pathlib import Path

from selseg.conventions import DEFAULT_SCORER, IGNORE_INDEX
from selseg.errors import ArgumentError
from selseg.cli.common import format_number, one_or_list, overwrite_arg, size, tta_args


def add_export(sub) -> None:
    p = sub.add_parser("export", help="export a checkpoint to ONNX (checked with onnxruntime)")
    p.add_argument("--checkpoint", required=True, nargs="+", metavar="CKPT",
                   help="a selseg checkpoint, e.g. RUN/checkpoints/stage2.ckpt, or a shipped network's name "
                        "(selseg models); several of one class table: their ensemble as one graph")
    tta_args(p)
    p.add_argument("--out", required=True, help="the .onnx file to write")
    overwrite_arg(p, "an existing --out (and its int8 graph); refused without it")
    p.add_argument("--height", type=int, default=360, help="example input height (the axes stay dynamic)")
    p.add_argument("--width", type=int, default=480)
    p.add_argument("--int8", action="store_true", help="also NAME.int8.onnx: onnxruntime's static int8 quantisation")
    p.add_argument("--calibration-images", metavar="DIR", help="frames for the int8 activation ranges (e.g. training "
                                                               "frames), used at --height x --width")
    p.add_argument("--calibration-count", type=int, default=200, metavar="N", help="frames of DIR used (evenly spaced)")
    p.add_argument("--calibration-method", default="minmax", choices=("minmax", "entropy", "percentile"))
    p.add_argument("--parity-images", metavar="DIR", help="then measure each graph against PyTorch on this labelled "
                                                          "folder (with --parity-labels): NAME.parity.json")
    p.add_argument("--parity-labels", metavar="DIR")
    p.add_argument("--parity-ood-images", metavar="DIR", help="and OoD AUROC / AP on this pasted-OoD folder")
    p.add_argument("--parity-ood-labels", metavar="DIR")
    p.add_argument("--parity-resize", type=int, nargs=2, metavar=("H", "W"))
    p.add_argument("--parity-score", default=DEFAULT_SCORER)
    p.add_argument("--parity-ignore-id", type=int,
                   help="void label value of --parity-labels (CamVid's raw annotations: 11)")
    p.set_defaults(func=cmd_export)


def cmd_export(args) -> int:
    from selseg.api import export_onnx
    from selseg.api.export import check_parity_inputs, measure_parity

    parity_sets = dict(images=args.parity_images, labels=args.parity_labels, ood_images=args.parity_ood_images,
                       ood_labels=args.parity_ood_labels, score=args.parity_score, resize=size(args.parity_resize),
                       ignore_id=IGNORE_INDEX if args.parity_ignore_id is None else args.parity_ignore_id)
    measure = args.parity_images or args.parity_labels or args.parity_ood_images or args.parity_ood_labels
    combined = len(args.checkpoint) > 1 or args.tta_flip or args.tta_scales
    if measure and combined:
        raise ArgumentError("--parity-images measures a graph against its one checkpoint; an ensemble's or a "
                            "test-time-augmented graph is not measured (export each member to measure it)")
    if measure:
        check_parity_inputs(**parity_sets)  # before anything is exported
    elif args.parity_resize or args.parity_ignore_id is not None or args.parity_score != DEFAULT_SCORER:
        raise ArgumentError("--parity-resize, --parity-ignore-id and --parity-score go with --parity-images / "
                            "--parity-labels (the folder to measure on)")
    result = export_onnx(one_or_list(args.checkpoint), out=args.out, height=args.height, width=args.width,
                         int8=args.int8, calibration_images=args.calibration_images,
                         calibration_count=args.calibration_count, calibration_method=args.calibration_method,
                         tta_scales=args.tta_scales, tta_flip=args.tta_flip, overwrite=args.overwrite)
    diff = result.max_abs_difference
    check = "onnxruntime not installed: not checked" if diff is None else f"max |onnxruntime - torch| = {diff:.2e}"
    print(f"selseg: wrote {args.out} ({check})")
    if result.int8_path is not None:
        print(f"selseg: wrote {result.int8_path} (int8, calibrated on {args.calibration_images})")
    for path in result.calibrations:
        print(f"selseg: wrote {path} (the checkpoint's coverage thresholds)")
    if measure:
        graphs = {"onnx_fp32": result.path, **({"onnx_int8": result.int8_path} if result.int8_path else {})}
        out = Path(result.path).with_suffix(".parity.json")
        report = measure_parity(args.checkpoint[0], graphs, out=out, **parity_sets)
        for name, row in report["paths"].items():
            cells = ", ".join(f"{k} {format_number(v)}" for k, v in row.items())
            print(f"selseg:   {name}: {cells}")
        print(f"selseg: wrote {out}")
    return 0
