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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="selseg", description="Robust selective segmentation (OoDCon, DomainMix).")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_train(sub)
    _add_demo(sub)
    _add_preview(sub)
    _add_export(sub)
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
