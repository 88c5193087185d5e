"""Figure builders (matplotlib, Agg): each takes data and a path, writes one PNG."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def read_metrics_csvs(paths: list[Path]) -> dict[str, list[tuple[int, float]]]:
    """Lightning CSVLogger files of successive attempts -> {column: [(step, value), ...]},
    sorted by step; a later attempt's value replaces an earlier one at the same step."""
    series: dict[str, dict[int, float]] = {}
    for path in paths:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                step = int(float(row.get("step") or 0))
                for key, value in row.items():
                    if key not in ("step", "epoch") and value not in ("", None):
                        series.setdefault(key, {})[step] = float(value)
    return {key: sorted(values.items()) for key, values in series.items()}


def plot_loss_curves(stage_csvs: dict[str, list[Path]], out: Path) -> Path:
    """One panel per stage: every train/* loss term against the step."""
    fig, axes = plt.subplots(1, len(stage_csvs), figsize=(5 * len(stage_csvs), 3.6), squeeze=False)
    for ax, (stage, paths) in zip(axes[0], stage_csvs.items()):
        series = read_metrics_csvs(paths)
        for key in sorted(series):
            if key.startswith("train/"):
                steps, values = zip(*series[key])
                ax.plot(steps, values, label=key.removeprefix("train/"), lw=1.2)
        if "val/loss" in series:
            steps, values = zip(*series["val/loss"])
            ax.plot(steps, values, "o--", label="val loss", ms=3)
        ax.set_title(stage)
        ax.set_xlabel("step")
        ax.set_ylabel("loss")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


def plot_coverage(curves: dict[str, list[dict]], out: Path, title: str = "") -> Path:
    """mIoU of accepted pixels against coverage, one line per score (the paper's Fig. 5)."""
    fig, ax = plt.subplots(figsize=(5, 3.8))
    for name, curve in curves.items():
        ax.plot([p["coverage"] for p in curve], [p["miou"] for p in curve], marker="o", ms=3, label=name)
    ax.set_xlabel("coverage (fraction of pixels accepted)")
    ax.set_ylabel("mIoU of accepted pixels")
    ax.invert_xaxis()
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


def plot_examples(rows: list[dict], out: Path) -> Path:
    """Rows of image | ground truth | segmentation | OoD score (the paper's Fig. 4).

    Each row: ``image`` [H, W, 3] uint8, ``truth`` and ``segmentation`` [H, W, 3] uint8
    (palette colours), ``score`` [H, W] float in [0, 1], optional ``ood_mask`` [H, W] bool
    (outlined), ``name``.
    """
    fig, axes = plt.subplots(len(rows), 4, figsize=(12, 2.6 * len(rows)), squeeze=False)
    for ax_row, row in zip(axes, rows):
        panels = [(row["image"], row.get("name", "")), (row["truth"], "ground truth"),
                  (row["segmentation"], "segmentation"), (row["score"], "OoD score")]
        for ax, (data, title) in zip(ax_row, panels):
            ax.imshow(data, cmap="magma" if data.ndim == 2 else None, vmin=0, vmax=1)
            if row.get("ood_mask") is not None:
                ax.contour(np.asarray(row["ood_mask"], float), levels=[0.5], colors="cyan", linewidths=0.8)
            ax.set_title(title, fontsize=8)
            ax.axis("off")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_image_grid(rows: list[list[np.ndarray]], titles: list[str], row_labels: list[str], suptitle: str,
                    out: Path, panel_size: tuple[float, float] = (3.0, 2.3), dpi: int = 80) -> Path:
    """Images in a grid without axes: ``rows[r][c]`` at row r, column c; ``titles`` over the
    first row's columns, ``row_labels`` beside each row."""
    fig, axes = plt.subplots(len(rows), len(titles), figsize=(panel_size[0] * len(titles), panel_size[1] * len(rows)),
                             squeeze=False)
    for r, panels in enumerate(rows):
        for c, panel in enumerate(panels):
            axes[r, c].imshow(panel)
            axes[r, c].set_xticks([])
            axes[r, c].set_yticks([])
            if r == 0:
                axes[r, c].set_title(titles[c], fontsize=7 if len(titles) > 4 else 9)
        axes[r, 0].set_ylabel(row_labels[r], fontsize=7 if len(titles) > 4 else 9)
    fig.suptitle(suptitle, fontsize=8)
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return Path(out)
