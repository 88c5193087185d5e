"""``selseg select-for-labelling``: a labelling queue over a pool of unlabelled frames, ordered
by what the network rejects in them (:mod:`selseg.evaluation.frame_selection`)."""

from __future__ import annotations

import csv
import io
import json
import time
from pathlib import Path

import numpy as np
import torch

from selseg.api.arguments import (ArgumentError, check_fraction, check_non_negative, check_positive, check_resize,
                                  check_scorer)
from selseg.api.evaluation import read_matching_calibration
from selseg.api.network import check_tta, checkpoint_list, is_ensemble, load_network
from selseg.api.paths import check_input_file, check_input_folder, check_output_file
from selseg.conventions import DEFAULT_SCORER
from selseg.data.class_map import ClassMap
from selseg.data.errors import DatasetError
from selseg.data.image_io import IMAGE_EXTENSIONS, list_images, read_rgb, resized
from selseg.evaluation.frame_selection import SELECTION_RULES, FrameStats, order_frames
from selseg.evaluation.scores import ALL_SCORERS, scorer_names
from selseg.files import atomic_write_text
from selseg.progress import ProgressCallback, tracked
from selseg.provenance import command_line, git_commit

QUEUE_FIELDS = ("rank", "frame", "rule", "value", "mean_score")
# rejected-share without a calibration: the pool's own threshold, from this many pixels a frame
POOL_SAMPLE_PIXELS = 4096


def pool_frames(pool: str | Path) -> tuple[list[Path], list[str]]:
    """The images under ``pool`` (recursive) and their names in a queue: each one's path under ``pool``."""
    root = Path(pool)
    files = list_images(root, recursive=True, extensions=IMAGE_EXTENSIONS)
    return files, [f.relative_to(root).as_posix() for f in files]


def _network_input(path: Path, resize: tuple[int, int] | None) -> torch.Tensor:
    image = read_rgb(path)
    if resize is not None:
        image = resized(image, resize)
    return torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))[None]


def pooled_features(outputs: dict[str, torch.Tensor]) -> np.ndarray:
    """A frame's encoder features averaged over its positions, [C] (k-center's space)."""
    return outputs["features"][0].float().mean(dim=(1, 2)).numpy()


def select_for_labelling(checkpoint, *, pool: str | Path, count: int, out: str | Path, rule: str = "rejected-share",
                         score: str = DEFAULT_SCORER, calibration: str | Path | None = None, coverage: float = 0.6,
                         resize: tuple[int, int] | None = None, label_map: str | ClassMap | None = None,
                         seed: int = 0, candidates: float = 4.0, exclude: list[str] | tuple[str, ...] = (),
                         tta_scales: tuple[float, ...] | None = None, tta_flip: bool = False,
                         progress: ProgressCallback | None = None) -> list[dict]:
    """Scores every image under ``pool`` (recursive) and writes the first ``count`` of the
    labelling queue by ``rule`` to ``out`` (``.csv`` or ``.json``: rank, frame (its path under
    ``pool``), rule, the value it was ranked by, its mean score); returns the rows.

    Args:
        rule: one of :data:`~selseg.evaluation.frame_selection.SELECTION_RULES`.
        score: the pixel score the rules read (``mutual-information`` uses the ensemble's).
        calibration: ``rejected-share``: the calibration whose ``score`` threshold at ``coverage``
            decides which pixels are rejected (chosen on validation data). None: the pool's own
            threshold, the ``coverage`` quantile of its pixel scores (no labels needed: a new
            domain's pool), estimated from :data:`POOL_SAMPLE_PIXELS` pixels a frame, and the
            shares from the same pixels.
        label_map: score the network in another class table (the pool's, e.g. ``camvid:idd_level1``).
        seed: the ``random`` rule's permutation.
        candidates: ``k-center``: the diverse choice is made among this many times ``count``
            frames of highest mean score.
        exclude: frames (paths under ``pool``) already labelled: never queued.
    """
    start = time.time()
    if rule not in SELECTION_RULES:
        raise ArgumentError(f"rule={rule!r} must be one of {', '.join(SELECTION_RULES)}")
    check_positive(count, "count")
    check_non_negative(seed, "seed")
    resize = check_resize(resize)
    check_fraction(coverage, "coverage", zero=False)
    tta = check_tta(tta_scales, tta_flip)
    ensemble = is_ensemble(checkpoint) or tta is not None
    if rule == "mutual-information":
        if not ensemble:
            raise ArgumentError("rule='mutual-information' needs an ensemble (several checkpoints) or test-time "
                                "augmentation")
        score = "mutual_information"
    check_scorer(score)
    if rule == "k-center" and ensemble:
        raise ArgumentError("rule='k-center' reads one network's encoder features: give one checkpoint, no TTA")
    if candidates < 1:
        raise ArgumentError(f"candidates={candidates} must be >= 1 (a multiple of count)")
    suffix = Path(out).suffix.lower()
    if suffix not in (".csv", ".json"):
        raise ArgumentError(f"out={str(out)!r} must end in .csv or .json (the queue's format)")
    check_input_folder(pool, "pool")
    check_output_file(out)
    threshold = None
    if calibration is not None:
        check_input_file(calibration, "calibration", "calibration file")
    model, meta, table = load_network(checkpoint, label_map, tta)
    if calibration is not None:
        cal = read_matching_calibration(calibration, table, resize, "selecting", tta)
        try:
            threshold = cal.coverage_threshold(score, coverage)
        except KeyError as err:
            raise ArgumentError(str(err).strip('"')) from None
    if score not in scorer_names(class_mapped=label_map is not None, ensemble=ensemble):
        raise ArgumentError(f"score={score!r} is not computed for this network")
    files, names = pool_frames(pool)
    excluded = set(exclude)
    unknown = sorted(excluded - set(names))
    if unknown:
        raise ArgumentError(f"exclude: {len(unknown)} frames are not in {pool}, e.g. {unknown[0]}")
    kept = [(f, n) for f, n in zip(files, names) if n not in excluded]
    if not kept:
        raise DatasetError(f"{pool}: no images to select from" + (" (every one excluded)" if files else ""))
    means, shares, feats, samples = [], [], [], []
    from_pool = rule == "rejected-share" and threshold is None
    pixels = np.random.default_rng(0)
    model.eval()
    with torch.no_grad():
        for f, _ in tracked(kept, "scoring the pool", len(kept), progress, lambda _: 1):
            x = _network_input(f, resize)
            outputs = model(x, return_embeddings=True) if rule == "k-center" else model(x)
            s = ALL_SCORERS[score](outputs)[0].double()
            means.append(float(s.mean()))
            if threshold is not None:
                shares.append(float((s >= threshold).double().mean()))  # accepted: score < threshold
            elif from_pool:
                flat = s.flatten().numpy()
                samples.append(flat[pixels.choice(flat.size, min(POOL_SAMPLE_PIXELS, flat.size), replace=False)])
            if rule == "k-center":
                feats.append(pooled_features(outputs))
        # k-center: the frames labelled already are its first centres (their features too)
        labelled_feats = ([pooled_features(model(_network_input(f, resize), return_embeddings=True))
                           for f, n in tracked([(f, n) for f, n in zip(files, names) if n in excluded],
                                               "features of the labelled frames", len(excluded), progress,
                                               lambda _: 1)]
                          if rule == "k-center" and excluded else [])
    if from_pool:  # the coverage quantile of the pool's pixels (equal weight a frame)
        threshold = float(np.quantile(np.concatenate(samples), coverage))
        shares = [float((x >= threshold).mean()) for x in samples]
    stats = FrameStats([n for _, n in kept], np.array(means),
                       np.array(shares) if threshold is not None else None,
                       np.stack(feats) if feats else None, np.stack(labelled_feats) if labelled_feats else None)
    queue = order_frames(stats, rule, count, seed=seed, candidates=candidates)
    rows = [{"rank": r + 1, "frame": stats.names[i], "rule": rule, "value": v, "mean_score": float(stats.mean_score[i])}
            for r, (i, v) in enumerate(queue)]
    if suffix == ".json":
        atomic_write_text(out, json.dumps({
            "rule": rule, "score": score, "count": len(rows), "of": len(kept), "queue": rows,
            "manifest": {"pool": str(pool), "checkpoint": [str(p) for p in checkpoint_list(checkpoint)],
                         "class_table": table.name,
                         "calibration": None if calibration is None else str(calibration),
                         "threshold_from": ("calibration" if calibration is not None else "pool" if from_pool
                                            else None),
                         "coverage": coverage if threshold is not None else None, "threshold": threshold,
                         "resize": list(resize) if resize else None, "seed": seed, "candidates": candidates,
                         "excluded": len(excluded), "git_commit": git_commit(), "command": command_line(),
                         "wall_time_s": round(time.time() - start, 1)}}, indent=1, allow_nan=True))
    else:
        text = io.StringIO()
        writer = csv.DictWriter(text, QUEUE_FIELDS, lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({**row, "value": "" if row["value"] != row["value"] else f"{row['value']:.6f}",
                             "mean_score": f"{row['mean_score']:.6f}"})
        atomic_write_text(out, text.getvalue())
    return rows
