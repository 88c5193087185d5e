"""``selseg benchmark``: a road-anomaly benchmark scored as published."""

from __future__ import annotations

from pathlib import Path

from selseg.conventions import DEFAULT_SCORER
from selseg.errors import ArgumentError
from selseg.cli.common import (checkpoints_arg, format_number, one_or_list, overwrite_arg, progress_bar, quiet_arg,
                               size, tta_args)


# selseg.data.anomaly_benchmarks.SUITE_NAMES, written out so that --help imports no torch (a test compares them)
BENCHMARK_SUITES = ("smiyc-anomaly", "smiyc-obstacle", "smiyc-laf-noknown", "road-anomaly", "fishyscapes-laf",
                    "fishyscapes-static", "folder")


def add_benchmark(sub) -> None:
    p = sub.add_parser("benchmark", help="score a checkpoint on a road-anomaly benchmark as published (SegmentMeIfYouCan, "
                                         "Fishyscapes, RoadAnomaly): the leaderboard's metrics, and its submission files")
    p.add_argument("suite", choices=BENCHMARK_SUITES, help="the benchmark (docs/benchmarks.md gives each layout)")
    p.add_argument("--root", required=True, help="the benchmark's folder as its download unpacks")
    checkpoints_arg(p)
    p.add_argument("--images-root", help="fishyscapes-laf: Lost & Found's root, fishyscapes-static: Cityscapes' root "
                                         "(each with leftImg8bit/); Fishyscapes publishes the labels only")
    p.add_argument("--in-dist-values", type=int, nargs="+", default=[0], metavar="V",
                   help="folder suite: label values of in-distribution pixels (default 0)")
    p.add_argument("--anomaly-values", type=int, nargs="+", default=[1], metavar="V",
                   help="folder suite: label values of anomalous pixels (default 1); every other value is void")
    p.add_argument("--component-sizes", type=int, nargs=2, metavar=("PRED", "GT"),
                   help="component size filters in pixels (default the suite's: 500 100 AnomalyTrack, 50 10 "
                        "ObstacleTrack and Lost & Found)")
    p.add_argument("--resize", type=int, nargs=2, metavar=("H", "W"),
                   help="run the network at this size; the metrics stay on the native pixels")
    p.add_argument("--score", default=DEFAULT_SCORER, help="the headline score: the exported one, the figure's")
    p.add_argument("--export", choices=("smiyc", "fishyscapes"),
                   help="also write the evaluator's files of every frame (labelled or not): smiyc "
                        "OUT/anomaly_p/METHOD/DATASET/FRAME.hdf5, fishyscapes OUT/fishyscapes/N_anomaly.npy and "
                        "N_segmentation.npy")
    p.add_argument("--method", default="selseg", help="the method name of the SegmentMeIfYouCan files (default selseg)")
    p.add_argument("--figure-frames", type=int, default=2, metavar="N",
                   help="frames.png: the N best and N worst frames by AP (default 2; 0: no figure)")
    tta_args(p)
    p.add_argument("--out", required=True, help="folder for benchmark.json, frames.csv, summary.md, frames.png")
    overwrite_arg(p, "an earlier benchmark in --out, submission files included (refused without it)")
    quiet_arg(p)
    p.set_defaults(func=cmd_benchmark)


def cmd_benchmark(args) -> int:
    from selseg.api import run_benchmark

    if args.figure_frames < 0:
        raise ArgumentError(f"--figure-frames {args.figure_frames} must be >= 0")
    if args.suite != "folder" and (args.in_dist_values != [0] or args.anomaly_values != [1]):
        raise ArgumentError(f"--in-dist-values / --anomaly-values are for the folder suite: {args.suite} has its own")
    with progress_bar(args.quiet) as progress:
        result = run_benchmark(args.suite, args.root, one_or_list(args.checkpoint), out=args.out,
                               overwrite=args.overwrite,
                               images_root=args.images_root, in_dist=tuple(args.in_dist_values),
                               anomaly=tuple(args.anomaly_values),
                               component_sizes=tuple(args.component_sizes) if args.component_sizes else None,
                               resize=size(args.resize), score=args.score, export=args.export, method=args.method,
                               tta_scales=args.tta_scales, tta_flip=args.tta_flip, figure_frames=args.figure_frames,
                               progress=progress)
    m = result.scorers[result.score]
    comp = m.get("components")
    print(f"selseg: {result.suite}, {result.manifest['labelled_frames']} labelled frames: {result.score} AuPRC "
          f"{format_number(100 * m['ap'])}, FPR95 {format_number(100 * m['fpr95'])}"
          + (f", mean F1 {format_number(100 * comp['mean_f1'])}" if comp else "") + f"; wrote {Path(args.out) / 'summary.md'}"
          + (f" and {len(result.exported)} {args.export} files" if args.export else ""))
    return 0
