"""``selseg experiment``: every row of an experiment file trained, evaluated and summarised."""

from __future__ import annotations

from pathlib import Path

from selseg.cli.common import check_non_negative, config_error, progress_bar, quiet_arg


def add_experiment(sub) -> None:
    p = sub.add_parser("experiment", help="train and evaluate every row of an experiment file, then summarise "
                                          "(resumable: finished runs and evaluations are kept)")
    p.add_argument("file", help="experiment YAML (see experiments/)")
    p.add_argument("--schedule", help="one of the file's schedules (default: the first, e.g. cpu)")
    p.add_argument("--rows", nargs="+", metavar="ROW", help="only these rows (the summary still shows every row)")
    p.add_argument("--seeds", nargs="+", type=int, metavar="S",
                   help="only these seeds of the rows (e.g. --seeds 0: every row's first run)")
    p.add_argument("--tasks", nargs="+", metavar="TASK",
                   help="evaluate only these tasks (the summary still shows every task evaluated so far)")
    only = p.add_mutually_exclusive_group()
    only.add_argument("--no-train", action="store_true",
                      help="evaluate (every task a finished run lacks, or --tasks) and summarise the finished runs only")
    only.add_argument("--summary-only", action="store_true",
                      help="neither train nor evaluate: summarise what is evaluated already (with --publish: publish "
                           "it without starting a run's missing tasks)")
    p.add_argument("--reevaluate", action="store_true", help="redo calibrations and evaluations (after a metric change)")
    p.add_argument("--examples", type=int, default=0, metavar="N",
                   help="worst/best N images of each row's first seed on its OoD tasks")
    p.add_argument("--publish", metavar="DIR", help="then copy the summary and every metrics.json into DIR (e.g. docs/results)")
    p.add_argument("--restore", metavar="DIR",
                   help="first put the evaluations published in DIR back into the runs that hold no training (the "
                        "summary keeps rows whose run folders are gone; a run trained later is re-evaluated)")
    quiet_arg(p)
    p.set_defaults(func=cmd_experiment)


def cmd_experiment(args) -> int:
    from selseg.experiment.run import run_experiment
    from selseg.experiment.spec import load_experiment

    check_non_negative(args.examples, "--examples")
    if args.summary_only and (args.tasks or args.reevaluate or args.examples):
        raise config_error("--summary-only evaluates nothing: drop --tasks, --reevaluate and --examples")
    if args.publish:
        from selseg.api.paths import check_output_folder

        check_output_folder(args.publish, "--publish")
    spec = load_experiment(args.file)
    if args.restore:
        from selseg.experiment.run import check_selection, restore

        check_selection(spec, args.schedule, args.rows, args.tasks)  # a typo writes nothing
        files = restore(spec, Path(args.restore), args.schedule)
        print(f"selseg: {len(files)} published files restored from {args.restore}")
    with progress_bar(args.quiet) as progress:
        summary = run_experiment(spec, args.schedule, args.rows, train=not (args.no_train or args.summary_only),
                                 evaluate=not args.summary_only,
                                 reevaluate=args.reevaluate, examples=args.examples, progress=progress,
                                 seeds=args.seeds, tasks=args.tasks)
    print(f"selseg: summary {summary}")
    if args.publish:
        from selseg.experiment.run import publish

        files = publish(spec, summary.parent, Path(args.publish), args.schedule)
        print(f"selseg: {len(files)} files -> {args.publish}")
    return 0
