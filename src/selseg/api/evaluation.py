"""Evaluating a checkpoint on a labelled folder, and choosing its operating points on another."""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

from selseg.api.arguments import (ArgumentError, check_fraction, check_label_ids, check_non_negative, check_positive,
                                  check_resize, check_scorer)
from selseg.conventions import COMPONENT_SIZES, DEFAULT_SCORER, DEFAULT_TPR, IGNORE_INDEX, OOD_LABEL, REPORTED_COVERAGES
from selseg.data.class_table import ClassTable, get_class_table, same_classes
from selseg.data.labelled_ood_folder import LabelledOoDFolder
from selseg.data.split_test_set import SplitTestSet
from selseg.data.segnet_layout import find_pairs
from selseg.evaluation.calibration import (Calibration, calibrate_evaluator, calibrated_metrics, calibration_path,
                                          tta_record)
from selseg.evaluation.evaluate import evaluate
from selseg.evaluation.examples import write_worst_best
from selseg.evaluation.result import EvaluationResult
from selseg.evaluation.scores import ENSEMBLE_SCORERS, NATIVE_SCORERS, scorer_names
from selseg.evaluation.shifted_testset import frame_groups
from selseg.api.network import check_tta, checkpoint_list, is_ensemble, load_network
from selseg.api.paths import (check_input_file, check_input_folder, check_not_an_input, check_output_file,
                              check_output_folder, earlier_results, refuse_earlier_result, remove_results)
from selseg.data.class_map import ClassMap
from selseg.model.checkpoint import CheckpointMeta
from selseg.model.digest import weights_sha256
from selseg.model.zoo import is_shipped_file
from selseg.evaluation.risk_control import METHODS as RISK_METHODS, certify_evaluator, frame_statistics
from selseg.progress import ProgressCallback
from selseg.provenance import command_line, git_commit


def listing_checksum(paths: list[Path]) -> str:
    """sha256 of the sorted file names and sizes (cheap on thousands of images; it changes
    when a file is added, removed, renamed or resized, not when bytes change in place)."""
    h = hashlib.sha256()
    for p in sorted(paths):
        h.update(f"{p.name}\t{p.stat().st_size}\n".encode())
    return h.hexdigest()


def test_set_checksum(images: str | Path, labels: str | Path) -> str:
    """The ``listing_sha256`` an evaluation of the folder pair records: what tells two builds
    of a test set apart (a rebuilt selection, other frames)."""
    return _pairs_checksum(find_pairs(Path(images), Path(labels)))


def _pairs_checksum(pairs) -> str:
    return listing_checksum([p.image for p in pairs] + [p.label for p in pairs])


def check_class_table(meta: CheckpointMeta, wanted: str | None, images: Path | None, have: ClassTable | None = None,
                      labelled: ClassTable | None = None, source: str = "the test set") -> None:
    """Refuses a checkpoint whose classes (``have``: the class table its outputs are in, by
    default its own) differ from the class table ``wanted`` (a name), from the one a test
    set built by ``make-ood-testset`` records in its manifest.json (beside ``images``), or
    from ``labelled``, the table ``source`` is labelled in."""
    have = have or meta.class_table
    trained = (f"trained on class table {have.name!r}" if have.name == meta.class_table.name else
               f"mapped to class table {have.name!r}")
    if wanted is not None and not same_classes(have, get_class_table(wanted)):
        raise ArgumentError(f"{meta.path}: {trained}, not {wanted!r} (other classes)")
    manifest = Path(images).parent / "manifest.json" if images is not None else None
    recorded = json.loads(manifest.read_text()).get("class_table") if manifest and manifest.is_file() else None
    if recorded:
        labelled, source = ClassTable.from_dict(recorded), f"{manifest} says the test set"
    if labelled is not None and not same_classes(have, labelled):
        hint = "" if have.name != meta.class_table.name else " (a class map, --label-map SOURCE:TARGET, scores it in that table)"
        raise ArgumentError(f"{meta.path}: {trained}, but {source} is labelled with {labelled.name!r}: its class ids "
                            f"mean other classes{hint}")


def check_component_sizes(sizes, name: str = "component_sizes") -> tuple[int, int]:
    """(predicted, ground truth) component size filters in pixels, each >= 0 (0: no filter)."""
    try:
        pred, gt = sizes
    except (TypeError, ValueError):
        raise ArgumentError(f"{name}={sizes!r} must be two sizes in pixels (predicted, ground truth)") from None
    return check_non_negative(pred, f"{name}[0]"), check_non_negative(gt, f"{name}[1]")


def read_matching_calibration(calibration: str | Path, table: ClassTable, resize, doing: str = "evaluating",
                              tta: tuple[tuple[float, ...], bool] | None = None, model=None) -> Calibration:
    """The calibration file, refused when its thresholds do not hold for a network of ``table``
    run at ``resize`` with test-time augmentation ``tta`` (another class table, another
    resolution, other views), or, given the ``model``, for other weights than the calibrated
    network's (its recorded ``network_sha256``)."""
    cal = Calibration.read(calibration)
    reason = cal.mismatch(table.name, resize, doing, tta_record(tta))
    if reason is None and model is not None and cal.network_sha256 is not None:
        if weights_sha256(model) != cal.network_sha256:
            reason = (f"it was made for another network ({cal.checkpoint}, weights sha256 "
                      f"{cal.network_sha256[:12]}...), not this checkpoint's: its thresholds do not hold here; "
                      "calibrate this checkpoint (selseg calibrate)")
    if reason is not None:
        raise ArgumentError(f"{calibration}: {reason}")
    return cal


def _checkpoint_record(checkpoint) -> str | list[str]:
    paths = checkpoint_list(checkpoint)
    return str(paths[0]) if len(paths) == 1 else [str(p) for p in paths]


def _check_score_needs(score: str, mapped: bool, ensemble: bool) -> None:
    if score in NATIVE_SCORERS and not mapped:
        raise ArgumentError(f"score={score!r} is a softmax score on the network's own classes before a class map "
                            "groups them: it needs label_map")
    if score in ENSEMBLE_SCORERS and not ensemble:
        raise ArgumentError(f"score={score!r} measures how an ensemble's members disagree: give several checkpoints "
                            "(or test-time augmentation)")


def check_test_data(images, labels, test_set) -> None:
    """Exactly one test source: a labelled folder pair (two folders that exist) or a dataset split."""
    folder = images is not None or labels is not None
    if (test_set is not None and folder) or (test_set is None and (images is None or labels is None)):
        raise ArgumentError("give images and labels (--images, --labels: a labelled folder pair) or test_set "
                            "(--test-set FORMAT:ROOT:SPLIT[:PART]: a dataset split), not both")


def check_test_paths(images, labels, test_set) -> None:
    """The folders of a labelled folder pair exist (checked after the values, before the work)."""
    if test_set is None:
        check_input_folder(images, "images")
        check_input_folder(labels, "labels")


def open_test_data(images, labels, test_set, *, table: ClassTable, meta: CheckpointMeta, class_table: str | None,
                   ood_id: int, ignore_id: int, ood_only: bool, resize):
    """The labelled folder pair (``images`` + ``labels``) or the dataset split ``test_set``
    (``FORMAT:ROOT:SPLIT[:PART]``, :mod:`selseg.data.split_test_set`) a network in class table
    ``table`` is scored on, after refusing a test set labelled in other classes; and the
    manifest's record of where it came from."""
    if test_set is None:
        check_class_table(meta, class_table, Path(images), table)
        check_label_ids(ood_id, ignore_id, len(table.class_names), ood_only)
        return (LabelledOoDFolder(images, labels, len(table.class_names), ood_id, ignore_id, ood_only, resize),
                {"images": str(images), "labels": str(labels)})
    data = SplitTestSet(test_set, resize, class_table)  # labels in class_table, by default the format's
    check_class_table(meta, class_table, None, table, data.class_table, str(data.spec))
    return data, {"test_set": str(data.spec)}


EVALUATION_OUTPUTS = ("metrics.json", "examples_worst.png", "examples_best.png")  # what evaluate writes in out


def evaluate_checkpoint(checkpoint: str | Path | list, *, images: str | Path | None = None,
                        labels: str | Path | None = None, test_set: str | None = None,
                        out: str | Path | None = None, ood_id: int = OOD_LABEL, ignore_id: int = IGNORE_INDEX,
                        ood_only: bool = False, resize: tuple[int, int] | None = None, score: str = DEFAULT_SCORER,
                        class_table: str | None = None, batch_size: int = 4, calibration: str | Path | None = None,
                        bootstrap: int = 0, examples: int = 0, component_sizes: tuple[int, int] = COMPONENT_SIZES,
                        group_by: str | None = None, label_map: str | ClassMap | None = None,
                        tta_scales: tuple[float, ...] | None = None, tta_flip: bool = False,
                        overwrite: bool = False, progress: ProgressCallback | None = None) -> EvaluationResult:
    """Evaluates a checkpoint on a labelled folder (``images`` + ``labels`` PNGs holding class
    ids, ``ood_id`` for OoD pixels and ``ignore_id`` for void) with every scorer.

    Args:
        test_set: instead of ``images`` and ``labels``, a dataset split as published,
            ``FORMAT:ROOT:SPLIT[:PART]`` (e.g. ``idd_lite:../shared/data/idd-lite:train:test``):
            every labelled pixel in-distribution, the labels in the format's class table (or
            ``class_table``).
        checkpoint: a checkpoint, or a list of several of one class table: their ensemble
            (mean probabilities; scores ``mutual_information`` and ``ood_decoder_spread`` too).
        out: a folder for ``metrics.json`` (and the example figures); None writes nothing.
        ood_only: the labels carry no classes (0 = in-distribution).
        resize: (H, W) to evaluate at (labels nearest).
        score: the headline scorer (every scorer is in the result).
        class_table: refuse a checkpoint trained on another class table.
        calibration: a calibration file: the test metrics at its validation-chosen thresholds too.
        bootstrap: resamples of the images for 95% intervals (0: none).
        examples: also draw the N worst and N best images by mIoU (needs ``out``).
        component_sizes: SegmentMeIfYouCan size filters (predicted, ground truth) in pixels.
        group_by: a key the test set's manifest records per frame (``family``, ``corruption``,
            ``severity`` of a make-shifted-testset folder): segmentation and coverage metrics per
            group too, in ``result.groups`` (same pass).
        label_map: a class map ``SOURCE:TARGET`` (e.g. ``camvid:idd_level1``): the network is
            scored in the target table (labels in its train ids), its probabilities summed per
            group; the native softmax scores (``*_native``) are reported beside the grouped ones.
        tta_scales, tta_flip: test-time augmentation: the network run on the frame at these
            scales and (``tta_flip``) mirrored too, the views' probabilities averaged; the views'
            disagreement is scored as an ensemble's (``mutual_information``, ``ood_decoder_spread``).
        overwrite: replace an earlier evaluation in ``out`` (its ``metrics.json`` and example
            figures, removed when this one is written); without it an earlier one is refused.
        progress: ``progress(what, done, total)`` after each batch.
    """
    start = time.time()
    check_test_data(images, labels, test_set)
    check_scorer(score, classwise=True)
    resize = check_resize(resize)
    check_positive(batch_size, "batch_size")
    check_non_negative(bootstrap, "bootstrap")
    check_non_negative(examples, "examples")
    component_sizes = check_component_sizes(component_sizes)
    check_label_ids(ood_id, ignore_id)
    if examples and out is None:
        raise ArgumentError("examples > 0 needs out (the folder the figures go to)")
    tta = check_tta(tta_scales, tta_flip)
    ensemble = is_ensemble(checkpoint)
    _check_score_needs(score, label_map is not None, ensemble or tta is not None)
    if group_by is not None and test_set is not None:
        raise ArgumentError("group_by reads a make-shifted-testset folder's manifest: it needs images and labels, "
                            "not test_set")
    check_test_paths(images, labels, test_set)
    if out is not None:
        check_output_folder(out)
    if calibration is not None:
        check_input_file(calibration, "calibration", "calibration file")
    earlier = [] if out is None else refuse_earlier_result(earlier_results(out, EVALUATION_OUTPUTS),
                                                             overwrite=overwrite, what="an earlier evaluation")
    model, meta, table = load_network(checkpoint, label_map, tta)
    data, source = open_test_data(images, labels, test_set, table=table, meta=meta, class_table=class_table,
                                  ood_id=ood_id, ignore_id=ignore_id, ood_only=ood_only, resize=resize)
    names = table.class_names
    groups = None
    if group_by is not None:
        try:
            groups = frame_groups(images, group_by)
        except ValueError as err:
            raise ArgumentError(f"group_by={group_by!r}: {err}") from None
        unlisted = sorted({p.image.stem for p in data.pairs} - set(groups))
        if unlisted:
            raise ArgumentError(f"group_by={group_by!r}: {len(unlisted)} images of {images} are not in its manifest, "
                                f"e.g. {unlisted[0]}")
    cal = read_matching_calibration(calibration, table, resize, tta=tta, model=model) if calibration is not None else None
    # the classwise scorers rank within the classes by the calibration's validation counts
    cdfs = cal.class_cdfs() if cal is not None else {}
    base_scorers = scorer_names(class_mapped=label_map is not None, ensemble=ensemble or tta is not None)
    if score not in base_scorers and score not in cdfs:
        raise ArgumentError(f"score={score!r} ranks the scores within each predicted class by a validation set: it "
                            "needs a calibration that holds it" + (f" ({calibration} does not: recalibrate it)"
                                                                   if calibration is not None else ""))
    scorers = (*base_scorers, *cdfs)
    # component metrics at the validation-chosen best-F1 (= best-IoU) threshold when calibrated
    val_thresholds = {n: e["iou_threshold"] for n, e in (cal.scorers if cal else {}).items() if "iou_threshold" in e}
    ev = evaluate(model, data, names, batch_size, scorers=scorers, per_image=bootstrap > 0,
                  component_thresholds=val_thresholds, component_sizes=component_sizes, progress=progress,
                  what="evaluating", groups=groups, class_cdfs=cdfs)
    seg = ev.segmentation()
    ood = ev.ood()  # once: each call computes every scorer's curves over 2^20 bins
    for name in val_thresholds:
        ood[name]["components"]["threshold_from"] = "validation best F1 threshold"
    has_ood = any(int(h.counts[1].sum()) for h in ev.ood_hist.values())
    # the other scorers: SegmentMeIfYouCan's own protocol, the test set's best pixel F1
    # threshold, which needs a second pass (not for the classwise scorers: they are for coverage)
    best = {n: m["best_threshold"] for n, m in ood.items()
            if n in base_scorers and n not in val_thresholds and m.get("best_threshold") == m.get("best_threshold")}
    if best and has_ood:
        second = evaluate(model, data, names, batch_size, scorers=tuple(best), component_thresholds=best,
                          component_sizes=component_sizes, progress=progress, what="component metrics")
        for name, acc in second.components.items():
            ood[name]["components"] = {**acc.result(),
                                       "threshold_from": "test best F1 threshold (SegmentMeIfYouCan's protocol)"}
    calibrated = calibrated_metrics(ev, cal) if cal is not None else {}
    result = EvaluationResult(
        score=score, seg=seg["seg"],
        scorers={name: {"ood": ood[name], "coverage": seg["coverage"][name], "failure": seg["failure"][name],
                        "calibrated": calibrated.get(name)} for name in scorers},
        bootstrap=ev.per_image.bootstrap(bootstrap) if bootstrap > 0 else None,
        groups=ev.group_results() if groups is not None else None,
        manifest={"group_by": group_by, "checkpoint": _checkpoint_record(checkpoint), "class_table": table.name,
                  "config": meta.config,
                  "label_map": None if label_map is None else model.class_map.to_dict(),
                  "tta": tta_record(tta),
                  "git_commit": git_commit(), **source,
                  "image_count": len(data), "listing_sha256": _pairs_checksum(data.pairs),
                  "ood_id": ood_id, "ignore_id": ignore_id, "ood_only": ood_only,
                  "resize": list(resize) if resize else None, "seed": None if ensemble else meta.config.get("seed"),
                  "calibration": str(calibration) if calibration is not None else None, "command": command_line(),
                  "wall_time_s": round(time.time() - start, 1)})
    if out is not None:
        remove_results(earlier)
        result.write(out)
        if examples > 0:
            write_worst_best(model, data, table, examples, Path(out), progress=progress)
    return result


def calibrate(checkpoint: str | Path, *, images: str | Path | None = None, labels: str | Path | None = None,
              test_set: str | None = None, class_table: str | None = None, ood_id: int = OOD_LABEL,
              ignore_id: int = IGNORE_INDEX, ood_only: bool = False, resize: tuple[int, int] | None = None,
              tpr: float = DEFAULT_TPR, coverages: tuple[float, ...] = REPORTED_COVERAGES, batch_size: int = 4,
              out: str | Path | None = None, label_map: str | ClassMap | None = None,
              tta_scales: tuple[float, ...] | None = None, tta_flip: bool = False,
              risks: tuple[float, ...] = (), delta: float = 0.1, risk_method: str | None = None, per_class: bool = False,
              overwrite: bool = False, progress: ProgressCallback | None = None) -> Calibration:
    """Chooses every scorer's operating points on a validation folder (same format as
    :func:`evaluate_checkpoint`'s, or its ``test_set`` split) and writes them to ``out`` (default
    ``CHECKPOINT.calibration.json``); with ``label_map`` in the map's target table (the
    calibration records that table: it serves evaluations through the same map only).
    ``class_table``: refuse a network in other classes (with ``test_set``: the labels' table too).

    ``risks``: error rates of accepted pixels to certify for every scorer
    (:mod:`selseg.evaluation.risk_control`, the validation frames as exchangeable units):
    ``risk_method`` ``"ltt-wsr"`` (Learn then Test with betting p-values: with probability
    >= 1 - ``delta`` the risk of the threshold is <= alpha; the default, chosen on validation
    frames), ``"ltt"`` (the same with Hoeffding-Bentkus p-values) or ``"crc"`` (conformal risk
    control: the expected error <= alpha); ``per_class``: the worst class's error instead (LTT
    with Hoeffding-Bentkus p-values, the default there). Each certificate, or why none
    could be given with the smallest certifiable risk, goes into the calibration's ``certified``.
    An existing calibration file is refused unless ``overwrite``."""
    check_test_data(images, labels, test_set)
    check_fraction(tpr, "tpr", zero=False)
    if not coverages or not all(0 < c <= 1 for c in coverages):
        raise ArgumentError(f"coverages={list(coverages)} must be in (0, 1]")
    resize = check_resize(resize)
    check_positive(batch_size, "batch_size")
    check_label_ids(ood_id, ignore_id)
    ensemble = is_ensemble(checkpoint)
    if ensemble and out is None:
        raise ArgumentError("an ensemble's calibration needs out (there is no one checkpoint to put it beside)")
    tta = check_tta(tta_scales, tta_flip)
    if tta is not None and out is None:
        raise ArgumentError("a test-time-augmented calibration needs out (the checkpoint's own calibration is for the "
                            "network alone)")
    risks = tuple(float(a) for a in risks)
    for a in risks:
        check_fraction(a, "risk", zero=False, one=False)
    check_fraction(delta, "delta", zero=False, one=False)
    if risk_method is None:
        risk_method = "ltt" if per_class else "ltt-wsr"
    if risk_method not in RISK_METHODS:
        raise ArgumentError(f"risk_method={risk_method!r} must be one of {list(RISK_METHODS)}")
    if per_class and risk_method != "ltt":
        raise ArgumentError("per_class certifies the worst class's error by Learn then Test with Hoeffding-Bentkus "
                            "p-values: risk_method='ltt'")
    check_test_paths(images, labels, test_set)
    first = checkpoint_list(checkpoint)[0]  # a path, or a shipped network's weights file
    if out is None and is_shipped_file(first):
        raise ArgumentError(f"checkpoint={checkpoint}: a shipped network's calibration ships with it, read-only; "
                            "give out")
    target = Path(out) if out is not None else calibration_path(first)
    check_output_file(target)
    check_not_an_input([target], checkpoint_list(checkpoint))
    # (replaced atomically when the new one is written)
    refuse_earlier_result([target] if target.exists() else [], overwrite=overwrite, what="an earlier calibration")
    model, meta, table = load_network(checkpoint, label_map, tta)
    data, source = open_test_data(images, labels, test_set, table=table, meta=meta, class_table=class_table, ood_id=ood_id,
                                  ignore_id=ignore_id, ood_only=ood_only, resize=resize)
    names = table.class_names
    ev = evaluate(model, data, names, batch_size, scorers=scorer_names(class_mapped=label_map is not None,
                                                          ensemble=ensemble or tta is not None),
                  per_image=bool(risks), progress=progress, what="calibrating")
    record = _checkpoint_record(checkpoint)
    cal = Calibration(checkpoint=record if isinstance(record, str) else " + ".join(record), class_table=table.name, validation_images=source.get("images", source.get("test_set")),
                      validation_labels=source.get("labels", source.get("test_set")), image_count=ev.images, tpr=tpr,
                      resize=list(resize) if resize else None, tta=tta_record(tta),
                      scorers=calibrate_evaluator(ev, tpr=tpr, coverages=tuple(coverages)),
                      certified=certify_evaluator(ev, risks, delta, risk_method, per_class) if risks else {},
                      frame_statistics=frame_statistics(ev) if risks else {}, network_sha256=weights_sha256(model))
    cal.write(Path(out) if out is not None else calibration_path(first))
    return cal
