"""``selseg benchmark SUITE --root DIR --checkpoint CKPT``: a network scored on a road-anomaly
benchmark as published (:mod:`selseg.data.anomaly_benchmarks`), with the leaderboard's
numbers and, on request, the files the benchmark's own evaluator takes.

The protocol is the SegmentMeIfYouCan toolkit's: every frame at its native resolution (the
network may run at ``resize``; its outputs are brought back to the frame), the pixel metrics
(AuPRC = average precision, FPR at 95% TPR, AUROC) over the labelled pixels inside the region
of interest (void excluded), and the component metrics (sIoU gt, PPV, mean F1 over sIoU / PPV
thresholds 0.25-0.75) at each score's best pixel-F1 threshold on the same frames, with the
suite's size filters. Pixel metrics are pooled over the frames in 2^20 score bins (exact up to
ties closer than 1e-6; the toolkit bins more coarsely), per-frame metrics exactly.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from selseg.api.arguments import ArgumentError, check_non_negative, check_resize, check_scorer
from selseg.api.network import check_tta, checkpoint_list, is_ensemble, load_network
from selseg.api.evaluation import check_component_sizes
from selseg.api.paths import (check_input_folder, check_output_folder, earlier_results, refuse_earlier_result,
                              remove_results)
from selseg.conventions import DEFAULT_SCORER, IGNORE_INDEX, OOD
from selseg.data.anomaly_benchmarks import BenchmarkFrames, suite_named
from selseg.evaluation.evaluate import Evaluator
from selseg.evaluation.ood_metrics import ood_metrics
from selseg.evaluation.scores import ALL_SCORERS, scorer_names
from selseg.evaluation.submission_files import EXPORT_FORMATS, smiyc_path, write_fishyscapes, write_smiyc
from selseg.files import atomic_write_text
from selseg.output_names import check_name, confined_path
from selseg.progress import ProgressCallback, tracked
from selseg.provenance import command_line, git_commit

BENCHMARK_FILE = "benchmark.json"
FRAMES_FILE = "frames.csv"


@dataclass
class BenchmarkResult:
    suite: str
    score: str
    scorers: dict  # scorer -> {"ap", "fpr95", "auroc", "best_threshold", "components"?}
    frames: list[dict]  # per labelled frame: name, anomaly pixels, and per scorer ap / fpr95
    manifest: dict
    exported: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"suite": self.suite, "score": self.score, "scorers": self.scorers, "frames": self.frames,
                "exported": self.exported, "manifest": self.manifest}

    def table(self) -> str:
        """The leaderboard's columns (percent), one row per scorer, best AuPRC first."""
        lines = ["| score | AuPRC | FPR95 | AUROC | sIoU gt | PPV | mean F1 |", "|---|---|---|---|---|---|---|"]

        def pct(v):
            return "" if v is None or v != v else f"{100 * v:.1f}"
        for name, m in sorted(self.scorers.items(), key=lambda x: -_or_minus(x[1]["ap"])):
            c = m.get("components") or {}
            lines.append(f"| {name} | {pct(m['ap'])} | {pct(m['fpr95'])} | {pct(m['auroc'])} | "
                         f"{pct(c.get('siou_gt'))} | {pct(c.get('ppv'))} | {pct(c.get('mean_f1'))} |")
        return "\n".join(lines)

    def write(self, out: str | Path) -> Path:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / BENCHMARK_FILE, json.dumps(self.to_dict(), indent=1, allow_nan=True))
        text = io.StringIO()
        names = sorted(self.scorers)
        writer = csv.writer(text, lineterminator="\n")
        writer.writerow(["frame", "anomaly_pixels", "valid_pixels", *(f"{n}_{k}" for n in names for k in ("ap", "fpr95"))])
        for row in self.frames:
            writer.writerow([row["name"], row["anomaly_pixels"], row["valid_pixels"],
                             *(_fmt(row["scorers"][n][k]) for n in names for k in ("ap", "fpr95"))])
        atomic_write_text(out / FRAMES_FILE, text.getvalue())
        return out


def _or_minus(v) -> float:
    return -1.0 if v is None or v != v else v


def _fmt(v: float) -> str:
    return "" if v != v else f"{v:.6f}"


# what a benchmark writes in its out folder (submission files under anomaly_p/ or fishyscapes/)
BENCHMARK_OUTPUTS = ("benchmark.json", "frames.csv", "summary.md", "frames.png", "anomaly_p", "fishyscapes")


def run_benchmark(suite: str, root: str | Path, checkpoint, *, out: str | Path | None = None,
                  images_root: str | Path | None = None, in_dist: tuple[int, ...] = (0,),
                  anomaly: tuple[int, ...] = (1,), component_sizes: tuple[int, int] | None = None,
                  resize: tuple[int, int] | None = None, score: str = DEFAULT_SCORER, export: str | None = None,
                  method: str = "selseg", tta_scales: tuple[float, ...] | None = None, tta_flip: bool = False,
                  figure_frames: int = 2, overwrite: bool = False,
                  progress: ProgressCallback | None = None) -> BenchmarkResult:
    """Scores ``checkpoint`` (or an ensemble: a list) on the benchmark ``suite`` found under
    ``root`` (see :data:`selseg.data.anomaly_benchmarks.SUITES`; ``folder`` with ``in_dist`` /
    ``anomaly`` label values), writes ``benchmark.json``, ``frames.csv`` (per-frame AP and
    FPR95 of every score), ``summary.md`` and ``frames.png`` (the ``figure_frames`` best and
    worst frames by the headline score's AP) to ``out``, and with ``export`` the evaluator's
    files of the headline score for every frame, labelled or not (``smiyc``: under
    ``out/anomaly_p/METHOD/DATASET/``; ``fishyscapes``: under ``out/fishyscapes/``).

    Args:
        images_root: the Lost & Found root (``fishyscapes-laf``) or the Cityscapes root
            (``fishyscapes-static``): Fishyscapes publishes labels (and overlays) only.
        component_sizes: (predicted, ground truth) size filters in pixels; default the suite's.
        resize: (H, W) the network runs at; the metrics stay on the native pixels.
        overwrite: replace an earlier benchmark in ``out`` (its files, submission files
            included, removed before the first frame is scored); without it one is refused.
    """
    start = time.time()
    check_scorer(score)
    resize = check_resize(resize)
    check_non_negative(figure_frames, "figure_frames")
    if export is not None and export not in EXPORT_FORMATS:
        raise ArgumentError(f"export={export!r}: one of {', '.join(EXPORT_FORMATS)}")
    if export is not None and out is None:
        raise ArgumentError("export needs out (the folder the submission files go under)")
    check_name(method, "method")
    if component_sizes is not None:
        component_sizes = check_component_sizes(component_sizes)
    try:  # (the label values and sizes are the folder suite's; every other suite has its own)
        chosen = suite_named(suite, in_dist=tuple(in_dist), anomaly=tuple(anomaly),
                             **({"component_sizes": component_sizes} if component_sizes else {}))
    except (KeyError, ValueError) as err:
        raise ArgumentError(str(err).strip('"')) from None
    sizes = component_sizes or chosen.component_sizes
    check_input_folder(root, "root")
    if "images_root" in chosen.options:
        if images_root is None:
            source = "Cityscapes" if suite == "fishyscapes-static" else "Lost & Found"
            raise ArgumentError(f"{suite} needs images_root (--images-root: {source}'s root, with leftImg8bit/)")
        check_input_folder(images_root, "images_root")
    elif images_root is not None:
        raise ArgumentError(f"images_root is for fishyscapes-laf and fishyscapes-static, not {suite}")
    if out is not None:
        check_output_folder(out)
    earlier = [] if out is None else refuse_earlier_result(earlier_results(out, BENCHMARK_OUTPUTS),
                                                             overwrite=overwrite, what="an earlier benchmark")
    tta = check_tta(tta_scales, tta_flip)
    ensemble = is_ensemble(checkpoint)
    frames = chosen.find_frames(Path(root), **({"images_root": Path(images_root)} if images_root else {}))
    labelled = [f for f in frames if f.label is not None]
    for frame in frames if export is not None else ():  # names from files, checked before any work
        if export == "smiyc":
            smiyc_path(Path(out), method, chosen.persistence_name, frame.name)
        else:
            confined_path(Path(out) / "fishyscapes", f"{frame.name}_anomaly.npy", "frame name")
    if not labelled and export is None:
        raise ArgumentError(f"{root}: none of its {len(frames)} {suite} frames has labels: nothing to score "
                            "(export writes the submission files of unlabelled frames)")
    model, meta, table = load_network(checkpoint, None, tta)
    if resize is not None:
        from selseg.model.resized_input import ResizedInput

        model = ResizedInput(model, resize)
    model.eval()
    scorers = scorer_names(ensemble=ensemble or tta is not None)
    if score not in scorers:
        raise ArgumentError(f"score={score!r} is not computed for this network; one of {', '.join(scorers)}")
    data = BenchmarkFrames(chosen, frames, labelled_only=export is None)
    remove_results(earlier)
    first = Evaluator(table.class_names, scorers)
    rows, exported = [], []
    with torch.no_grad():
        for batch in tracked(DataLoader(data, batch_size=1), "benchmark", len(data), progress, lambda b: 1):
            outputs = model(batch["image"])
            scores = {n: s[0] for n, s in first.update(outputs, batch).items()}  # computed once, for both
            name = batch["name"][0]
            if bool(batch["labelled"][0]):
                target = batch["ood_target"][0]
                valid = target != IGNORE_INDEX
                is_ood = target[valid] == OOD
                row = {"name": name, "anomaly_pixels": int(is_ood.sum()), "valid_pixels": int(valid.sum()),
                       "scorers": {}}
                for n, s in scores.items():
                    m = ood_metrics(s[valid], is_ood) if valid.any() else {"ap": math.nan, "fpr95": math.nan}
                    row["scorers"][n] = {"ap": m["ap"], "fpr95": m["fpr95"]}
                rows.append(row)
            if export == "smiyc":
                exported.append(str(write_smiyc(Path(out), method, chosen.persistence_name, name,
                                                scores[score].numpy())))
            elif export == "fishyscapes":
                classes = outputs["seg_logits"][0].argmax(0).numpy()
                exported.extend(str(p) for p in write_fishyscapes(Path(out) / "fishyscapes", name,
                                                                    scores[score].numpy(), classes))
    if rows and not any(r["valid_pixels"] for r in rows):
        raise ArgumentError(f"{root}: none of its {len(rows)} labelled frames has a scored pixel (a label value of "
                            f"in_dist {list(chosen.labels.in_dist)} or anomaly {_ranges(chosen.labels.anomaly)}): "
                            "every label is void; check the label values (--in-dist-values / --anomaly-values)")
    pooled = first.ood()
    results = {n: {k: pooled[n][k] for k in ("ap", "fpr95", "auroc", "best_threshold", "best_iou")} for n in scorers}
    thresholds = {n: m["best_threshold"] for n, m in results.items() if m["best_threshold"] == m["best_threshold"]}
    if chosen.component_metrics and labelled and thresholds:
        second = Evaluator(table.class_names, scorers, component_thresholds=thresholds, component_sizes=sizes, ood=False)
        with torch.no_grad():
            for batch in tracked(DataLoader(BenchmarkFrames(chosen, labelled), batch_size=1), "component metrics",
                                 len(labelled), progress, lambda b: 1):
                second.update(model(batch["image"]), batch)
        for n, acc in second.components.items():
            results[n]["components"] = {**acc.result(), "threshold_from": "the same frames' best pixel-F1 threshold"}
    from selseg.training.progress_log import peak_rss_mib

    result = BenchmarkResult(
        suite=chosen.name, score=score, scorers=results, frames=rows, exported=exported,
        manifest={"root": str(root), "images_root": None if images_root is None else str(images_root),
                  "title": chosen.title, "layout": chosen.layout, "label_values": {
                      "in_dist": list(chosen.labels.in_dist), "anomaly": _ranges(chosen.labels.anomaly)},
                  "component_sizes": list(sizes), "frames": len(frames), "labelled_frames": len(labelled),
                  "checkpoint": [str(p) for p in checkpoint_list(checkpoint)], "class_table": table.name,
                  "config": meta.config, "resize": list(resize) if resize else None,
                  "tta": None if tta is None else {"scales": list(tta[0]), "flip": tta[1]},
                  "export": export, "method": method, "git_commit": git_commit(), "command": command_line(),
                  "wall_time_s": round(time.time() - start, 1), "peak_rss_mib": round(peak_rss_mib(), 1)})
    if out is not None:
        result.write(out)
        atomic_write_text(Path(out) / "summary.md", _summary(result))
        if rows and figure_frames:
            _figure(model, data, result, figure_frames, Path(out) / "frames.png")
    return result


def _ranges(values: tuple[int, ...]) -> list:
    """[2, 3, ..., 200] as [[2, 200]]; single values stay."""
    out, values = [], sorted(values)
    for v in values:
        if out and isinstance(out[-1], list) and out[-1][1] == v - 1:
            out[-1][1] = v
        elif out and not isinstance(out[-1], list) and out[-1] == v - 1:
            out[-1] = [out[-1], v]
        else:
            out.append(v)
    return out


def _summary(result: BenchmarkResult) -> str:
    m = result.manifest
    return (f"# {m['title']}: selseg `{result.suite}`\n\n{m['labelled_frames']} labelled frames of {m['frames']} "
            f"under `{m['root']}`; checkpoint(s) {', '.join(f'`{c}`' for c in m['checkpoint'])} (class table "
            f"{m['class_table']}); network input {'native' if m['resize'] is None else 'x'.join(map(str, m['resize']))}; "
            f"component size filters {m['component_sizes'][0]} / {m['component_sizes'][1]} px.\n\n"
            "Pixel metrics pooled over the labelled pixels inside the region of interest (percent); component "
            "metrics at each score's best pixel-F1 threshold on these frames (the toolkit's protocol).\n\n"
            f"{result.table()}\n\nPer-frame AP and FPR95: `{FRAMES_FILE}`; every number: `{BENCHMARK_FILE}`.\n")


def _figure(model, data, result: BenchmarkResult, n: int, out: Path) -> None:
    """Image | score | ground truth for the ``n`` best and ``n`` worst frames by AP."""
    from selseg.deployment.overlay import heat
    from selseg.evaluation.plots import plot_image_grid

    scored = [r for r in result.frames if r["scorers"][result.score]["ap"] == r["scorers"][result.score]["ap"]]
    ranked = sorted(scored, key=lambda r: -r["scorers"][result.score]["ap"])
    chosen = ranked[:n] + [r for r in ranked[-n:] if r not in ranked[:n]]
    index = {f.name: i for i, f in enumerate(data.frames)}
    panels, labels = [], []
    with torch.no_grad():
        for row in chosen:
            item = data[index[row["name"]]]
            outputs = model(item["image"][None])
            s = ALL_SCORERS[result.score](outputs)[0].float().numpy()
            target = item["ood_target"].numpy()
            truth = np.zeros((*target.shape, 3), dtype=np.uint8)
            truth[target == 1] = (255, 140, 0)
            truth[target == IGNORE_INDEX] = (90, 90, 90)
            panels.append([item["image"].numpy().transpose(1, 2, 0), heat(np.clip(s, 0, 1)), truth])
            labels.append(f"{row['name'][:28]}\nAP {100 * row['scorers'][result.score]['ap']:.1f}")
    if panels:
        plot_image_grid(panels, ["image", f"{result.score} (bright: anomalous)", "anomaly (orange), void (grey)"],
                        labels, f"{result.suite}: the best and worst frames by AP", out)
