"""The ``selseg`` command line: parses and wires, nothing else."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from selseg.config import ConfigError
from selseg.data.errors import DatasetError
from selseg.training.run_folder import RunFolderError

USER_ERRORS = (ConfigError, DatasetError, RunFolderError, FileNotFoundError)


def _add_train(sub) -> None:
    p = sub.add_parser("train", help="train a model from a YAML config (every stage, in order)")
    p.add_argument("--config", help="YAML experiment config (see configs/)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set stages.stage1.max_steps=200 (repeatable)")
    p.add_argument("--resume", action="store_true", help="continue the run in the config's run_dir")
    p.add_argument("--run-dir", help="the run folder (overrides run_dir); with --resume and no --config, "
                                     "the run's own config.yaml is used")
    p.add_argument("--no-eval", action="store_true", help="skip the evaluation and report after training")
    p.set_defaults(func=_cmd_train)


def _add_demo(sub) -> None:
    p = sub.add_parser("demo", help="train and evaluate on an embedded synthetic dataset (CPU, minutes)")
    p.add_argument("--out", default="runs/demo", help="run folder (default: runs/demo)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.set_defaults(func=_cmd_demo)


def _add_preview(sub) -> None:
    p = sub.add_parser("preview-augment", help="draw augmented training samples with the OoD label outlined")
    p.add_argument("--config", required=True, help="YAML experiment config (its data and augmentation)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--count", type=int, default=8, help="number of samples (default 8)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_cmd_preview)


def _cmd_preview(args) -> int:
    from selseg.augmentation.preview import augmented_samples, draw_grid
    from selseg.config import load_config

    cfg = load_config(args.config, list(args.overrides))
    out = draw_grid(augmented_samples(cfg, args.count, args.seed), Path(args.out),
                    title=f"{cfg.augmentation.name}: top row in-distribution backgrounds, bottom row OoD backgrounds"
                    if cfg.augmentation.name == "domainmix" else cfg.augmentation.name)
    print(f"selseg: wrote {out}")
    return 0


def _add_export(sub) -> None:
    p = sub.add_parser("export", help="export a checkpoint to ONNX (checked with onnxruntime)")
    p.add_argument("--checkpoint", required=True, help="a selseg checkpoint, e.g. RUN/checkpoints/stage2.ckpt")
    p.add_argument("--out", required=True, help="the .onnx file to write")
    p.add_argument("--height", type=int, default=360, help="example input height (the axes stay dynamic)")
    p.add_argument("--width", type=int, default=480)
    p.set_defaults(func=_cmd_export)


def _cmd_export(args) -> int:
    from selseg.cli.export import export_onnx

    diff = export_onnx(args.checkpoint, args.out, args.height, args.width)
    check = "onnxruntime not installed: not checked" if diff is None else f"max |onnxruntime - torch| = {diff:.2e}"
    print(f"selseg: wrote {args.out} ({check})")
    return 0


def _add_evaluate(sub) -> None:
    p = sub.add_parser("evaluate", help="evaluate a checkpoint on a labelled OoD test folder (images + label PNGs)")
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--images", required=True, help="folder of images")
    p.add_argument("--labels", required=True, help="folder of label PNGs with the images' stems")
    p.add_argument("--ood-id", type=int, default=254, help="label value of OoD pixels (default 254)")
    p.add_argument("--ignore-id", type=int, default=255, help="label value of void pixels (default 255)")
    p.add_argument("--ood-only", action="store_true", help="labels are 0 in-distribution / ood-id / ignore-id, no classes")
    p.add_argument("--resize", type=int, nargs=2, metavar=("H", "W"), help="evaluate at this size (labels nearest)")
    p.add_argument("--score", default="ood_decoder", help="the headline scorer (every scorer is in metrics.json)")
    p.add_argument("--class-table", help="refuse a checkpoint trained on another class table")
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--calibration", help="a calibration file from selseg calibrate: also report the test "
                                         "metrics at its validation-chosen thresholds")
    p.add_argument("--bootstrap", type=int, default=0, metavar="N",
                   help="95%% intervals from N resamples of the images (AUROC, AP, FPR95, best IoU, mIoU)")
    p.add_argument("--examples", type=int, default=0, metavar="N",
                   help="also draw the N worst and N best images by mIoU (examples_worst.png, examples_best.png)")
    p.add_argument("--component-sizes", type=int, nargs=2, default=[500, 100], metavar=("PRED", "GT"),
                   help="SegmentMeIfYouCan size filters in pixels: predicted components below PRED are dropped, "
                        "ground-truth components below GT become void (benchmark: 500 100 AnomalyTrack, "
                        "50 10 ObstacleTrack, at its resolution)")
    p.add_argument("--out", required=True, help="folder for metrics.json")
    p.set_defaults(func=_cmd_evaluate)


def _add_calibrate(sub) -> None:
    p = sub.add_parser("calibrate", help="choose thresholds on a validation set (95%% TPR, target coverages)")
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--images", required=True, help="validation images (generic labelled OoD format)")
    p.add_argument("--labels", required=True)
    p.add_argument("--ood-id", type=int, default=254)
    p.add_argument("--ignore-id", type=int, default=255)
    p.add_argument("--ood-only", action="store_true")
    p.add_argument("--resize", type=int, nargs=2, metavar=("H", "W"))
    p.add_argument("--tpr", type=float, default=0.95)
    p.add_argument("--coverages", type=float, nargs="+", default=[0.9, 0.8, 0.6, 0.4])
    p.add_argument("--out", help="calibration file (default: CHECKPOINT.calibration.json)")
    p.set_defaults(func=_cmd_calibrate)


def _add_predict(sub) -> None:
    p = sub.add_parser("predict", help="segment images: palette + raw ids, OoD score (.npy, PNG), rejected mask, overlay")
    p.add_argument("--checkpoint", required=True)
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="image files or folders")
    p.add_argument("--out", required=True)
    p.add_argument("--threshold", type=float, help="reject pixels with score >= this")
    p.add_argument("--coverage", type=float, help="reject to reach this coverage, with the threshold calibrated "
                                                  "by selseg calibrate (CHECKPOINT.calibration.json)")
    p.add_argument("--score", default="ood_decoder")
    p.add_argument("--resize", type=int, nargs=2, metavar=("H", "W"))
    p.set_defaults(func=_cmd_predict)


def _cmd_predict(args) -> int:
    from selseg.cli.predict import run_predict

    files = run_predict(args.checkpoint, args.inputs, args.out, args.threshold, args.coverage, args.score,
                        tuple(args.resize) if args.resize else None)
    print(f"selseg: {len(files)} images -> {args.out}")
    return 0


def _add_select_hardest(sub) -> None:
    p = sub.add_parser("select-hardest", help="list (and copy) the N images a checkpoint segments worst")
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--images", required=True)
    p.add_argument("--labels", required=True, help="label PNGs (generic labelled format: class ids, --ood-id, --ignore-id)")
    p.add_argument("--count", type=int, required=True)
    p.add_argument("--by", choices=("miou", "pixel_accuracy"), default="miou")
    p.add_argument("--ood-id", type=int, default=254)
    p.add_argument("--ignore-id", type=int, default=255)
    p.add_argument("--resize", type=int, nargs=2, metavar=("H", "W"))
    p.add_argument("--out", required=True, help="JSON file with the chosen images and their scores")
    p.add_argument("--copy-to", help="also copy them as a new images/ + labels/ test set")
    p.set_defaults(func=_cmd_select_hardest)


def _cmd_select_hardest(args) -> int:
    from selseg.cli.select_hardest import run_select_hardest

    chosen = run_select_hardest(args.checkpoint, args.images, args.labels, args.count, args.out, args.by, args.ood_id,
                                args.ignore_id, tuple(args.resize) if args.resize else None, args.copy_to)
    print(f"selseg: {len(chosen)} hardest images by {args.by} -> {args.out}")
    return 0


def _add_compare(sub) -> None:
    p = sub.add_parser("compare", help="Table-I-like markdown, coverage plot and ROC/PR plots of several runs")
    p.add_argument("runs", nargs="+", metavar="RUN", help="run folders or metrics.json files")
    p.add_argument("--out", required=True)
    p.add_argument("--scores", nargs="+", default=["ood_decoder", "max_softmax"])
    p.set_defaults(func=_cmd_compare)


def _cmd_compare(args) -> int:
    from selseg.cli.compare import run_compare

    out = run_compare(args.runs, args.out, tuple(args.scores))
    print(f"selseg: wrote {out}/table.md, {out}/coverage.png, {out}/roc_pr.png")
    return 0


def _cmd_calibrate(args) -> int:
    from selseg.cli.calibrate import run_calibrate

    path = run_calibrate(args.checkpoint, args.images, args.labels, args.ood_id, args.ignore_id, args.ood_only,
                         tuple(args.resize) if args.resize else None, args.tpr, tuple(args.coverages), out=args.out)
    print(f"selseg: wrote {path}")
    return 0


def _cmd_evaluate(args) -> int:
    from selseg.cli.evaluate import run_evaluate

    m = run_evaluate(args.checkpoint, args.images, args.labels, args.out, args.ood_id, args.ignore_id, args.ood_only,
                     tuple(args.resize) if args.resize else None, args.score, args.class_table, args.batch_size,
                     args.calibration, args.bootstrap, args.examples, tuple(args.component_sizes))
    print(f"selseg: {args.score}: OoD best IoU {m['ood']['best_iou']:.3f}, AUROC {m['ood']['auroc']:.3f}, "
          f"AP {m['ood']['ap']:.3f}, FPR95 {m['ood']['fpr95']:.3f}; seg mIoU {m['seg']['miou']:.3f}; "
          f"wrote {Path(args.out) / 'metrics.json'}")
    return 0


def _add_make_testset(sub) -> None:
    p = sub.add_parser("make-ood-testset", help="paste OoD objects (COCO masks or RGBA cut-outs) into test frames")
    p.add_argument("--in-dist", required=True, help="in-distribution dataset root")
    p.add_argument("--format", default="segnet", help="its layout: segnet (CamVid), cityscapes, bdd100k, wilddash")
    p.add_argument("--class-table", help="its class table (default: the format's own)")
    p.add_argument("--split", default="test")
    p.add_argument("--coco-annotations", help="COCO instances_*.json (with --coco-images)")
    p.add_argument("--coco-images", help="the folder of the COCO images")
    p.add_argument("--exclude", nargs="*", help="COCO categories never pasted (default: the driving classes)")
    p.add_argument("--cutouts", help="a folder of RGBA cut-outs (alpha = object), instead of COCO")
    p.add_argument("--shapes-from", metavar="FOLDER", help="natural images cut with random shape masks, instead of "
                                                          "COCO (e.g. the OoD pool, with --shapes-part holdout)")
    p.add_argument("--shapes-part", default="holdout", choices=("all", "train", "holdout"),
                   help="which part of --shapes-from (the fixed CRC32 split of data.ood; default holdout)")
    p.add_argument("--shapes-holdout-fraction", type=float, default=0.2)
    p.add_argument("--shapes-half", type=int, choices=(0, 1), help="only one half of that part (a second fixed rule): "
                                                                  "e.g. 0 for a validation set, 1 for the test set")
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--objects", type=int, nargs=2, default=[1, 2], metavar=("MIN", "MAX"), help="objects per frame")
    p.add_argument("--height", type=float, nargs=2, default=[0.15, 0.4], metavar=("MIN", "MAX"),
                   help="object height as a fraction of the frame height")
    p.add_argument("--ood-id", type=int, default=254)
    p.add_argument("--ignore-id", type=int, default=255)
    p.add_argument("--limit", type=int, help="only the first N frames")
    p.add_argument("--in-dist-pastes", type=float, default=0.0, metavar="FRACTION",
                   help="this share of the pastes are shape cut-outs of other frames of the split, keeping their "
                        "labels: pasted regions that are not OoD, a control for detectors of seams")
    p.set_defaults(func=_cmd_make_testset)


def _cmd_make_testset(args) -> int:
    from selseg.data.formats import format_class_table, labelled_dataset
    from selseg.data.object_sources import CocoSource, ShapeSource, object_source
    from selseg.evaluation.ood_testset import make_ood_testset

    sources = sum(map(bool, (args.cutouts, args.coco_annotations, args.shapes_from)))
    if sources > 1 or (sources == 0 and args.objects[1] > 0):
        raise ConfigError("give one of --coco-annotations JSON --coco-images DIR, --cutouts DIR, --shapes-from DIR "
                          "(or --objects 0 0: the frames and labels alone, e.g. WildDash for the coverage task)")
    if args.coco_annotations and not args.coco_images:
        raise ConfigError("--coco-annotations needs --coco-images")
    table = format_class_table(args.format, args.class_table)
    if max(table.num_classes - 1, 0) >= min(args.ood_id, args.ignore_id):
        raise ConfigError(f"--ood-id/--ignore-id must be above the class ids 0-{table.num_classes - 1}")
    frames = labelled_dataset(args.format, args.in_dist, args.split, table.name)
    frames.scan()
    coco = CocoSource(args.coco_annotations, args.coco_images, args.exclude) if args.coco_annotations else None
    shapes = (ShapeSource(args.shapes_from, args.shapes_part, args.shapes_holdout_fraction, args.shapes_half)
              if args.shapes_from else None)
    objects = object_source(coco, shapes, args.cutouts or None, seed=args.seed)
    out = make_ood_testset(frames, objects, args.out, args.seed, tuple(args.objects), tuple(args.height),
                           args.ood_id, args.ignore_id, args.limit, args.in_dist_pastes)
    print(f"selseg: wrote {out}/images, {out}/labels (OoD id {args.ood_id}, ignore id {args.ignore_id}) "
          f"and {out}/manifest.json")
    return 0


def _cmd_train(args) -> int:
    from selseg.cli.jobs import train_and_report

    config = args.config
    overrides = list(args.overrides)
    if args.run_dir:
        overrides.append(f"run_dir={args.run_dir}")
        if config is None and args.resume:
            config = str(Path(args.run_dir) / "config.yaml")
    if config is None:
        raise ConfigError("selseg train needs --config FILE (or --resume --run-dir RUN)")
    train_and_report(config, overrides, resume=args.resume, evaluate=not args.no_eval)
    return 0


def _cmd_demo(args) -> int:
    from selseg.cli.jobs import run_demo

    run_demo(Path(args.out), list(args.overrides))
    return 0


def _add_experiment(sub) -> None:
    p = sub.add_parser("experiment", help="train and evaluate every row of an experiment file, then summarise "
                                          "(resumable: finished runs and evaluations are kept)")
    p.add_argument("file", help="experiment YAML (see experiments/)")
    p.add_argument("--schedule", help="one of the file's schedules (default: the first, e.g. cpu)")
    p.add_argument("--rows", nargs="+", metavar="ROW", help="only these rows (the summary still shows every row)")
    p.add_argument("--no-train", action="store_true", help="evaluate and summarise the finished runs only")
    p.add_argument("--reevaluate", action="store_true", help="redo calibrations and evaluations (after a metric change)")
    p.add_argument("--examples", type=int, default=0, metavar="N",
                   help="worst/best N images of each row's first seed on its OoD tasks")
    p.add_argument("--publish", metavar="DIR", help="then copy the summary and every metrics.json into DIR (e.g. docs/results)")
    p.set_defaults(func=_cmd_experiment)


def _cmd_experiment(args) -> int:
    from selseg.experiment.run import run_experiment
    from selseg.experiment.spec import load_experiment

    spec = load_experiment(args.file)
    summary = run_experiment(spec, args.schedule, args.rows, train=not args.no_train,
                             reevaluate=args.reevaluate, examples=args.examples)
    print(f"selseg: summary {summary}")
    if args.publish:
        from selseg.experiment.run import publish

        files = publish(spec, summary.parent, Path(args.publish), args.schedule)
        print(f"selseg: {len(files)} files -> {args.publish}")
    return 0


def _add_data(sub) -> None:
    p = sub.add_parser("data", help="dataset tools")
    data_sub = p.add_subparsers(dest="data_command", required=True)
    c = data_sub.add_parser("check", help="validate a dataset in its official layout and summarise it (pairs, "
                                          "frame sizes, label-id histogram)")
    c.add_argument("path", help="dataset root (coco: the instances_*.json file)")
    c.add_argument("--format", required=True, help="segnet (CamVid), cityscapes, bdd100k, wilddash, images "
                                                   "(ImageNet or any image folder), coco")
    c.add_argument("--splits", nargs="+", help="splits to check (default: every split the format has)")
    c.add_argument("--class-table", help="the label maps' class table (default: the format's own)")
    c.add_argument("--verify", default="header", choices=("header", "full"),
                   help="images: open headers (default) or decode every file")
    c.add_argument("--workers", type=int, default=2, help="reader processes (default 2)")
    c.add_argument("--images", help="coco: the image folder (default: ROOT/SPLIT beside ROOT/annotations/)")
    c.add_argument("--json", help="also write the summary to this JSON file")
    c.set_defaults(func=_cmd_data_check)


def _cmd_data_check(args) -> int:
    import json

    from selseg.data.check import check_dataset, format_report, has_errors

    report = check_dataset(args.path, args.format, args.splits, args.class_table, args.verify, args.workers, args.images)
    print(format_report(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    return 1 if has_errors(report) else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="selseg", description="Robust selective segmentation (OoDCon, DomainMix).")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_train(sub)
    _add_demo(sub)
    _add_preview(sub)
    _add_export(sub)
    _add_evaluate(sub)
    _add_make_testset(sub)
    _add_calibrate(sub)
    _add_predict(sub)
    _add_select_hardest(sub)
    _add_compare(sub)
    _add_experiment(sub)
    _add_data(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except USER_ERRORS as err:
        print(f"selseg: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        print(f"selseg: interrupted: {err}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
