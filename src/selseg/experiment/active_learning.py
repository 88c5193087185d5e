"""The paper's future work as an experiment: a network trained in one domain chooses which
frames of a new domain to send for labels, is fine-tuned on them, and is measured on held-out
frames of that domain, round after round, for each selection rule.

For each rule and seed, round ``r`` asks the network of round ``r - 1`` (round 1: the start
checkpoint) for ``rounds[r] - rounds[r - 1]`` more frames of the pool (never one it already
has: :func:`~selseg.api.labelling.select_for_labelling` with ``exclude``), then fine-tunes the
*start* checkpoint on every frame labelled so far (the fine-tuning config, e.g.
``configs/camvid/finetune_idd.yaml``, through its class map) and evaluates the result on the
test set. Every step writes its files under ``out/RULE/seedS/labelledK/`` (``queue.json``,
``labelled.txt``, ``run/``, ``eval/metrics.json``); a step whose files are there is not done
again, so an interrupted loop continues where it stopped.
"""

from __future__ import annotations

import csv
import io
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from selseg.api.evaluation import evaluate_checkpoint
from selseg.api.labelling import pool_frames, select_for_labelling
from selseg.api.training import train
from selseg.data.errors import DatasetError
from selseg.data.frame_list import read_frame_list
from selseg.data.split_test_set import SplitTestSet
from selseg.evaluation.frame_selection import SELECTION_RULES
from selseg.evaluation.result import EvaluationResult
from selseg.files import atomic_write_text
from selseg.progress import ProgressCallback
from selseg.provenance import command_line, git_commit

CURVE_FIELDS = ("rule", "seed", "labelled", "miou", "miou_lo", "miou_hi", "miou_at", "miou_at_lo", "miou_at_hi",
                "aurc", "aurc_lo", "aurc_hi", "select_s", "train_s", "eval_s")


@dataclass(frozen=True)
class LoopPlan:
    """What the loop runs.

    Attributes:
        checkpoint: the network every round fine-tunes from (trained in the first domain).
        config: the fine-tuning config (its data names the labelled split the pool's frames are
            frames of; ``model.init_checkpoint`` and ``data.in_dist.train_frames`` are set here).
        pool: a folder of the new domain's unlabelled frames, named as frames of that split.
        test_set: the held-out frames, ``FORMAT:ROOT:SPLIT[:PART]``; none of them may be in the pool.
        out: the experiment folder.
        rounds: labelled frames after each round, increasing.
        score, coverage: the pixel score the rules read, and the coverage of ``rejected-share``'s
            threshold (the pool's own quantile) and of the reported ``miou_at``.
        label_map: the network's classes into the test set's (e.g. ``camvid:idd_level1``).
        overrides: ``key=value`` for the fine-tuning config (e.g. the start network's backbone).
    """

    checkpoint: str
    config: str
    pool: str
    test_set: str
    out: str
    rounds: tuple[int, ...] = (25, 50, 100, 200)
    rules: tuple[str, ...] = ("random", "rejected-share")
    seeds: tuple[int, ...] = (0,)
    score: str = "max_softmax"
    coverage: float = 0.6
    resize: tuple[int, int] | None = None
    label_map: str | None = None
    overrides: tuple[str, ...] = ()
    bootstrap: int = 1000
    candidates: float = 4.0

    def check(self) -> None:
        bad = [r for r in self.rules if r not in SELECTION_RULES]
        if bad:
            raise ValueError(f"rules {bad} are not among {list(SELECTION_RULES)}")
        if not self.rounds or any(b <= a for a, b in zip((0, *self.rounds), self.rounds)):
            raise ValueError(f"rounds {list(self.rounds)} must be labelled-frame counts > 0, increasing")


def check_pool_apart_from_test(pool: str | Path, pool_names: list[str], test_set: str) -> None:
    """A DatasetError when a frame of the pool (``pool_names``, by file stem) is a frame of the test set."""
    test = SplitTestSet(test_set)
    names = {test.data.name_of(p) for p in test.pairs}
    shared = sorted(n for n in pool_names if Path(n).stem in names)
    if shared:
        raise DatasetError(f"{pool}: {len(shared)} frames of the pool are frames of the test set {test_set} "
                           f"(e.g. {shared[0]}): the loop would train on what it is measured on")


def _metrics_row(result: EvaluationResult, score: str, coverage: float) -> dict:
    cov = result.scorers[score]["coverage"]
    boot = result.bootstrap or {}
    band = (boot.get("coverage") or {}).get(score, {})
    miou_ci = boot.get("seg.miou") or [None, None]
    at_ci = band.get(f"miou@{coverage:g}") or [None, None]
    aurc_ci = band.get("aurc") or [None, None]
    return {"miou": result.seg["miou"], "miou_lo": miou_ci[0], "miou_hi": miou_ci[1],
            "miou_at": cov["miou_at"][f"{coverage:g}"], "miou_at_lo": at_ci[0], "miou_at_hi": at_ci[1],
            "aurc": cov["aurc"], "aurc_lo": aurc_ci[0], "aurc_hi": aurc_ci[1]}


def _evaluate(plan: LoopPlan, checkpoint: str | Path, folder: Path) -> tuple[EvaluationResult, float]:
    if (folder / "metrics.json").is_file():
        result = EvaluationResult.read(folder)
        return result, float((result.manifest or {}).get("wall_time_s") or 0.0)
    start = time.time()
    result = evaluate_checkpoint(str(checkpoint), test_set=plan.test_set, out=folder, resize=plan.resize,
                                 label_map=plan.label_map, bootstrap=plan.bootstrap, score=plan.score)
    return result, round(time.time() - start, 1)


def run_active_learning(plan: LoopPlan, progress: ProgressCallback | None = None,
                        log=print, summary_only: bool = False) -> list[dict]:
    """Runs (or continues) every rule x seed x round of ``plan``; writes ``curves.csv``,
    ``curves.json`` and ``curves.png`` under ``plan.out`` (after every round) and returns the
    rows: the start network's at 0 labelled frames, then one per rule, seed and labelled count.
    ``summary_only``: start nothing; the curves of the rounds already evaluated (each chain up to
    its first unfinished round), e.g. after a loop was stopped with some chains further on."""
    plan.check()
    out = Path(plan.out)
    _, pool_names = pool_frames(plan.pool)  # listed once: the overlap check and the size check read it
    check_pool_apart_from_test(plan.pool, pool_names, plan.test_set)
    pool_size = len(pool_names)
    if plan.rounds[-1] > pool_size:
        raise DatasetError(f"{plan.pool}: {pool_size} frames, fewer than the last round's {plan.rounds[-1]}")
    if summary_only and not (out / "start" / "eval" / "metrics.json").is_file():
        raise DatasetError(f"{out}: the start network is not evaluated: nothing to summarise")
    out.mkdir(parents=True, exist_ok=True)  # after the checks: a refused plan leaves no folder behind
    start_result, start_eval = _evaluate(plan, plan.checkpoint, out / "start" / "eval")
    rows = [{"rule": "start", "seed": None, "labelled": 0, **_metrics_row(start_result, plan.score, plan.coverage),
             "select_s": 0.0, "train_s": 0.0, "eval_s": start_eval}]
    log(f"start network: mIoU {rows[0]['miou']:.3f}, mIoU@{plan.coverage:g} {rows[0]['miou_at']:.3f}")
    # round after round, every (rule, seed) chain in turn: a loop cut short has every rule's early rounds
    chains = {(rule, seed): ([], plan.checkpoint) for rule in plan.rules for seed in plan.seeds}
    for count in plan.rounds:
        for (rule, seed), (labelled, network) in chains.items():
            folder = out / rule / f"seed{seed}" / f"labelled{count:04d}"
            if summary_only and (network is None or not (folder / "eval" / "metrics.json").is_file()):
                chains[(rule, seed)] = (labelled, None)  # the chain ends at its first unfinished round
                continue
            folder.mkdir(parents=True, exist_ok=True)
            queue = folder / "queue.json"
            if not queue.is_file():
                select_for_labelling(network, pool=plan.pool, count=count - len(labelled), out=queue, rule=rule,
                                     score=plan.score, coverage=plan.coverage, resize=plan.resize,
                                     label_map=plan.label_map, seed=seed, candidates=plan.candidates,
                                     exclude=labelled, progress=progress)
            record = json.loads(queue.read_text())
            labelled = labelled + read_frame_list(queue)
            frames = folder / "labelled.txt"
            atomic_write_text(frames, "".join(f"{name}\n" for name in labelled))
            run = folder / "run"
            outcome = train(plan.config, overrides=[*plan.overrides, f"model.init_checkpoint={plan.checkpoint}",
                                                    f"data.in_dist.train_frames={frames}", f"seed={seed}"],
                            run_dir=run, resume=(run / "status.json").is_file(), evaluate=False)
            result, eval_s = _evaluate(plan, outcome.checkpoint, folder / "eval")
            row = {"rule": rule, "seed": seed, "labelled": count, **_metrics_row(result, plan.score, plan.coverage),
                   "select_s": record["manifest"]["wall_time_s"], "train_s": outcome.wall_time_s, "eval_s": eval_s}
            rows.append(row)
            log(f"{rule} seed {seed}: {count} labelled: mIoU {row['miou']:.3f}, mIoU@{plan.coverage:g} "
                f"{row['miou_at']:.3f} (select {row['select_s']:.0f} s, train {row['train_s']:.0f} s, "
                f"evaluate {row['eval_s']:.0f} s)")
            chains[(rule, seed)] = (labelled, outcome.checkpoint)
            write_curves(rows, out, plan)
    write_curves(rows, out, plan)
    return _ordered(rows, plan)


def _ordered(rows: list[dict], plan: LoopPlan) -> list[dict]:
    """The start row, then by rule (the plan's order), seed and labelled count."""
    return sorted(rows, key=lambda r: (-1 if r["rule"] == "start" else plan.rules.index(r["rule"]), r["seed"] or 0,
                                       r["labelled"]))


def publish_loop(out: str | Path, target: str | Path) -> list[Path]:
    """Copies a loop's curves (``curves.csv``, ``.json``, ``.png``), each round's queue and
    evaluation (``RULE/seedS/labelledK.json``, compact; ``RULE/seedS/labelledK.queue.json``) and the
    start network's (``start.json``) into ``target`` (e.g. a docs folder to commit)."""
    out, target = Path(out), Path(target)
    if not (out / "curves.json").is_file():
        raise DatasetError(f"{out}: no curves.json (not an active-learning loop's folder, or not run yet)")
    target.mkdir(parents=True, exist_ok=True)
    written = []
    for name in ("curves.csv", "curves.json", "curves.png"):
        written.append(target / name)
        written[-1].write_bytes((out / name).read_bytes())

    def compact(source: Path, dest: Path) -> None:
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_text(json.dumps(json.loads(source.read_text()), separators=(",", ":")))
        written.append(dest)

    compact(out / "start" / "eval" / "metrics.json", target / "start.json")
    for metrics in sorted(out.glob("*/seed*/labelled*/eval/metrics.json")):
        round_dir = metrics.parent.parent
        dest = target / round_dir.relative_to(out).parent / round_dir.name
        compact(metrics, dest.with_suffix(".json"))
        compact(round_dir / "queue.json", dest.with_suffix(".queue.json"))
    return written


def write_curves(rows: list[dict], out: Path, plan: LoopPlan) -> None:
    rows = _ordered(rows, plan)
    text = io.StringIO()
    writer = csv.DictWriter(text, CURVE_FIELDS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else f"{row[k]:.6f}" if isinstance(row[k], float) else row[k])
                         for k in CURVE_FIELDS})
    atomic_write_text(out / "curves.csv", text.getvalue())
    atomic_write_text(out / "curves.json", json.dumps({
        "plan": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(plan).items()},
        "rows": rows, "git_commit": git_commit(), "command": command_line()}, indent=1))
    plot_curves(rows, out / "curves.png", plan)


def curve_points(rows: list[dict], key: str) -> tuple[list[int], list[float], list[float], list[float]]:
    """One rule's rows as a curve: the labelled counts, the mean of ``key`` over the seeds at
    each, and the bars below and above it: from the lowest seed's interval bound to the highest
    (``KEY_lo`` / ``KEY_hi``, each seed's 95% interval over the test frames), so they hold every
    seed's interval and the mean."""
    xs = sorted({r["labelled"] for r in rows})
    mean, below, above = [], [], []
    for x in xs:
        at = [r for r in rows if r["labelled"] == x]
        m = sum(r[key] for r in at) / len(at)
        lo = min((r[f"{key}_lo"] for r in at if r.get(f"{key}_lo") is not None), default=m)
        hi = max((r[f"{key}_hi"] for r in at if r.get(f"{key}_hi") is not None), default=m)
        mean.append(m)
        below.append(max(0.0, m - lo))
        above.append(max(0.0, hi - m))
    return xs, mean, below, above


def plot_curves(rows: list[dict], path: Path, plan: LoopPlan) -> Path:
    """mIoU and mIoU at the plan's coverage against labelled frames, a line per rule (the mean
    over seeds; bars: from the lowest to the highest bound of the seeds' 95% intervals over the
    test frames, :func:`curve_points`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    start = next(r for r in rows if r["rule"] == "start")
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    for ax, key, title in ((axes[0], "miou", "mIoU"), (axes[1], "miou_at", f"mIoU at {plan.coverage:.0%} coverage")):
        for rule in plan.rules:
            xs, mean, below, above = curve_points([r for r in rows if r["rule"] == rule], key)
            ax.errorbar([0, *xs], [start[key], *mean], yerr=[[0, *below], [0, *above]], marker="o", capsize=3,
                        label=rule)
        ax.set_xlabel("labelled frames of the new domain")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path
