"""Every post-hoc score of one row's published evaluations side by side, for docs/results.md.

    .venv/bin/python experiments/scores_table.py docs/results-imagenet --row baseline [--tasks coverage coverage-shifted]
    .venv/bin/python experiments/scores_table.py docs/results-idd-imagenet --row oodcon-domainmix --tasks coverage-idd

Every evaluation computes all the scorers of ``selseg.evaluation.scores`` (and the classwise
ones) beside the row's own score; this prints, per coverage task and seed, the mIoU of the
accepted pixels at 60% coverage [95% bootstrap interval over test images] and the AURC of each
scorer, from ``DIR/ROW/seedS/TASK.json`` (written by ``selseg experiment --publish``), and each
scorer's gain over max-softmax at 60% with whether the two intervals are disjoint.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from selseg.evaluation.result import EvaluationResult, ResultFileError
from selseg.experiment.summary import bootstrap_interval, row_numbers

# (the *_native ones exist in evaluations through a class map, the others in ensembles only)
SCORERS = ["max_softmax", "entropy", "max_logit", "energy", "max_softmax_classwise", "frame_max_softmax",
           "max_softmax_native", "entropy_native", "mutual_information", "ood_decoder", "combined"]
REFERENCE = "max_softmax"


def at_60(result: EvaluationResult, scorer: str) -> tuple[float, list[float] | None, float]:
    """(mIoU at 60% coverage, its interval or None, AURC) of one scorer."""
    numbers = row_numbers(result, scorer, "coverage")
    return numbers["miou@0.6"], bootstrap_interval(result, scorer, "miou@0.6", "coverage"), numbers["aurc"]


def rows(folder: Path, row: str, tasks: list[str]) -> list[str]:
    lines = ["| task | seed | score | mIoU@60% [interval] | AURC | gain over max-softmax | intervals disjoint |",
             "|---|---|---|---|---|---|---|"]
    for task in tasks:
        for path in sorted((folder / row).glob(f"seed*/{task}.json")):
            result = EvaluationResult.read(path)
            ref, ref_interval, _ = at_60(result, REFERENCE)
            for scorer in SCORERS:
                if scorer not in result.scorers:
                    continue
                value, interval, aurc = at_60(result, scorer)
                shown = f"{value:.3f}" + (f" [{interval[0]:.3f}, {interval[1]:.3f}]" if interval else "")
                if scorer == REFERENCE:
                    gain = disjoint = ""
                else:
                    gain = f"{value - ref:+.3f}"
                    disjoint = ("n/a" if not (interval and ref_interval)
                                else "yes" if interval[0] > ref_interval[1] or interval[1] < ref_interval[0] else "no")
                lines.append(f"| {task} | {path.parent.name[4:]} | {scorer} | {shown} | {aurc:.3f} | {gain} | {disjoint} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a published folder, e.g. docs/results-imagenet")
    parser.add_argument("--row", default="baseline")
    parser.add_argument("--tasks", nargs="+", default=["coverage", "coverage-shifted", "coverage-hardest"])
    args = parser.parse_args()
    try:
        lines = rows(args.folder, args.row, args.tasks)
    except (ResultFileError, FileNotFoundError) as err:
        print(f"scores_table: {err}", file=sys.stderr)
        sys.exit(2)
    if len(lines) == 2:
        print(f"scores_table: no {args.folder / args.row}/seed*/TASK.json for the tasks {' '.join(args.tasks)}",
              file=sys.stderr)
        sys.exit(2)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
