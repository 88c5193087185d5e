"""``selseg predict``: images, folders, videos and ROS bags segmented and rejected."""

from __future__ import annotations

import sys

from selseg.conventions import DEFAULT_SCORER
from selseg.errors import ArgumentError
from selseg.cli.common import describe_machine, label_map_arg, progress_bar, quiet_arg, size


def add_predict(sub) -> None:
    p = sub.add_parser("predict", help="segment images (palette + raw ids, OoD score, rejected mask, overlay) or "
                                       "videos (an overlay video), from a checkpoint or an exported ONNX graph")
    p.add_argument("--checkpoint", required=True, help="a .ckpt, a shipped network's name (selseg models), or a graph "
                                                       "of selseg export (.onnx, fp32 or int8)")
    p.add_argument("inputs", nargs="*", metavar="INPUT",
                   help="image files or folders; video files (.mp4, .avi, .mov, .mkv, ...) are streamed into "
                        "OUT/NAME_overlay.mp4")
    p.add_argument("--bag", metavar="BAG", help="a ROS 1 .bag or a ROS 2 bag folder (sqlite3 or MCAP) instead of "
                                                "INPUTs: --out is then a bag of the same kind (docs/usage.md, \"ROS bags\")")
    p.add_argument("--topic", action="append", default=[], metavar="TOPIC",
                   help="with --bag: an image topic to segment (sensor_msgs/Image or CompressedImage; repeatable)")
    p.add_argument("--out-format", choices=("rosbag1", "rosbag2-sqlite3", "rosbag2-mcap", "folder"),
                   help="with --bag: the output's kind (default: the input's; folder: image files named by stamp)")
    p.add_argument("--copy-input", action="store_true", help="with --bag: copy the input topics into the output too")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier prediction in --out (its files "
                                                             "removed first; refused without it), or with --bag an "
                                                             "existing output bag whole")
    p.add_argument("--out", required=True)
    p.add_argument("--threshold", type=float, help="reject pixels with score >= this")
    p.add_argument("--coverage", type=float, help="reject to reach this coverage, with the threshold calibrated "
                                                  "by selseg calibrate (CHECKPOINT.calibration.json)")
    p.add_argument("--risk", type=float, metavar="ALPHA",
                   help="reject at the threshold selseg calibrate --risk ALPHA certified (error rate of accepted "
                        "pixels <= ALPHA)")
    p.add_argument("--score", default=DEFAULT_SCORER)
    p.add_argument("--resize", type=int, nargs=2, metavar=("H", "W"))
    p.add_argument("--video", action="store_true",
                   help="folders are frame sequences: each becomes OUT/FOLDER_overlay.mp4 (frames in natural order)")
    p.add_argument("--fps", type=float, help="frame rate of the overlay video (default: a video file's own; 10 for "
                                             "a frame sequence)")
    p.add_argument("--max-frames", type=int, help="stop each video after this many frames")
    p.add_argument("--threads", type=int, help="onnxruntime / torch threads (default: theirs)")
    label_map_arg(p)
    quiet_arg(p)
    p.set_defaults(func=cmd_predict)


def cmd_predict(args) -> int:
    from selseg.api.prediction import predict, predict_videos, split_inputs

    if args.bag is not None:
        return cmd_predict_bag(args)
    if not args.inputs:
        raise ArgumentError("give INPUT images, folders or videos, or --bag BAG --topic TOPIC")
    if args.topic or args.out_format or args.copy_input:
        raise ArgumentError("--topic, --out-format and --copy-input are for --bag")
    images, videos = split_inputs(args.inputs, video=args.video)
    if images and (args.fps is not None or args.max_frames is not None):
        raise ArgumentError("--fps and --max-frames are for videos (video files, or folders with --video)")
    options = dict(out=args.out, threshold=args.threshold, coverage=args.coverage, score=args.score,
                   resize=size(args.resize), threads=args.threads, label_map=args.label_map, risk=args.risk,
                   overwrite=args.overwrite)
    with progress_bar(args.quiet) as progress:
        if images:
            run = predict(args.checkpoint, images, progress=progress, **options)
            print(f"selseg: {len(run.images)} images -> {run.out}")
            return 0
        runs = predict_videos(args.checkpoint, videos, fps=args.fps, max_frames=args.max_frames, progress=progress,
                              **options)
    for run in runs:
        print(f"selseg: {run.source}: {run.frames} frames -> {run.video} ({run.frames_per_second:.1f} frames/s "
              f"overall; network {run.network_frames_per_second:.1f} frames/s, median "
              f"{1000 * run.network_seconds_quantile(0.5):.0f} ms, p95 {1000 * run.network_seconds_quantile(0.95):.0f} ms; "
              f"on {describe_machine(run.machine)})")
        if run.short:
            print(f"selseg: warning: {run.source} announced {run.frames_expected} frames, {run.frames} decoded "
                  f"(a damaged or truncated file?)", file=sys.stderr)
    return 0


def cmd_predict_bag(args) -> int:
    from selseg.api.bag_prediction import predict_bag
    from selseg.deployment.bags import bag_format

    bag_format(args.bag)  # the bag first: a path that is not a bag is named before anything else
    if args.inputs:
        raise ArgumentError("give --bag or INPUTs, not both")
    if args.video or args.fps is not None or args.max_frames is not None:
        raise ArgumentError("--video, --fps and --max-frames are for videos, not --bag")
    with progress_bar(args.quiet) as progress:
        run = predict_bag(args.checkpoint, args.bag, args.topic, out=args.out, out_format=args.out_format,
                          copy_input=args.copy_input, overwrite=args.overwrite, threshold=args.threshold,
                          coverage=args.coverage, risk=args.risk, score=args.score, resize=size(args.resize),
                          threads=args.threads, label_map=args.label_map, progress=progress)
    print(f"selseg: {run.bag}: {run.total_frames} frames ({', '.join(f'{t} {n}' for t, n in run.frames.items())}) -> "
          f"{run.out} ({run.out_format}; {run.frames_per_second:.1f} frames/s overall, network median "
          f"{1000 * sorted(run.network_seconds)[len(run.network_seconds) // 2]:.0f} ms; on "
          f"{describe_machine(run.machine)})")
    for warning in run.warnings:
        print(f"selseg: warning: {warning}", file=sys.stderr)
    return 0
