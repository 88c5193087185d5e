"""One table like the paper's Table I, one coverage plot like its Fig. 5, and ROC / PR plots,
from the metrics of training runs, ``selseg evaluate`` or the experiment runner (any layout)."""

from __future__ import annotations

from pathlib import Path

from selseg.api.paths import check_output_folder
from selseg.evaluation.result import EvaluationResult, format_number


def load_metrics(path: str | Path) -> tuple[str, EvaluationResult]:
    """(label, result) from a run or evaluation folder or a metrics.json file."""
    path = Path(path)
    return (path.name if path.is_dir() else path.parent.name), EvaluationResult.read(path)


def compare(runs: list[str | Path], *, out: str | Path, scores: tuple[str, ...] = ("ood_decoder", "max_softmax")) -> Path:
    """Writes ``out/table.md``, ``out/coverage.png`` and ``out/roc_pr.png`` for the ``scores``
    of every run; returns ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    check_output_folder(out)
    loaded = [load_metrics(run) for run in runs]  # every file read (and checked) before anything is drawn
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = ["| run | score | best IoU | AUROC | AP | FPR95 | mIoU | mIoU @ 60% | AURC |", "|---|---|---|---|---|---|---|---|---|"]
    fig_c, ax_c = plt.subplots(figsize=(5.5, 4))
    fig_r, (ax_roc, ax_pr) = plt.subplots(1, 2, figsize=(10, 4))
    for label, result in loaded:
        for score, block in result.scorers.items():
            if score not in scores:
                continue
            ood, cov = block.get("ood") or {}, block.get("coverage") or {}
            curve = cov.get("curve") or []
            rows.append(f"| {label} | {score} | {format_number(ood.get('best_iou'))} | {format_number(ood.get('auroc'))} | "
                        f"{format_number(ood.get('ap'))} | {format_number(ood.get('fpr95'))} | {format_number(curve[0]['miou'] if curve else None)} | "
                        f"{format_number((cov.get('miou_at') or {}).get('0.6'))} | {format_number(cov.get('aurc'))} |")
            name = f"{label}: {score}"
            if curve:
                ax_c.plot([p["coverage"] for p in curve], [p["miou"] for p in curve], marker="o", ms=2.5, label=name)
            if "roc" in ood:
                ax_roc.plot(ood["roc"]["fpr"], ood["roc"]["tpr"], label=name)
                ax_pr.plot(ood["pr"]["recall"], ood["pr"]["precision"], label=name)
    ax_c.set(xlabel="coverage", ylabel="mIoU of accepted pixels")
    ax_c.invert_xaxis()
    ax_roc.set(xlabel="false positive rate", ylabel="true positive rate", title="ROC (OoD pixels)")
    ax_pr.set(xlabel="recall", ylabel="precision", title="precision-recall (OoD pixels)")
    for ax in (ax_c, ax_roc, ax_pr):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig_c.tight_layout()
    fig_c.savefig(out_dir / "coverage.png", dpi=150)
    fig_r.tight_layout()
    fig_r.savefig(out_dir / "roc_pr.png", dpi=150)
    plt.close("all")
    (out_dir / "table.md").write_text("\n".join(rows) + "\n\nbest IoU at the best threshold on the test set itself "
                                      "(the paper's Table I convention).\n")
    return out_dir
