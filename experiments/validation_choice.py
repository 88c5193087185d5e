"""The rejection score a user would pick on the validation set, and what it gives on test
(issue 16): every (row, scorer) of an experiment's runs ranked by its mIoU at a coverage on the
validation set, beside its published test numbers, so that "the best score" is chosen without
looking at the test set.

    # each run evaluated on the validation set (every scorer is in its metrics.json):
    selseg evaluate --checkpoint RUN/checkpoints/stage1.ckpt --images VAL/images --labels VAL/labels \\
        --calibration RUN/eval/coverage-shifted/calibration.json --out VALDIR/ROW/seedS ...
    .venv/bin/python experiments/validation_choice.py VALDIR docs/results-scratch-shift-2026-12-18 \\
        --task coverage-shifted [--coverage 0.6] [--reference baseline:max_softmax] [--seed 0]

``VALDIR/ROW/seedS/metrics.json`` are the validation evaluations, ``TEST/ROW/seedS/TASK.json``
the published test evaluations (``selseg experiment --publish``). The choice is made among the
runs of ``--seed``; the chosen (row, scorer) is then shown on every seed the test folder has.
Classwise and combined scorers use the calibration made on the same validation set, so their
validation numbers are in-sample for their per-class CDFs and normalisation.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from selseg.cli.script import one_line_errors
from selseg.evaluation.result import EvaluationResult
from selseg.experiment.summary import bootstrap_interval, row_numbers


def _at(path: Path, scorer: str, coverage: float) -> tuple[float, list[float] | None]:
    """(mIoU of the accepted pixels at ``coverage``, its interval or None) of one scorer of the
    evaluation in ``path``."""
    result, key = EvaluationResult.read(path), f"miou@{coverage:g}"
    if scorer not in result.scorers:
        raise ValueError(f"{path}: no scorer {scorer!r} (it has {sorted(result.scorers)})")
    value = row_numbers(result, scorer, "coverage").get(key)
    if value is None:
        raise ValueError(f"{path}: no mIoU at coverage {coverage:g} for {scorer} (reported: 0.9, 0.8, 0.6, 0.4)")
    return value, bootstrap_interval(result, scorer, key, "coverage")


def _interval(interval) -> str:
    return f" [{interval[0]:.3f}, {interval[1]:.3f}]" if interval else ""


def _disjoint(a, b) -> str:
    if not (a and b):
        return "n/a"
    return "yes" if a[0] > b[1] or a[1] < b[0] else "no"


def candidates(validation: Path, test: Path, task: str, coverage: float, seed: int) -> list[dict]:
    """(row, scorer, validation value, test value, test interval) of every run of ``seed``
    evaluated in both folders, every scorer both evaluations have; best on validation first."""
    out = []
    for val_path in sorted(validation.glob(f"*/seed{seed}/metrics.json")):
        row = val_path.parent.parent.name
        test_path = test / row / f"seed{seed}" / f"{task}.json"
        if not test_path.is_file():
            continue
        both = set(EvaluationResult.read(val_path).scorers) & set(EvaluationResult.read(test_path).scorers)
        for scorer in sorted(both):
            value, interval = _at(test_path, scorer, coverage)
            out.append({"row": row, "scorer": scorer, "validation": _at(val_path, scorer, coverage)[0],
                        "test": value, "interval": interval})
    if not out:
        raise ValueError(f"no run of seed {seed} is in both {validation} (ROW/seed{seed}/metrics.json) and "
                         f"{test} (ROW/seed{seed}/{task}.json)")
    return sorted(out, key=lambda c: -c["validation"])


def report(validation: Path, test: Path, task: str, coverage: float = 0.6, reference: str = "baseline:max_softmax",
           seed: int = 0) -> list[str]:
    """The markdown lines: every candidate ranked on validation, then the validation choice on
    test against the reference (row:scorer) on every seed the test folder has of both."""
    ref_row, _, ref_scorer = reference.partition(":")
    ranked = candidates(validation, test, task, coverage, seed)
    pct = f"{coverage:.0%}"
    lines = [f"| rank on validation | row | score | validation mIoU@{pct} | test mIoU@{pct} [interval] |",
             "|---|---|---|---|---|"]
    lines += [f"| {i} | {c['row']} | {c['scorer']} | {c['validation']:.3f} | {c['test']:.3f}{_interval(c['interval'])} |"
              for i, c in enumerate(ranked, 1)]
    chosen = ranked[0]
    lines += ["", f"Chosen on validation (seed {seed}): {chosen['row']} {chosen['scorer']}; on test, against "
              f"{ref_row} {ref_scorer}:", "",
              f"| seed | chosen: test mIoU@{pct} | {ref_row} {ref_scorer} | gain | intervals disjoint |",
              "|---|---|---|---|---|"]
    seeds = sorted(int(p.parent.name[4:]) for p in (test / chosen["row"]).glob(f"seed*/{task}.json"))
    for s in seeds:
        ref_path = test / ref_row / f"seed{s}" / f"{task}.json"
        if not ref_path.is_file():
            continue
        value, interval = _at(test / chosen["row"] / f"seed{s}" / f"{task}.json", chosen["scorer"], coverage)
        ref, ref_interval = _at(ref_path, ref_scorer, coverage)
        lines.append(f"| {s} | {value:.3f}{_interval(interval)} | {ref:.3f}{_interval(ref_interval)} | "
                     f"{value - ref:+.3f} | {_disjoint(interval, ref_interval)} |")
    return lines


def run() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("validation", type=Path, help="folder of ROW/seedS/metrics.json on the validation set")
    parser.add_argument("test", type=Path, help="published folder of ROW/seedS/TASK.json")
    parser.add_argument("--task", default="coverage-shifted")
    parser.add_argument("--coverage", type=float, default=0.6, help="one of 0.9, 0.8, 0.6, 0.4")
    parser.add_argument("--reference", default="baseline:max_softmax", help="ROW:SCORER to compare with")
    parser.add_argument("--seed", type=int, default=0, help="the runs the choice is made among")
    args = parser.parse_args()
    if ":" not in args.reference:
        raise SystemExit(f"--reference {args.reference!r}: ROW:SCORER, e.g. baseline:max_softmax")
    try:
        lines = report(args.validation, args.test, args.task, args.coverage, args.reference, args.seed)
    except (ValueError, FileNotFoundError) as err:  # ResultFileError is a ValueError
        raise SystemExit(str(err)) from None
    print("\n".join(lines))


def main() -> None:
    """:func:`run`, its input problems as one line on stderr and exit status 2."""
    one_line_errors(run, "validation_choice")


if __name__ == "__main__":
    main()
