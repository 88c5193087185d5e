"""The ``selseg`` command line: one sub-command per module of ``selseg.cli``, parsed and wired
here, nothing else."""

from __future__ import annotations

import argparse
import sys

from selseg.cli.benchmark import add_benchmark
from selseg.cli.calibrate import add_calibrate
from selseg.cli.common import user_errors
from selseg.cli.compare import add_compare
from selseg.cli.data import add_data
from selseg.cli.evaluate import add_evaluate
from selseg.cli.experiment import add_experiment
from selseg.cli.export import add_export
from selseg.cli.predict import add_predict
from selseg.cli.preview import add_preview
from selseg.cli.select import add_select_for_labelling, add_select_hardest
from selseg.cli.testsets import add_make_shifted, add_make_testset
from selseg.cli.train import add_demo, add_train
from selseg.cli.weights import add_weights
from selseg.cli.models import add_export_weights, add_models


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="selseg", description="Robust selective segmentation (OoDCon, DomainMix).")
    sub = parser.add_subparsers(dest="command", required=True)
    add_train(sub)
    add_demo(sub)
    add_preview(sub)
    add_export(sub)
    add_evaluate(sub)
    add_make_testset(sub)
    add_make_shifted(sub)
    add_calibrate(sub)
    add_predict(sub)
    add_select_hardest(sub)
    add_select_for_labelling(sub)
    add_compare(sub)
    add_benchmark(sub)
    add_experiment(sub)
    add_data(sub)
    add_weights(sub)
    add_models(sub)
    add_export_weights(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    errors = user_errors()
    try:
        return args.func(args)
    except errors as err:
        print(f"selseg: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:  # a training stopped by Ctrl-C / SIGTERM says which (128 + signal)
        print(f"selseg: interrupted: {err}", file=sys.stderr)
        return 128 + (getattr(err, "signum", None) or 2)


if __name__ == "__main__":
    sys.exit(main())
