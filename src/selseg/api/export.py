"""A checkpoint to ONNX, checked against onnxruntime."""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

import torch

from selseg.api.network import check_tta, checkpoint_list, load_network
from selseg.api.paths import check_input_folder, check_not_an_input, check_output_file, refuse_earlier_result
from selseg.api.arguments import ArgumentError, check_frame_size, check_label_ids, check_positive, check_resize, check_scorer
from selseg.conventions import DEFAULT_SCORER, IGNORE_INDEX, OOD_LABEL
from selseg.deployment.graph_metadata import write_graph_metadata
from selseg.evaluation.calibration import calibration_path
from selseg.files import atomic_output
from selseg.model.deployed import DeployedSegmenter


@dataclass
class ExportResult:
    path: Path
    max_abs_difference: float | None  # onnxruntime vs PyTorch on a probe input; None without onnxruntime
    int8_path: Path | None = None  # the int8 graph, with int8=True
    calibrations: list[Path] = field(default_factory=list)  # the checkpoint's calibration, copied beside each graph


def int8_path(out: str | Path) -> Path:
    """Where the int8 graph of the fp32 graph ``out`` goes: ``NAME.int8.onnx`` beside it."""
    out = Path(out)
    return out.with_name(f"{out.stem}.int8{out.suffix or '.onnx'}")


def export_onnx(checkpoint: str | Path | list, *, out: str | Path, height: int = 360, width: int = 480,
                opset: int = 17, int8: bool = False, calibration_images: str | Path | None = None,
                calibration_count: int = 200, calibration_method: str = "minmax",
                tta_scales: tuple[float, ...] | None = None, tta_flip: bool = False,
                overwrite: bool = False) -> ExportResult:
    """Writes ``out``: RGB in [0, 1] ``images`` [B, 3, H, W] -> ``seg_logits``, ``ood_logits``,
    with dynamic batch, height and width (the example size only traces the graph); checks it
    with onnxruntime on another size. With ``int8``, also ``NAME.int8.onnx``: onnxruntime's
    static int8 quantisation (QDQ, per-channel weights), activation ranges calibrated on
    ``calibration_count`` frames of the folder ``calibration_images`` (evenly spaced over its
    sorted files, e.g. training frames) at ``height`` x ``width``.

    Each graph carries the checkpoint's class table in its metadata
    (selseg.deployment.graph_metadata); a calibration the checkpoint has
    (``CHECKPOINT.calibration.json``, from ``selseg calibrate``) is copied beside each graph as
    ``GRAPH.calibration.json``, so ``predict --coverage`` works from the graph alone (its
    thresholds are the PyTorch network's: the parity report says how far the int8 graph's
    rejected mask moves at them).

    ``checkpoint`` a list of several: their ensemble as one graph (every member inside it, the
    outputs the log of the mean probabilities and the logit of the mean OoD probability, as
    :class:`~selseg.model.ensemble.Ensemble` gives them); ``tta_flip`` / ``tta_scales``: the
    views of test-time augmentation inside the graph too. Such a graph serves the softmax and
    OoD-decoder scores (its ``seg_logits`` are log-probabilities: MaxLogit and energy of them
    are not the members'); no single checkpoint's calibration is copied beside it.

    An existing ``out`` (or int8 graph) is refused unless ``overwrite``; an int8 export that
    fails removes the fp32 graph it wrote first, so a failed export leaves no graph."""
    check_positive(height, "height")
    check_positive(width, "width")
    check_frame_size(height, width, "height x width")
    check_positive(calibration_count, "calibration_count")
    if not 7 <= check_positive(opset, "opset") <= 21:
        raise ArgumentError(f"opset={opset} must be an ONNX opset torch exports, 7-21")
    frames = None
    if int8:
        from selseg.data.image_io import image_size, list_images

        if calibration_images is None:
            raise ArgumentError("int8 needs calibration_images (--calibration-images DIR), a folder of frames")
        check_input_folder(calibration_images, "calibration_images")
        files = list_images(Path(calibration_images))
        if not files:
            raise ArgumentError(f"calibration_images={str(calibration_images)!r} holds no images")
        step = max(1, len(files) // calibration_count)
        frames = files[::step][:calibration_count]
        for frame in frames:  # every header (and its size) read before anything is exported
            image_size(frame, "header")
    elif calibration_images is not None:
        raise ArgumentError(f"calibration_images={calibration_images} is for int8 (--int8): the fp32 graph needs no "
                            "calibration")
    tta = check_tta(tta_scales, tta_flip)
    paths = checkpoint_list(checkpoint)  # each checked: a file that exists
    check_output_file(out)
    targets = [Path(out), *([int8_path(out)] if int8 else [])]
    check_not_an_input(targets, paths)
    refuse_earlier_result([t for t in targets if t.exists() or t.is_symlink()], overwrite=overwrite, what=None)
    model, meta, _ = load_network(paths if len(paths) > 1 else paths[0], None, tta)
    combined = len(paths) > 1 or tta is not None
    source = " + ".join(p.name for p in paths) + (f" (test-time augmentation {tta})" if tta else "")
    deployed = DeployedSegmenter(model).eval()
    example = torch.rand(1, 3, height, width)
    with atomic_output(out) as partial:  # the graph appears at out only once it is whole, metadata included
        torch.onnx.export(deployed, (example,), str(partial), input_names=["images"],
                          output_names=["seg_logits", "ood_logits"],
                          dynamic_axes={"images": {0: "batch", 2: "height", 3: "width"},
                                        "seg_logits": {0: "batch", 2: "height", 3: "width"},
                                        "ood_logits": {0: "batch", 2: "height", 3: "width"}},
                          opset_version=opset, dynamo=False)
        write_graph_metadata(partial, meta.class_table, source)
    try:
        import onnxruntime
    except ImportError:
        return _with_calibrations(ExportResult(Path(out), None), None if combined else paths[0])
    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    probe = torch.rand(2, 3, height // 2 + 8, width // 2 + 8)  # another size: the axes are dynamic
    got = session.run(None, {"images": probe.numpy()})
    with torch.no_grad():
        ref = deployed(probe)
    result = ExportResult(Path(out), max(float((torch.from_numpy(g) - r).abs().max()) for g, r in zip(got, ref)))
    if frames is not None:
        from selseg.deployment.quantization import quantize_int8

        try:
            result.int8_path = quantize_int8(out, int8_path(out), frames, (height, width), calibration_method)
        except BaseException as err:  # no half export: the fp32 graph goes too
            Path(out).unlink(missing_ok=True)
            if isinstance(err, ValueError) and not isinstance(err, ArgumentError):
                raise ArgumentError(str(err)) from None
            raise
        write_graph_metadata(result.int8_path, meta.class_table, source)
    return _with_calibrations(result, None if combined else paths[0])


def _with_calibrations(result: ExportResult, checkpoint: str | Path | None) -> ExportResult:
    """The checkpoint's calibration beside each graph; a calibration left there by an earlier
    export (of another checkpoint, perhaps) removed when this checkpoint has none (or when the
    graph is an ensemble's or test-time-augmented, ``checkpoint`` None)."""
    source = calibration_path(checkpoint) if checkpoint is not None else Path("/nonexistent/none")
    for graph in (result.path, result.int8_path):
        if graph is None:
            continue
        if source.is_file():
            shutil.copyfile(source, calibration_path(graph))
            result.calibrations.append(calibration_path(graph))
        else:
            calibration_path(graph).unlink(missing_ok=True)
    return result


def measure_parity(checkpoint: str | Path, graphs: dict[str, str | Path], *, images: str | Path | None,
                   labels: str | Path | None, ood_images: str | Path | None = None, ood_labels: str | Path | None = None,
                   score: str = DEFAULT_SCORER, resize: tuple[int, int] | None = None, ignore_id: int = IGNORE_INDEX,
                   out: str | Path | None = None) -> dict:
    """Each exported graph of ``graphs`` (name -> .onnx) against the checkpoint on the same
    frames (selseg.deployment.parity): mIoU on ``images`` + ``labels`` (void ``ignore_id``),
    OoD AUROC / AP on ``ood_images`` + ``ood_labels``, the rejected mask's agreement; the
    report, written to ``out`` as JSON when given."""
    from selseg.deployment.parity import parity

    check_parity_inputs(images=images, labels=labels, ood_images=ood_images, ood_labels=ood_labels, score=score,
                        resize=resize, ignore_id=ignore_id)
    return parity(checkpoint, graphs, images=images, labels=labels, ood_images=ood_images, ood_labels=ood_labels,
                  score=score, resize=check_resize(resize), ignore_id=ignore_id, out=out)


def check_parity_inputs(*, images, labels, ood_images=None, ood_labels=None, score: str = DEFAULT_SCORER,
                        resize=None, ignore_id: int = IGNORE_INDEX) -> None:
    """:func:`measure_parity`'s arguments checked, so a command can refuse them before it exports."""
    if images is None or labels is None:
        raise ArgumentError("parity needs images and labels (a labelled folder)")
    if (ood_images is None) != (ood_labels is None):
        raise ArgumentError("parity needs ood_images and ood_labels together")
    for path, what in ((images, "images"), (labels, "labels"), (ood_images, "ood_images"), (ood_labels, "ood_labels")):
        if path is not None and not Path(path).is_dir():
            raise ArgumentError(f"{what}={str(path)!r} is not a folder")
    check_scorer(score, native=False)
    check_resize(resize)
    if not 0 <= ignore_id <= 255:
        raise ArgumentError(f"ignore_id={ignore_id} must be a label value in 0-255")
    check_label_ids(OOD_LABEL, ignore_id)
