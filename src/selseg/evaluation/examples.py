"""Qualitative figures: rows of image | ground truth | segmentation | OoD score."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from selseg.conventions import DEFAULT_SCORER, OOD
from selseg.evaluation.per_image import per_image_scores
from selseg.evaluation.plots import plot_examples
from selseg.evaluation.scores import ALL_SCORERS


def example_rows(model, dataset, table, indices, captions: list[str] | None = None,
                 score: str = DEFAULT_SCORER) -> list[dict]:
    """Rows for :func:`~selseg.evaluation.plots.plot_examples`: image, ground truth,
    segmentation, ``score``."""
    rows = []
    for j, i in enumerate(indices):
        item = dataset[int(i)]
        with torch.no_grad():
            out = model.eval()(item["image"][None])
        seg = item["seg"].numpy()
        rows.append({"image": item["image"].permute(1, 2, 0).numpy(), "truth": table.colorize(seg),
                     "segmentation": table.colorize(out["seg_logits"][0].argmax(0).numpy().astype(np.uint8)),
                     "score": ALL_SCORERS[score](out)[0].numpy(),
                     "ood_mask": (item["ood_target"] == OOD).numpy() if "ood_target" in item else None,
                     "name": item["name"] + (f" ({captions[j]})" if captions else "")})
    return rows


def spaced_indices(n: int, count: int) -> list[int]:
    return [int(i) for i in np.linspace(0, n - 1, num=min(count, n)).round()]


def write_worst_best(model, data, table, count: int, out_dir: Path, progress=None) -> list[Path]:
    """``examples_worst.png`` / ``examples_best.png``: the images of a labelled folder with the
    lowest / highest mIoU (image | ground truth | segmentation | OoD decoder score, OoD label
    outlined)."""
    scores = per_image_scores(model, data, table.num_classes, progress=progress)
    ranked = sorted((i for i, r in enumerate(scores) if r["labelled_pixels"]), key=lambda i: (scores[i]["miou"], i))
    written = []
    for name, picks in (("worst", ranked[:count]), ("best", ranked[::-1][:count])):
        captions = [f"mIoU {scores[i]['miou']:.2f}" for i in picks]
        written.append(plot_examples(example_rows(model, data, table, picks, captions), Path(out_dir) / f"examples_{name}.png"))
    return written
