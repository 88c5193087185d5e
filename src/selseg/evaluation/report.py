"""After training: evaluate on the test split and a pasted-OoD test set, then write
``metrics.json``, ``report.md`` and the figures into the run folder."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from selseg.conventions import IGNORE_INDEX, OOD
from selseg.data.datamodule import build_labelled, eval_transform
from selseg.data.image_folder import UnlabelledImageFolder
from selseg.evaluation.evaluate import evaluate
from selseg.evaluation.pasted_ood import PastedOoDDataset
from selseg.evaluation.plots import plot_coverage, plot_examples, plot_loss_curves
from selseg.evaluation.scores import SCORERS
from selseg.training.module import Normalize
from selseg.training.run_folder import RunFolder


def git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).parent)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def example_rows(model, dataset, table, indices, captions: list[str] | None = None) -> list[dict]:
    """Rows for :func:`plot_examples`: image, ground truth, segmentation, OoD decoder score."""
    normalize = Normalize()
    rows = []
    for j, i in enumerate(indices):
        item = dataset[int(i)]
        with torch.no_grad():
            out = model.eval()(normalize(item["image"][None]))
        seg = item["seg"].numpy()
        rows.append({"image": item["image"].permute(1, 2, 0).numpy(), "truth": table.colorize(seg),
                     "segmentation": table.colorize(out["seg_logits"][0].argmax(0).numpy().astype(np.uint8)),
                     "score": SCORERS["ood_decoder"](out)[0].numpy(),
                     "ood_mask": (item["ood_target"] == OOD).numpy() if "ood_target" in item else None,
                     "name": item["name"] + (f" ({captions[j]})" if captions else "")})
    return rows


def spaced_indices(n: int, count: int) -> list[int]:
    return [int(i) for i in np.linspace(0, n - 1, num=min(count, n)).round()]


def _fmt(x: float) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


def write_report(cfg, model: torch.nn.Module, run_dir: Path, table, wall_time_s: float) -> dict:
    """Evaluates ``model`` and writes metrics.json, report.md and PNG figures to ``run_dir``."""
    run_dir = Path(run_dir)
    test = build_labelled(cfg.data, cfg.data.in_dist.test_split, eval_transform(cfg.data))
    test.scan()
    holdout = UnlabelledImageFolder(cfg.data.ood.root, "holdout" if cfg.data.ood.part != "all" else "all",
                                    cfg.data.ood.holdout_fraction)
    pasted = PastedOoDDataset(test, holdout, seed=cfg.evaluation.pasted_ood_seed)
    bs = cfg.evaluation.batch_size
    seg_result = evaluate(model, test, table.class_names, bs).segmentation()
    ood_result = evaluate(model, pasted, table.class_names, bs).ood()
    status = json.loads((run_dir / "status.json").read_text()) if (run_dir / "status.json").is_file() else {}
    metrics = {
        "seg": seg_result["seg"], "coverage": seg_result["coverage"], "ood": ood_result,
        "manifest": {"config": str(run_dir / "config.yaml"), "git_commit": git_commit(), "seed": cfg.seed,
                     "command": " ".join(sys.argv), "train_wall_time_s": round(wall_time_s, 1),
                     "peak_rss_mib": status.get("peak_rss_mib"), "test_images": len(test),
                     "test_root": str(test.root / test.split), "ood_test_images": len(holdout),
                     "ood_test_part": holdout.root.as_posix() + (" (held out)" if cfg.data.ood.part != "all" else " (all: also trained on)"),
                     "checkpoints": sorted(str(p.relative_to(run_dir)) for p in (run_dir / "checkpoints").glob("*.ckpt"))},
    }
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    figures = {
        "loss_curves.png": plot_loss_curves({s: RunFolder(run_dir).metrics_csvs(s) for s in cfg.stages}, run_dir / "loss_curves.png"),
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
             f"one elliptical cut-out each from {len(holdout)} OoD images ({metrics['manifest']['ood_test_part']}).", "",
             "## OoD detection on the pasted-OoD test set (pixels pooled, void excluded)", "",
             "| score | best IoU | at threshold | AUROC | AP | FPR95 |", "|---|---|---|---|---|---|"]
    for name, m in ood_result.items():
        lines.append(f"| {name} | {_fmt(m['best_iou'])} | {_fmt(m['best_threshold'])} | {_fmt(m['auroc'])} | "
                     f"{_fmt(m['ap'])} | {_fmt(m['fpr95'])} |")
    lines += ["", f"## Segmentation on the test split: mIoU {_fmt(seg_result['seg']['miou'])}", "",
              "| class | IoU |", "|---|---|"]
    lines += [f"| {c} | {_fmt(v)} |" for c, v in seg_result["seg"]["per_class_iou"].items()]
    lines += ["", "## Selective segmentation: mIoU of accepted pixels at coverage", "",
              "| score | 100% | 90% | 80% | 60% | 40% | AURC |", "|---|---|---|---|---|---|---|"]
    for name, c in seg_result["coverage"].items():
        at = c["miou_at"]
        lines.append(f"| {name} | {_fmt(c['curve'][0]['miou'])} | {_fmt(at['0.9'])} | {_fmt(at['0.8'])} | "
                     f"{_fmt(at['0.6'])} | {_fmt(at['0.4'])} | {_fmt(c['aurc'])} |")
    lines += ["", "The best-IoU threshold is chosen on the test set itself (the paper's Table I convention, "
              "optimistic).", "", "## Figures", ""] + [f"![{name}]({name})" for name in figures]
    (run_dir / "report.md").write_text("\n".join(lines) + "\n")
    return metrics
