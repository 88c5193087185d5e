"""``selseg train`` and ``selseg demo``."""

from __future__ import annotations

from pathlib import Path

from selseg.cli.common import config_error, progress_bar, quiet_arg


def add_train(sub) -> None:
    p = sub.add_parser("train", help="train a model from a YAML config (every stage, in order)")
    p.add_argument("--config", help="YAML experiment config (see configs/)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set stages.stage1.max_steps=200 (repeatable)")
    p.add_argument("--resume", action="store_true", help="continue the run in the config's run_dir")
    p.add_argument("--run-dir", help="the run folder (overrides run_dir); with --resume and no --config, "
                                     "the run's own config.yaml is used")
    p.add_argument("--no-eval", action="store_true", help="skip the evaluation and report after training")
    p.add_argument("--verbose", action="store_true",
                   help="Lightning's model table and the dependencies' warnings (off by default)")
    quiet_arg(p)
    p.set_defaults(func=cmd_train)


def add_demo(sub) -> None:
    p = sub.add_parser("demo", help="train and evaluate on an embedded synthetic dataset (CPU, minutes)")
    p.add_argument("--out", default="runs/demo", help="run folder (default: runs/demo)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    quiet_arg(p)
    p.set_defaults(func=cmd_demo)


def report_run(run) -> None:
    if run.already_finished:
        print(f"selseg: {run.run_dir} is finished (every stage done): nothing to resume, nothing changed")
    elif run.metrics is not None:
        print(f"selseg: report {run.run_dir / 'report.md'}, metrics {run.run_dir / 'metrics.json'}, "
              f"figures {run.run_dir}/*.png")
    print(f"selseg: run folder {run.run_dir} (checkpoints in {run.run_dir / 'checkpoints'})")


def cmd_train(args) -> int:
    from selseg.api import train
    from selseg.training.runner import is_global_zero

    config = args.config
    if config is None and args.resume and args.run_dir:
        config = str(Path(args.run_dir) / "config.yaml")
    if config is None:
        raise config_error("selseg train needs --config FILE (or --resume --run-dir RUN)")
    overrides = [*args.overrides, *(["trainer.enable_progress_bar=false"] if args.quiet else []),
                 *(["trainer.verbose=true"] if args.verbose else [])]
    with progress_bar(args.quiet) as progress:
        run = train(config, overrides=overrides, run_dir=args.run_dir, resume=args.resume, evaluate=not args.no_eval,
                    progress=progress)
    if is_global_zero():
        report_run(run)
    return 0


def cmd_demo(args) -> int:
    from selseg.api import run_demo

    overrides = [*args.overrides, *(["trainer.enable_progress_bar=false"] if args.quiet else [])]
    with progress_bar(args.quiet) as progress:
        run = run_demo(Path(args.out), overrides=overrides, progress=progress)
    report_run(run)
    return 0
