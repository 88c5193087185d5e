"""After training: evaluate on the test split and a pasted-OoD test set, then write
``metrics.json`` (the one layout of :mod:`selseg.evaluation.result`), ``report.md`` and the
figures into the run folder."""

from __future__ import annotations

from pathlib import Path

import torch

from selseg.conventions import DEFAULT_SCORER
from selseg.data.datamodule import build_labelled, eval_transform
from selseg.data.image_folder import UnlabelledImageFolder
from selseg.evaluation.evaluate import evaluate
from selseg.evaluation.examples import example_rows, spaced_indices
from selseg.evaluation.pasted_ood import PastedOoDDataset
from selseg.evaluation.plots import plot_coverage, plot_examples, plot_loss_curves
from selseg.evaluation.result import EvaluationResult, format_number
from selseg.progress import ProgressCallback
from selseg.provenance import command_line, git_commit


def write_report(cfg, model: torch.nn.Module, run_dir: Path, table, wall_time_s: float, *,
                 loss_csvs: dict[str, list[Path]], status: dict | None = None,
                 progress: ProgressCallback | None = None) -> EvaluationResult:
    """Evaluates ``model`` and writes metrics.json, report.md and PNG figures to ``run_dir``.
    ``loss_csvs``: each stage's CSV logs (for the loss curves); ``status``: the run's status
    (for its peak memory)."""
    run_dir = Path(run_dir)
    test = build_labelled(cfg.data, cfg.data.in_dist.test_split, eval_transform(cfg.data))
    test.scan()
    holdout = UnlabelledImageFolder(cfg.data.ood.root, "holdout" if cfg.data.ood.part != "all" else "all",
                                    cfg.data.ood.holdout_fraction)
    pasted = PastedOoDDataset(test, holdout, seed=cfg.evaluation.pasted_ood_seed)
    bs = cfg.evaluation.batch_size
    seg_result = evaluate(model, test, table.class_names, bs, progress=progress, what="test split").segmentation()
    ood_result = evaluate(model, pasted, table.class_names, bs, progress=progress, what="pasted-OoD test").ood()
    status = status or {}
    size = cfg.data.in_dist.resize or cfg.data.resize
    result = EvaluationResult(
        score=DEFAULT_SCORER, seg=seg_result["seg"],
        scorers={name: {"ood": ood_result[name], "coverage": seg_result["coverage"][name],
                        "failure": seg_result["failure"][name], "calibrated": None} for name in seg_result["coverage"]},
        manifest={"config": str(run_dir / "config.yaml"), "git_commit": git_commit(), "seed": cfg.seed,
                  "command": command_line(), "train_wall_time_s": round(wall_time_s, 1),
                  "peak_rss_mib": status.get("peak_rss_mib"), "test_images": len(test),
                  "test_root": str(test.root / test.split), "images": str(test.root / test.split),
                  "resize": list(size) if size else None, "ood_test_images": len(holdout),
                  "ood_test_part": holdout.root.as_posix() + (" (held out)" if cfg.data.ood.part != "all"
                                                              else " (all: also trained on)"),
                  "checkpoints": sorted(str(p.relative_to(run_dir)) for p in (run_dir / "checkpoints").glob("*.ckpt"))},
    )
    result.write(run_dir)
    figures = {
        "loss_curves.png": plot_loss_curves(loss_csvs, run_dir / "loss_curves.png"),
        "coverage.png": plot_coverage({k: v["curve"] for k, v in seg_result["coverage"].items()}, run_dir / "coverage.png",
                                      "test split"),
        "examples.png": plot_examples(example_rows(model, pasted, table, spaced_indices(len(pasted), cfg.evaluation.num_examples)),
                                      run_dir / "examples.png"),
    }
    stages = ", ".join(f"{s} ({st.max_steps} steps: {' + '.join(t for t, w in st.losses.items() if w)})" for s, st in cfg.stages.items())
    lines = [f"# selseg run `{cfg.name}`", "",
             f"Trained {stages} "
             f"in {wall_time_s / 60:.1f} min; peak memory {status.get('peak_rss_mib', 'n/a')} MiB. "
             f"Test: {len(test)} images of `{test.root / test.split}`; pasted-OoD test: the same frames with "
             f"one elliptical cut-out each from {len(holdout)} OoD images ({result.manifest['ood_test_part']}).", "",
             "## OoD detection on the pasted-OoD test set (pixels pooled, void excluded)", "",
             "| score | best IoU | at threshold | AUROC | AP | FPR95 |", "|---|---|---|---|---|---|"]
    for name, m in ood_result.items():
        lines.append(f"| {name} | {format_number(m['best_iou'])} | {format_number(m['best_threshold'])} | {format_number(m['auroc'])} | "
                     f"{format_number(m['ap'])} | {format_number(m['fpr95'])} |")
    lines += ["", f"## Segmentation on the test split: mIoU {format_number(seg_result['seg']['miou'])}", "",
              "| class | IoU |", "|---|---|"]
    lines += [f"| {c} | {format_number(v)} |" for c, v in seg_result["seg"]["per_class_iou"].items()]
    lines += ["", "## Selective segmentation: mIoU of accepted pixels at coverage", "",
              "| score | 100% | 90% | 80% | 60% | 40% | AURC |", "|---|---|---|---|---|---|---|"]
    for name, c in seg_result["coverage"].items():
        at = c["miou_at"]
        lines.append(f"| {name} | {format_number(c['curve'][0]['miou'])} | {format_number(at['0.9'])} | {format_number(at['0.8'])} | "
                     f"{format_number(at['0.6'])} | {format_number(at['0.4'])} | {format_number(c['aurc'])} |")
    lines += ["", "The best-IoU threshold is chosen on the test set itself (the paper's Table I convention, "
              "optimistic).", "", "## Figures", ""] + [f"![{name}]({name})" for name in figures]
    (run_dir / "report.md").write_text("\n".join(lines) + "\n")
    return result
