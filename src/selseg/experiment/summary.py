"""The experiment summary: per task, one table row per experiment row (mean over seeds, each
seed's value and the bootstrap interval beside it), the coverage plot with every row, and
``summary.json`` with every number the tables show."""

from __future__ import annotations

import json
from pathlib import Path

from selseg.evaluation.calibration import Calibration, tta_label, tta_record
from selseg.evaluation.result import EvaluationResult
from selseg.experiment.restored import is_restored, restored_wall_time

OOD_KEYS = ("best_iou", "val_iou", "auroc", "ap", "fpr95", "siou_gt", "ppv", "mean_f1", "validation.best_iou",
            "validation.ap")
COVERAGE_KEYS = ("miou", "miou@0.9", "miou@0.8", "miou@0.6", "miou@0.4", "aurc", "val_miou@0.6", "validation.miou",
                 "validation.aurc", "augrc", "eaurc", "aupr_error", "aupr_success", "ece", "frames.aurc",
                 "frames.spearman")
FAILURE_KEYS = ("augrc", "eaurc", "aupr_error", "aupr_success", "ece")  # of the row's scorer (metrics.json "failure")


def row_numbers(metrics: EvaluationResult, score: str, kind: str,
                calibration: Calibration | None = None) -> dict[str, float | None]:
    """The summary's numbers of one evaluation, for one scorer; ``validation.*`` are the
    scorer's numbers on the task's validation set, from its calibration file (None without)."""
    block = metrics.block(score)
    cal = block.get("calibrated") or {}
    val = ((calibration.scorers if calibration else {}).get(score) or {}).get("validation") or {}
    if kind == "ood":
        ood = block["ood"]
        comp = ood.get("components") or {}
        return {"best_iou": ood.get("best_iou"), "val_iou": (cal.get("ood_at_val_best_iou") or {}).get("iou"),
                "auroc": ood.get("auroc"), "ap": ood.get("ap"), "fpr95": ood.get("fpr95"),
                "siou_gt": comp.get("siou_gt"), "ppv": comp.get("ppv"), "mean_f1": comp.get("mean_f1"),
                "validation.best_iou": val.get("best_iou"), "validation.ap": val.get("ap")}
    cov = block["coverage"]
    at = cov.get("miou_at") or {}
    return {"miou": metrics.miou, **{f"miou@{c}": at.get(c) for c in ("0.9", "0.8", "0.6", "0.4")},
            "aurc": cov.get("aurc"), "val_miou@0.6": ((cal.get("coverage") or {}).get("0.6") or {}).get("miou"),
            "validation.miou": val.get("miou"), "validation.aurc": val.get("aurc"),
            **{k: (block.get("failure") or {}).get(k) for k in FAILURE_KEYS},
            **{f"frames.{k}": ((block.get("failure") or {}).get("frames") or {}).get(k) for k in ("aurc", "spearman")}}


def _read_calibration(folder: Path) -> Calibration | None:
    path = folder / "calibration.json"
    return Calibration.read(path) if path.is_file() else None


def runs_label(entry: dict, short: bool = False) -> str:
    """What a summary entry averages: "2 seeds", "ensemble of 2", with the test-time
    augmentation's views ("1 seed, TTA flip x 3 scales"); ``short``: a bare seed count."""
    n = len(entry["seeds"])
    label = (f"ensemble of {len(entry['members'])}" if entry.get("members")
             else str(n) if short and not entry.get("tta") else f"{n} seed{'s' * (n > 1)}")
    tta = entry.get("tta")
    if tta:
        label += f", TTA {tta_label(tta)}"
    return label


def _mean(values: list) -> float | None:
    v = [x for x in values if x is not None]
    return sum(v) / len(v) if v else None


def _cell(mean, values, interval) -> str:
    if mean is None:
        return "n/a"
    text = f"{mean:.3f}"
    if len(values) > 1:
        text += " (" + ", ".join("n/a" if v is None else f"{v:.3f}" for v in values) + ")"
    if interval:
        text += f" [{interval[0]:.3f}, {interval[1]:.3f}]"
    return text


def bootstrap_interval(metrics: EvaluationResult, score: str, key: str, kind: str):
    """The 95% bootstrap interval of one of :func:`row_numbers`' keys for one scorer, or None."""
    boot = metrics.bootstrap or {}
    if kind == "ood":
        return ((boot.get("ood") or {}).get(score) or {}).get(key)
    return (((boot.get("coverage") or {}).get(score) or {}).get(key)) if key != "miou" else boot.get("seg.miou")


class _Evaluations:
    """Each run's metrics.json of a task, read once per summary (a grouped task is read for its
    pooled table and for every group's)."""

    def __init__(self, row_runs: dict) -> None:
        self.row_runs = row_runs
        self._read: dict[Path, EvaluationResult] = {}

    def of(self, row, task_name: str) -> list:
        """(run, EvaluationResult) of the row's evaluated runs."""
        out = []
        for run in self.row_runs[row.name]:
            path = run.path / "eval" / task_name / "metrics.json"
            if path not in self._read and path.is_file():
                self._read[path] = EvaluationResult.read(path)
            if path in self._read:
                out.append((run, self._read[path]))
        return out


def _groups(spec, evaluations: _Evaluations, task_name: str) -> list[str]:
    """The groups the evaluations of a grouped task report, in order."""
    found: dict[str, None] = {}
    for row in spec.rows:
        for _, metrics in evaluations.of(row, task_name):
            found.update(dict.fromkeys(metrics.groups or {}))
    return list(found)


def collect(spec, row_runs: dict, left_out: list[str] | None = None) -> dict:
    """{task: {row: {"numbers": {key: mean}, "seeds": {key: [per seed]}, "interval": {...},
    "wall_time_s": [...], "score": ...}}} over the runs that have been evaluated; a task with
    ``group_by`` also gives one table per group, as ``TASK/GROUP``. ``left_out`` (when given)
    receives a line for each evaluation that holds no numbers for its row's scorer."""
    out: dict = {}
    evaluations = _Evaluations(row_runs)
    for task_name, task in spec.tasks.items():
        out[task_name] = _table(spec, evaluations, task_name, task, None, left_out)
        if task.group_by is not None:
            for group in _groups(spec, evaluations, task_name):
                out[f"{task_name}/{group}"] = _table(spec, evaluations, task_name, task, group)
    return out


def _remedy(run, row, task_name: str) -> str:
    if is_restored(run.path / "eval" / task_name):
        return "restored from numbers published before the scorer existed: only an evaluation of the trained row has them"
    return (f"evaluated before the scorer existed: `selseg experiment ... --no-train --reevaluate "
            f"--rows {row.scores_of or row.name} --seeds {run.seed} --tasks {task_name}` computes them")


def _table(spec, evaluations: _Evaluations, task_name: str, task, group: str | None,
           left_out: list[str] | None = None) -> dict:
    keys = OOD_KEYS if task.kind == "ood" else COVERAGE_KEYS
    table = {}
    for row in spec.rows:
        evaluated = evaluations.of(row, task_name)
        # restored published numbers count only while the run holds no training of its own (a
        # trained run's own evaluation replaces them)
        evaluated = [(run, m) for run, m in evaluated
                     if not (run.folder.config_path.is_file() and is_restored(run.path / "eval" / task_name))]
        # an evaluation made before the row's scorer existed (a classwise or frame score, in an
        # older or restored evaluation) has no numbers for it: named, not silently dropped
        if left_out is not None:
            left_out += [f"{row.name} seed {run.seed} {task_name}: {run.path / 'eval' / task_name / 'metrics.json'} "
                         f"has no numbers for scorer {row.score!r} ({_remedy(run, row, task_name)})"
                         for run, m in evaluated if row.score not in m.scorers]
        evaluated = [(run, m) for run, m in evaluated if row.score in m.scorers]
        if group is not None:  # the group's numbers (no validation numbers, no intervals: the set is pooled)
            evaluated = [(run, m.group(group)) for run, m in evaluated if group in (m.groups or {})]
        if not evaluated:
            continue
        per_seed = [row_numbers(m, row.score, task.kind,
                                _read_calibration(run.path / "eval" / task_name) if group is None else None)
                    for run, m in evaluated]
        first = evaluated[0][1]
        table[row.name] = {
            "score": row.score, "group": row.group, "seeds": [run.seed for run, _ in evaluated],
            # an ensemble row: the seeds of the runs it averages (one evaluation)
            "members": [m.seed for m in evaluated[0][0].members] if len(evaluated[0][0].members) > 1 else None,
            "tta": tta_record(evaluated[0][0].tta),  # the views of a tta (or test-time-augmented ensemble) row
            # a validation number missing for one seed leaves no mean: rows are chosen by them
            "numbers": {k: None if k.startswith("validation.") and any(p[k] is None for p in per_seed)
                        else _mean([p[k] for p in per_seed]) for k in keys},
            "per_seed": {k: [p[k] for p in per_seed] for k in keys},
            "interval_seed0": {k: bootstrap_interval(first, row.score, k, task.kind) for k in keys},
            "wall_time_s": [(run.folder.status() or {}).get("wall_time_s") or restored_wall_time(run.path)
                            for run, _ in evaluated],
            "curve": first.block(row.score)["coverage"].get("curve") if task.kind == "coverage" else None,
            "metrics": [str(run.path / "eval" / task_name / "metrics.json") for run, _ in evaluated],
        }
    return table


HEADERS = {"best_iou": "best IoU (test-chosen)", "val_iou": "IoU (val-chosen thr.)", "auroc": "AUROC", "ap": "AP",
           "fpr95": "FPR95", "siou_gt": "sIoU gt", "ppv": "PPV", "mean_f1": "mean F1", "miou": "mIoU", "miou@0.9": "mIoU@90%", "miou@0.8": "mIoU@80%", "miou@0.6": "mIoU@60%",
           "miou@0.4": "mIoU@40%", "aurc": "AURC", "val_miou@0.6": "mIoU @ val-chosen 60% thr.",
           "validation.best_iou": "validation set: best IoU", "validation.ap": "validation set: AP",
           "validation.miou": "validation set: mIoU", "validation.aurc": "validation set: AURC",
           "augrc": "AUGRC", "eaurc": "E-AURC", "aupr_error": "AUPR-error", "aupr_success": "AUPR-success",
           "ece": "ECE (1 - score)", "frames.aurc": "frame AURC", "frames.spearman": "frame score-risk Spearman"}


def _band(entry: dict) -> tuple[list[float], list[float], list[float]] | None:
    """(coverages, lower, upper) of the first seed's 95% intervals at 100% and the reported
    coverages, where the evaluation has them."""
    intervals = entry["interval_seed0"]
    points = [(1.0, intervals.get("miou"))] + [(float(k.split("@")[1]), intervals.get(k))
                                               for k in ("miou@0.9", "miou@0.8", "miou@0.6", "miou@0.4")]
    points = [(c, i) for c, i in points if i]
    if len(points) < 2:
        return None
    return [c for c, _ in points], [i[0] for _, i in points], [i[1] for _, i in points]


def plot_coverage_panels(table: dict, path: Path, title: str) -> Path:
    """mIoU against coverage: the main rows (Table I and the combined scores) in one panel, the
    ablations in another, legends outside the axes, the first seed's 95% intervals as bands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [(g, {n: e for n, e in table.items() if e["group"] == g and e["curve"]}) for g in ("main", "ablation")]
    panels = [(g, rows) for g, rows in panels if rows]
    if not panels:
        return path  # no curve to draw
    fig, axes = plt.subplots(1, len(panels), figsize=(7.2 * len(panels), 4.4), squeeze=False)
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (group, rows) in zip(axes[0], panels):
        for i, (name, entry) in enumerate(rows.items()):
            colour, style = cycle[i % len(cycle)], ("-", "--", "-.", ":")[i // len(cycle) % 4]
            curve = entry["curve"]
            runs = runs_label(entry)
            ax.plot([p["coverage"] for p in curve], [p["miou"] for p in curve], style, color=colour, lw=1.3,
                    label=f"{name} ({entry['score']}, {runs})")
            band = _band(entry)
            if band:
                ax.fill_between(band[0], band[1], band[2], color=colour, alpha=0.12, lw=0)
        ax.set(xlabel="coverage (fraction of labelled pixels accepted)", ylabel="mIoU of accepted pixels",
               title="Table-I rows and combined scores" if group == "main" else "ablations")
        ax.set_xlim(1.02, 0.08)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0, frameon=False)
    fig.suptitle(title + " (curves and bands: the first seed; bands: its 95% bootstrap interval)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return path


def write_summary(spec, out: Path, row_runs: dict, log=print) -> Path:
    """Writes summary.md, summary.json and the coverage plots into ``out``; each evaluation
    left out for want of its row's scorer gets a line to ``log`` and in summary.md."""
    left_out: list[str] = []
    data = collect(spec, row_runs, left_out)
    for line in left_out:
        log(f"selseg experiment: left out of the summary: {line}")
    lines = [f"# {spec.name}", "", "Cells: mean over seeds (each seed's value) [95% bootstrap interval over the "
             "test images, first seed]. Lower is better for FPR95, AURC, AUGRC, E-AURC and ECE; the failure columns "
             "(AUGRC ... ECE) rank misclassified pixels by the row's score.", ""]
    for task_name, table in data.items():
        task = spec.tasks[task_name.split("/")[0]]
        keys = OOD_KEYS if task.kind == "ood" else COVERAGE_KEYS
        title = (f"## {task_name}: {task.kind} on {task.test} (thresholds calibrated on {task.calibrate})"
                 if "/" not in task_name else
                 f"## {task_name}: {task.kind} on the {task.group_by} {task_name.split('/', 1)[1]!r} frames of {task.test}")
        lines += [title, "",
                  "| row | score | seeds | " + " | ".join(HEADERS[k] for k in keys) + " | train wall time |",
                  "|---" * (len(keys) + 4) + "|"]
        for name, entry in table.items():
            cells = [_cell(entry["numbers"][k], entry["per_seed"][k], entry["interval_seed0"][k]) for k in keys]
            walls = [w for w in entry["wall_time_s"] if w is not None]
            wall = f"{sum(walls) / len(walls) / 60:.1f} min" if walls else "n/a"
            seeds = runs_label(entry, short=True)
            lines.append(f"| {name} | {entry['score']} | {seeds} | " + " | ".join(cells) + f" | {wall} |")
        lines.append("")
        if task.kind == "coverage" and table:
            figure = f"coverage_{task_name.replace('/', '_')}.png"
            if plot_coverage_panels(table, out / figure, f"{spec.name}: {task_name} ({task.test})").is_file():
                lines += [f"![coverage]({figure})", ""]
    if left_out:
        lines += ["## Left out", "", "Evaluations with no numbers for their row's scorer (no cell above counts them):",
                  "", *[f"* {line}" for line in left_out], ""]
    (out / "summary.md").write_text("\n".join(lines))
    (out / "summary.json").write_text(json.dumps(data, indent=2))
    return out / "summary.md"
