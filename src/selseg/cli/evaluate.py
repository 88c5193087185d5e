"""``selseg evaluate``: a checkpoint on a labelled OoD test folder -> metrics.json."""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from pathlib import Path

from selseg.cli.export import model_from_checkpoint
from selseg.config import ConfigError
from selseg.data.labelled_ood_folder import LabelledOoDFolder
from selseg.evaluation.evaluate import evaluate
from selseg.evaluation.report import git_commit
from selseg.evaluation.scores import SCORERS


def listing_checksum(paths: list[Path]) -> str:
    """sha256 of the sorted file names and sizes (cheap on thousands of images; it changes
    when a file is added, removed, renamed or resized, not when bytes change in place)."""
    h = hashlib.sha256()
    for p in sorted(paths):
        h.update(f"{p.name}\t{p.stat().st_size}\n".encode())
    return h.hexdigest()


def finite(value):
    """NaN -> None, recursively, so metrics.json is valid JSON."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [finite(v) for v in value]
    return value


def check_class_table(checkpoint: str, trained: dict, wanted: str | None, images: str) -> None:
    """Refuses a checkpoint whose classes differ from the class table ``wanted`` (a name) or
    from the one a test set built by ``make-ood-testset`` records in its manifest.json."""
    from selseg.data.class_table import ClassTable, get_class_table, same_classes

    have = ClassTable.from_dict(trained)
    if wanted is not None and not same_classes(have, get_class_table(wanted)):
        raise ConfigError(f"{checkpoint}: trained on class table {have.name!r}, not {wanted!r} (other classes)")
    manifest = Path(images).parent / "manifest.json"
    recorded = json.loads(manifest.read_text()).get("class_table") if manifest.is_file() else None
    if recorded and not same_classes(have, ClassTable.from_dict(recorded)):
        raise ConfigError(f"{checkpoint}: trained on class table {have.name!r}, but {manifest} says the test set is "
                          f"labelled with {recorded['name']!r}: its class ids mean other classes")


def run_evaluate(checkpoint: str, images: str, labels: str, out: str, ood_id: int = 254, ignore_id: int = 255,
                 ood_only: bool = False, resize: tuple[int, int] | None = None, score: str = "ood_decoder",
                 class_table: str | None = None, batch_size: int = 4, calibration: str | None = None,
                 bootstrap: int = 0, examples: int = 0, component_sizes: tuple[int, int] = (500, 100)) -> dict:
    start = time.time()
    if score not in SCORERS:
        raise ConfigError(f"--score {score!r} is not a scorer; known: {sorted(SCORERS)}")
    model, meta = model_from_checkpoint(checkpoint)
    table = meta["class_table"]
    check_class_table(checkpoint, table, class_table, images)
    names = tuple(table["class_names"])
    data = LabelledOoDFolder(images, labels, len(names), ood_id, ignore_id, ood_only, resize)
    cal = None
    if calibration is not None:
        cal = json.loads(Path(calibration).read_text())
        if cal.get("class_table") != table["name"]:
            raise ConfigError(f"{calibration}: calibrated for class table {cal.get('class_table')!r}, "
                              f"the checkpoint has {table['name']!r}")
        if cal.get("resize") != (list(resize) if resize else None):
            raise ConfigError(f"{calibration}: calibrated at resize {cal.get('resize')}, evaluating at "
                              f"{list(resize) if resize else None}: thresholds do not transfer across resolutions")
    # component metrics at the validation-chosen best-F1 (= best-IoU) threshold when calibrated
    val_thresholds = {n: e["iou_threshold"] for n, e in (cal or {}).get("scorers", {}).items() if "iou_threshold" in e}
    ev = evaluate(model, data, names, batch_size, per_image=bootstrap > 0, component_thresholds=val_thresholds,
                  component_sizes=component_sizes)
    seg = ev.segmentation()
    ood = ev.ood()  # once: each call computes every scorer's curves over 2^20 bins
    for name in val_thresholds:
        ood[name]["components"]["threshold_from"] = "validation best F1 threshold"
    has_ood = any(int(h.counts[1].sum()) for h in ev.ood_hist.values())
    # the other scorers: SegmentMeIfYouCan's own protocol, the test set's best pixel F1
    # threshold, which needs a second pass
    best = {n: m["best_threshold"] for n, m in ood.items()
            if n not in val_thresholds and m.get("best_threshold") == m.get("best_threshold")}
    if best and has_ood:
        second = evaluate(model, data, names, batch_size, scorers=tuple(best), component_thresholds=best,
                          component_sizes=component_sizes)
        for name, acc in second.components.items():
            ood[name]["components"] = {**acc.result(),
                                       "threshold_from": "test best F1 threshold (SegmentMeIfYouCan's protocol)"}
    per_scorer = {name: {"ood": ood[name], "coverage": seg["coverage"][name], "failure": seg["failure"][name]}
                  for name in SCORERS}
    if cal is not None:
        from selseg.cli.calibrate import calibrated_metrics

        for name, res in calibrated_metrics(ev, cal).items():
            per_scorer[name]["calibrated"] = res
    metrics = {
        "score": score, "ood": per_scorer[score]["ood"], "seg": seg["seg"], "coverage": per_scorer[score]["coverage"],
        "failure": per_scorer[score]["failure"], "calibrated": per_scorer[score].get("calibrated"),
        "bootstrap": ev.per_image.bootstrap(bootstrap) if bootstrap > 0 else None,
        "scorers": per_scorer,
        "manifest": {"checkpoint": str(checkpoint), "class_table": table["name"], "config": meta["config"],
                     "git_commit": git_commit(), "images": str(images), "labels": str(labels),
                     "image_count": len(data), "listing_sha256": listing_checksum([p.image for p in data.pairs]
                                                                                   + [p.label for p in data.pairs]),
                     "ood_id": ood_id, "ignore_id": ignore_id, "ood_only": ood_only,
                     "resize": list(resize) if resize else None, "seed": meta["config"].get("seed"),
                     "calibration": calibration, "command": " ".join(sys.argv),
                     "wall_time_s": round(time.time() - start, 1)},
    }
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "metrics.json").write_text(json.dumps(finite(metrics), indent=2))
    if examples > 0:
        write_worst_best(model, data, meta, examples, out_dir)
    return metrics


def write_worst_best(model, data, meta: dict, count: int, out_dir: Path) -> list[Path]:
    """examples_worst.png / examples_best.png: the images with the lowest / highest mIoU
    (image | ground truth | segmentation | OoD decoder score, OoD label outlined)."""
    from selseg.cli.select_hardest import per_image_scores
    from selseg.data.class_table import ClassTable
    from selseg.evaluation.plots import plot_examples
    from selseg.evaluation.report import example_rows

    table = ClassTable.from_dict(meta["class_table"])
    scores = per_image_scores(model, data, table.num_classes)
    ranked = sorted((i for i, r in enumerate(scores) if r["labelled_pixels"]), key=lambda i: (scores[i]["miou"], i))
    written = []
    for name, picks in (("worst", ranked[:count]), ("best", ranked[::-1][:count])):
        captions = [f"mIoU {scores[i]['miou']:.2f}" for i in picks]
        written.append(plot_examples(example_rows(model, data, table, picks, captions), out_dir / f"examples_{name}.png"))
    return written
