"""Per-image segmentation scores: how well a model segments each image (for ``select-hardest``
and the worst/best example figures)."""

from __future__ import annotations

import torch
from torch.utils.data import DataLoader

from selseg.evaluation.confusion import ConfusionMatrix
from selseg.progress import ProgressCallback, tracked


@torch.no_grad()
def per_image_scores(model, dataset, num_classes: int, batch_size: int = 4,
                     progress: ProgressCallback | None = None) -> list[dict]:
    """mIoU (over the classes present in the image or its prediction) and pixel accuracy of
    every image of a labelled folder (items with uint8 ``image`` and ``seg``), over its
    labelled pixels."""
    rows, names = [], [p.image.stem for p in dataset.pairs]
    batches = DataLoader(dataset, batch_size=batch_size)
    for start, batch in zip(range(0, len(dataset), batch_size),
                            tracked(batches, "scoring images", len(dataset), progress, lambda b: b["image"].shape[0])):
        prediction = model.eval()(batch["image"])["seg_logits"].argmax(1)
        for i in range(prediction.shape[0]):
            cm = ConfusionMatrix(num_classes)
            cm.update(prediction[i], batch["seg"][i])
            rows.append({"name": names[start + i], "miou": cm.miou(), "pixel_accuracy": cm.pixel_accuracy(),
                         "labelled_pixels": int(cm.matrix.sum())})
    return rows
