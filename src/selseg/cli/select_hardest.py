"""``selseg select-hardest``: the N images a model segments worst (the paper tests on
WildDash's 1000 hardest for the baseline)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from selseg.cli.export import model_from_checkpoint
from selseg.data.labelled_ood_folder import LabelledOoDFolder
from selseg.evaluation.confusion import ConfusionMatrix
from selseg.training.module import Normalize


@torch.no_grad()
def per_image_scores(model, dataset, num_classes: int, batch_size: int = 4) -> list[dict]:
    """mIoU (over the classes present in the image or its prediction) and pixel accuracy of
    every image, over its labelled pixels."""
    normalize, rows, names = Normalize(), [], [p.image.stem for p in dataset.pairs]
    for start, batch in zip(range(0, len(dataset), batch_size), DataLoader(dataset, batch_size=batch_size)):
        prediction = model.eval()(normalize(batch["image"]))["seg_logits"].argmax(1)
        for i in range(prediction.shape[0]):
            cm = ConfusionMatrix(num_classes)
            cm.update(prediction[i], batch["seg"][i])
            rows.append({"name": names[start + i], "miou": cm.miou(), "pixel_accuracy": cm.pixel_accuracy(),
                         "labelled_pixels": int(cm.matrix.sum())})
    return rows


def run_select_hardest(checkpoint: str, images: str, labels: str, count: int, out: str, by: str = "miou",
                       ood_id: int = 254, ignore_id: int = 255, resize=None, copy_to: str | None = None) -> list[dict]:
    model, meta = model_from_checkpoint(checkpoint)
    k = len(meta["class_table"]["class_names"])
    data = LabelledOoDFolder(images, labels, k, ood_id, ignore_id, False, resize)
    rows = [r for r in per_image_scores(model, data, k) if r["labelled_pixels"] > 0]
    hardest = sorted(rows, key=lambda r: (r[by], r["name"]))[:count]
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(json.dumps({"checkpoint": str(checkpoint), "by": by, "count": len(hardest),
                                     "of": len(rows), "images": hardest}, indent=2))
    if copy_to:
        pairs = {p.image.stem: p for p in data.pairs}
        for sub in ("images", "labels"):
            (Path(copy_to) / sub).mkdir(parents=True, exist_ok=True)
        for r in hardest:
            pair = pairs[r["name"]]
            shutil.copy2(pair.image, Path(copy_to) / "images" / pair.image.name)
            shutil.copy2(pair.label, Path(copy_to) / "labels" / pair.label.name)
        # the subset keeps the class table its source records (the test-set check of evaluate)
        source = Path(images).parent / "manifest.json"
        table = json.loads(source.read_text()).get("class_table") if source.is_file() else None
        (Path(copy_to) / "manifest.json").write_text(json.dumps(
            {"class_table": table, "selected_from": str(images), "by": by, "frames": [r["name"] for r in hardest]},
            indent=2))
    return hardest
