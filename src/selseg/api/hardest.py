"""The N images a model segments worst (the paper tests on WildDash's 1000 hardest for the baseline)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from selseg.api.paths import check_input_folder, check_output_file, check_output_folder
from selseg.api.arguments import ArgumentError, check_label_ids, check_positive, check_resize
from selseg.conventions import IGNORE_INDEX, OOD_LABEL
from selseg.data.labelled_ood_folder import LabelledOoDFolder
from selseg.evaluation.per_image import per_image_scores
from selseg.api.network import load_network
from selseg.data.class_map import ClassMap
from selseg.progress import ProgressCallback


def select_hardest(checkpoint: str | Path, *, images: str | Path, labels: str | Path, count: int,
                   out: str | Path, by: str = "miou", ood_id: int = OOD_LABEL, ignore_id: int = IGNORE_INDEX,
                   resize: tuple[int, int] | None = None, copy_to: str | Path | None = None,
                   label_map: str | ClassMap | None = None, progress: ProgressCallback | None = None) -> list[dict]:
    """Scores every image of a labelled folder, writes the ``count`` lowest by ``by`` (``miou``
    or ``pixel_accuracy``) to the JSON file ``out`` and, with ``copy_to``, copies them as a new
    ``images/`` + ``labels/`` test set that keeps its source's class table. ``label_map``: the
    network segments in that class map's target table (the labels'). Returns their rows."""
    if by not in ("miou", "pixel_accuracy"):
        raise ArgumentError(f"by={by!r} must be 'miou' or 'pixel_accuracy'")
    check_positive(count, "count")
    resize = check_resize(resize)
    check_label_ids(ood_id, ignore_id)
    check_input_folder(images, "images")
    check_input_folder(labels, "labels")
    check_output_file(out)
    if copy_to is not None:
        check_output_folder(copy_to, "copy_to")
    model, _, table = load_network(checkpoint, label_map)
    k = table.num_classes
    check_label_ids(ood_id, ignore_id, k)
    data = LabelledOoDFolder(images, labels, k, ood_id, ignore_id, False, resize)
    rows = [r for r in per_image_scores(model, data, k, progress=progress) if r["labelled_pixels"] > 0]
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
