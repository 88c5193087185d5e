"""Segmenting images and videos: segmentation, OoD score and the rejected region, written per
image, or as an overlay video with a per-frame record. Both run through one
:class:`selseg.deployment.predictor.Predictor`, from a checkpoint or an exported ONNX graph."""

from __future__ import annotations

import itertools
import json
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from selseg.api.paths import (check_output_folder, check_outside_inputs, earlier_results, refuse_earlier_result,
                              remove_results)
from selseg.api.arguments import (ArgumentError, check_fraction, check_positive, check_positive_real, check_resize,
                                  check_scorer)
from selseg.conventions import DEFAULT_SCORER
from selseg.data.errors import DatasetError
from selseg.data.image_io import IMAGE_EXTENSIONS, image_size, list_images, read_rgb
from selseg.deployment.overlay import heat, overlay, panel
from selseg.deployment.predictor import Predictor
from selseg.deployment.video import VIDEO_EXTENSIONS, FrameSource, VideoWriter, is_video
from selseg.evaluation.calibration import Calibration, calibration_path
from selseg.api.network import checkpoint_file, class_map_argument
from selseg.evaluation.scores import ALL_SCORERS, ENSEMBLE_SCORERS, NATIVE_SCORERS
from selseg.evaluation.shift_alarm import ShiftAlarm
from selseg.files import atomic_output, atomic_write_text
from selseg.output_names import check_name
from selseg.progress import ProgressCallback, tracked
from selseg.provenance import machine


OUTPUT_SUFFIXES = ("_seg_ids.png", "_seg.png", "_ood.npy", "_ood.png", "_rejected.png", "_overlay.png")
VIDEO_SUFFIXES = ("_overlay.mp4", "_video.json")
# what predict leaves in its folder: an earlier prediction is refused (or replaced whole)
PREDICTION_OUTPUTS = ("predict.json", *(f"*{suffix}" for suffix in (*OUTPUT_SUFFIXES, *VIDEO_SUFFIXES)))


@dataclass
class PredictionRun:
    """What :func:`predict` wrote: the images it read, the threshold it rejected at, the folder,
    and the name each image's outputs start with (``names[i]`` for ``images[i]``)."""

    images: list[Path]
    threshold: float | None
    out: Path
    names: list[str] = field(default_factory=list)


def gather_inputs(inputs: list[str | Path]) -> list[Path]:
    """Image files, and the images of folders (recursively), in the order given; a file
    reached twice (a folder and a file in it) once."""
    files: list[Path] = []
    seen: set[Path] = set()
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found = list_images(path, recursive=True)
            if not found:
                raise DatasetError(f"{path}: no images found")
        elif path.is_file() and path.suffix.lower() in IMAGE_EXTENSIONS:
            found = [path]
        elif path.is_file() and is_video(path):
            raise ArgumentError(f"{path} is a video: predict_video (selseg predict VIDEO) streams it")
        else:
            raise DatasetError(f"{path}: not an image file or folder")
        for f in found:
            if f.resolve() not in seen:
                seen.add(f.resolve())
                files.append(f)
    return files


def output_names(files: list[Path]) -> list[str]:
    """The name each file's outputs start with: its stem, unique among ``files`` (compared
    without case, as on macOS and Windows file systems). Files whose stems collide are told
    apart by as many of their parent folders as it takes, joined with ``__``
    (``left__frame``, ``right__frame``), and by their extension where only it differs
    (``frame.jpg``, ``frame.png``); every other file keeps its stem. A collision that remains
    is an ArgumentError naming both files."""
    groups: dict[str, list[int]] = defaultdict(list)
    for i, f in enumerate(files):
        groups[f.stem.lower()].append(i)
    names = [f.stem for f in files]
    for members in groups.values():
        if len(members) > 1:
            for i, name in zip(members, _told_apart([files[i].resolve() for i in members])):
                names[i] = name
    first: dict[str, int] = {}
    for i, name in enumerate(names):
        j = first.setdefault(name.lower(), i)
        if j != i:
            raise ArgumentError(f"inputs: {files[j]} and {files[i]} would both write {name}_*; predict them into "
                                f"separate out folders")
    return names


def _told_apart(paths: list[Path]) -> list[str]:
    """Names for files of one stem: the fewest parent folders (then the extension) that make
    them differ; the stems alone where nothing does (the caller refuses those)."""
    depth = max(len(p.parent.parts) for p in paths)
    for k in range(depth + 1):
        for with_suffix in (False, True):
            names = ["__".join([*(p.parent.parts[1:][-k:] if k else ()), p.stem]) + (p.suffix if with_suffix else "")
                     for p in paths]
            if len({n.lower() for n in names}) == len(names):
                return names
    return [p.stem for p in paths]


def read_calibration(checkpoint: str | Path, threshold: float | None, coverage: float | None,
                     score: str, risk: float | None = None) -> Calibration | None:
    """The checkpoint's calibration file (``CHECKPOINT.calibration.json``) when a calibrated
    ``coverage``, a certified ``risk`` or a classwise ``score`` needs it; None when none does.
    Refuses two of ``threshold``, ``coverage`` and ``risk`` first (:func:`check_operating_point`)."""
    check_operating_point(threshold, coverage, risk)
    if coverage is None and risk is None and score in ALL_SCORERS:
        return None
    path = calibration_path(checkpoint)
    if not path.is_file():
        need = (f"coverage={coverage}" if coverage is not None else f"risk={risk}" if risk is not None else
                f"score={score!r} (ranked within the predicted classes by a validation set)")
        raise ArgumentError(f"{need} needs {path}: run selseg calibrate on a validation set first")
    return Calibration.read(path)


def check_operating_point(threshold: float | None, coverage: float | None, risk: float | None) -> None:
    """At most one of ``threshold``, ``coverage`` and ``risk``: each names the operating point."""
    given = [name for name, v in (("threshold", threshold), ("coverage", coverage), ("risk", risk)) if v is not None]
    if len(given) > 1:
        raise ArgumentError(f"give one of threshold, coverage and risk, not {' and '.join(given)}")


def resolve_threshold(calibration: Calibration | None, threshold: float | None, coverage: float | None,
                      score: str, risk: float | None = None) -> float | None:
    """The rejection threshold: ``threshold`` itself, or the one ``calibration`` (from
    :func:`read_calibration`, which refused two) gives ``score`` for ``coverage``, or the
    threshold it certified for error rate ``risk`` of accepted pixels (selseg calibrate --risk)."""
    if coverage is None and risk is None:
        return threshold
    try:
        if risk is not None:
            return float(calibration.risk_threshold(score, risk)["threshold"])
        return calibration.coverage_threshold(score, coverage)
    except KeyError as err:
        raise ArgumentError(err.args[0]) from None


def write_frame_outputs(out_dir: Path, stem: str, image: np.ndarray, p, table, threshold: float | None) -> None:
    """One frame's files (:data:`OUTPUT_SUFFIXES`): ids, palette, score (npy and heat map), the
    rejected mask when there is a threshold, and the overlay."""
    check_name(stem, "output name")
    Image.fromarray(p.seg_ids).save(out_dir / f"{stem}_seg_ids.png")
    Image.fromarray(table.colorize(p.seg_ids)).save(out_dir / f"{stem}_seg.png")
    np.save(out_dir / f"{stem}_ood.npy", p.score)
    Image.fromarray(heat(p.score, threshold)).save(out_dir / f"{stem}_ood.png")
    if p.rejected is not None:
        Image.fromarray(p.rejected.astype(np.uint8) * 255).save(out_dir / f"{stem}_rejected.png")
    Image.fromarray(overlay(image, p.seg_ids, table, p.rejected)).save(out_dir / f"{stem}_overlay.png")


def predict(checkpoint: str | Path, inputs: list[str | Path], *, out: str | Path, threshold: float | None = None,
            coverage: float | None = None, score: str = DEFAULT_SCORER, resize: tuple[int, int] | None = None,
            threads: int | None = None, label_map: str | None = None, risk: float | None = None,
            overwrite: bool = False, progress: ProgressCallback | None = None) -> PredictionRun:
    """Segments image files and folders; per image ``NAME_seg_ids.png`` (train ids),
    ``NAME_seg.png`` (palette), ``NAME_ood.npy`` / ``NAME_ood.png`` (the score), with a
    threshold (or a calibrated ``coverage``) ``NAME_rejected.png``, and ``NAME_overlay.png``;
    NAME is the image's stem, or where stems collide (two folders holding ``frame.png``,
    ``frame.png`` beside ``frame.jpg``) the names :func:`output_names` gives. ``predict.json``
    lists what was done: every image and the files written for it. ``checkpoint`` is a
    ``.ckpt`` or a graph of ``selseg export`` (``.onnx``, fp32 or int8); with ``resize`` the
    outputs are at that size; with ``label_map`` (a class map ``SOURCE:TARGET``) the ids and
    colours are the target table's (each group's probabilities summed). ``risk``: the threshold
    the calibration certified for that error rate of accepted pixels (``selseg calibrate --risk``).
    A folder that holds an earlier prediction (:data:`PREDICTION_OUTPUTS`) is refused unless
    ``overwrite``; then the earlier prediction's files are removed before the first is written
    (other files in the folder stay)."""
    t, predictor, alarm = _predictor(checkpoint, threshold=threshold, coverage=coverage, score=score, resize=resize,
                                     threads=threads, label_map=label_map, out=out, inputs=inputs, risk=risk)
    earlier = refuse_earlier_result(earlier_results(out, PREDICTION_OUTPUTS), overwrite=overwrite,
                                    what="an earlier prediction")
    files = gather_inputs(inputs)
    for f in files:  # every header read before anything is written: an unreadable file stops nothing half-done
        image_size(f, "header")
    names = output_names(files)  # before anything is written
    table = predictor.class_table
    out_dir = Path(out)
    remove_results(earlier)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []

    def record(failed: dict | None = None) -> None:
        (out_dir / "predict.json").write_text(json.dumps(
            {"checkpoint": str(checkpoint), "score": score, "threshold": t, "coverage": coverage, "risk": risk,
             "images": [str(p) for p in files], "outputs": written, "failed": failed}, indent=2))

    for path, stem in tracked(list(zip(files, names)), "predicting", len(files), progress):
        try:
            frame = read_rgb(path)
        except DatasetError as err:  # say what was done and what was not, then stop
            record({"image": str(path), "error": str(err)})
            raise DatasetError(f"{err} (predicted {len(written)} of {len(files)} images before it; "
                               f"{out_dir / 'predict.json'} lists them)") from None
        image = predictor.network_frame(frame)
        p = predictor(image)
        write_frame_outputs(out_dir, stem, image, p, table, t)
        written.append({"image": str(path), "name": stem, "outputs": [
            f"{stem}{suffix}" for suffix in OUTPUT_SUFFIXES if t is not None or suffix != "_rejected.png"],
            **alarm_record(alarm, p.score)})
    record()
    return PredictionRun(files, t, out_dir, names)


@dataclass
class VideoRun:
    """What :func:`predict_video` wrote and how fast it went. ``network_seconds`` holds each
    frame's time in the Predictor (the resize to the network's size, the network, the ids and
    scores at that size); ``seconds`` the whole run, decoding, drawing and encoding included."""

    source: Path
    video: Path
    record: Path
    frames: int
    threshold: float | None
    seconds: float
    network_seconds: list[float]
    rejected_fractions: list[float | None]
    frames_expected: int | None = None  # the container's frame count (or max_frames); None: it did not say
    machine: dict = field(default_factory=dict)  # the CPU it ran on (selseg.provenance.machine): frames/s hold there

    @property
    def short(self) -> bool:
        """Fewer frames decoded than expected: a damaged or truncated file."""
        return self.frames_expected is not None and self.frames < self.frames_expected

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds else float("nan")

    @property
    def network_frames_per_second(self) -> float:
        total = sum(self.network_seconds)
        return len(self.network_seconds) / total if total else float("nan")

    def network_seconds_quantile(self, q: float) -> float:
        """The ``q`` quantile of the per-frame network time (0.5: the median)."""
        return float(np.quantile(np.asarray(self.network_seconds), q))


def split_inputs(inputs: list[str | Path], *, video: bool = False) -> tuple[list[Path], list[Path]]:
    """(images, videos) of ``selseg predict``'s inputs: video files are videos; with ``video``
    every folder is a frame sequence (a video) too, and an image file is refused; a list that
    mixes images and videos is refused (they write different outputs: predict them apart)."""
    paths = [Path(i) for i in inputs]
    videos = [p for p in paths if (is_video(p) and not p.is_dir()) or (video and p.is_dir())]
    images = [p for p in paths if p not in videos]
    if video and images:
        raise ArgumentError(f"video: {images[0]} is neither a video file nor a folder of frames")
    if videos and images:
        raise ArgumentError(f"predict videos and images in separate runs: {images[0]} is not a video "
                            f"(a folder is a frame sequence with video=True / --video)")
    return images, videos


def predict_videos(checkpoint: str | Path, sources: list[str | Path], *, out: str | Path, **options) -> list[VideoRun]:
    """:func:`predict_video` for each of ``sources`` into ``out``, each under a name of its own
    (the stem; where two collide, told apart as :func:`output_names` tells images apart)."""
    sources = [Path(s) for s in sources]
    names = output_names([s.resolve() for s in sources])
    for name in names:  # every video's outputs checked before the first is made
        _check_video_outputs(Path(out), name, options.get("overwrite", False))
    return [predict_video(checkpoint, source, out=out, name=name, **options) for source, name in zip(sources, names)]


def predict_video(checkpoint: str | Path, source: str | Path, *, out: str | Path, threshold: float | None = None,
                  coverage: float | None = None, score: str = DEFAULT_SCORER, resize: tuple[int, int] | None = None,
                  fps: float | None = None, max_frames: int | None = None, threads: int | None = None,
                  name: str | None = None, label_map: str | None = None, risk: float | None = None,
                  overwrite: bool = False, progress: ProgressCallback | None = None) -> VideoRun:
    """Segments a video file, or a folder of frames taken as a sequence (file names in natural
    order: ``frame_2`` before ``frame_10``), one frame at a time through a Predictor, and writes
    ``OUT/NAME_overlay.mp4`` (H.264): each frame's segmentation blended in with the rejected
    region in magenta, beside the score as a heat map (:func:`selseg.deployment.overlay.panel`),
    at the frame's size (or ``resize``'s) and at ``fps`` frames per second (default: the video
    file's own rate; 10 for a folder). ``OUT/NAME_video.json`` records the run: per frame the
    Predictor's time and the rejected fraction, the frames per second, and the frames the
    container announced beside those decoded (a damaged file decodes fewer). NAME: ``name``, or
    the file's stem / the folder's name. ``max_frames`` stops early. The video is encoded under a
    temporary name and moved into place after its record (:func:`selseg.files.atomic_output`):
    a run that fails leaves neither. An earlier video or record of NAME is refused unless
    ``overwrite`` (the new ones then replace them when they are whole)."""
    if fps is not None:
        check_positive_real(fps, "fps")
    if max_frames is not None:
        check_positive(max_frames, "max_frames")
    source = Path(source)
    name = check_name(name or (source.stem if source.is_file() else source.resolve().name), "name")
    _check_video_outputs(Path(out), name, overwrite)
    if source.is_file() and not is_video(source):
        raise ArgumentError(f"source={str(source)!r} is not a video file ({', '.join(VIDEO_EXTENSIONS)}) or a "
                            f"folder of frames")
    t, predictor, alarm = _predictor(checkpoint, threshold=threshold, coverage=coverage, score=score, resize=resize,
                                     threads=threads, label_map=label_map, out=out, inputs=[source], risk=risk)
    frames = FrameSource.open(source, fps=fps)
    table = predictor.class_table
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    video, record = out_dir / f"{name}_overlay.mp4", out_dir / f"{name}_video.json"
    total = frames.count if max_frames is None else min(frames.count or max_frames, max_frames)
    network_seconds: list[float] = []
    rejected: list[float | None] = []
    shifts: list[dict] = []  # per frame, with a certified risk: the shift alarm's record
    start = time.perf_counter()
    if progress is not None:
        progress("predicting", 0, total or 0)
    with atomic_output(video) as partial:  # the video appears only once it is whole, with its record
        with VideoWriter(partial, frames.fps) as writer:
            first = None
            for i, frame in enumerate(itertools.islice(frames.frames(), max_frames)):
                first = first or frame.shape[:2]
                if predictor.size is None and frame.shape[:2] != first:
                    raise DatasetError(f"{frames.frame_name(i)}: {frame.shape[0]}x{frame.shape[1]}, the frames before "
                                       f"it are {first[0]}x{first[1]}: give resize (--resize H W) to predict frames "
                                       f"of several sizes into one video")
                tick = time.perf_counter()
                image = predictor.network_frame(frame)
                p = predictor(image)
                network_seconds.append(time.perf_counter() - tick)
                rejected.append(None if p.rejected is None else float(p.rejected.mean()))
                shifts.append(alarm_record(alarm, p.score))
                writer.write(panel(image, p.seg_ids, p.score, table, p.rejected, t))
                if progress is not None:
                    progress("predicting", i + 1, total or 0)
        run = VideoRun(source, video, record, writer.frames, t, time.perf_counter() - start, network_seconds,
                       rejected, total, machine=machine(threads))
        if not run.frames:
            raise DatasetError(f"{source}: no frames could be read")
        atomic_write_text(record, json.dumps({
            "checkpoint": str(checkpoint), "source": str(source), "video": str(video), "score": score,
            "threshold": t, "coverage": coverage, "risk": risk, "resize": list(resize) if resize else None,
            "fps": frames.fps,
            "frames": run.frames, "frames_announced": frames.count, "max_frames": max_frames,
            "seconds": run.seconds, "frames_per_second": run.frames_per_second,
            "network_frames_per_second": run.network_frames_per_second,
            "network_seconds_median": run.network_seconds_quantile(0.5),
            "network_seconds_p95": run.network_seconds_quantile(0.95), "machine": run.machine,
            "per_frame": [{"frame": i, "network_seconds": s, "rejected_fraction": r, **shift}
                          for i, (s, r, shift) in enumerate(zip(network_seconds, rejected, shifts))]}, indent=2))
    return run


def _check_video_outputs(out: Path, name: str, overwrite: bool) -> None:
    refuse_earlier_result([p for p in (out / f"{name}{suffix}" for suffix in VIDEO_SUFFIXES) if p.exists()],
                          overwrite=overwrite, what=f"an earlier prediction of {name}")


def _predictor(checkpoint, *, threshold, coverage, score, resize, threads, label_map=None, out=None,
               inputs=(), risk=None) -> tuple[float | None, Predictor]:
    """The arguments :func:`predict` and :func:`predict_video` share, checked (the values, then
    the paths: ``checkpoint``, the output folder ``out`` outside the ``inputs``), and their Predictor."""
    if isinstance(checkpoint, (list, tuple)):
        raise ArgumentError("checkpoint: predict takes one checkpoint or graph; export an ensemble of several as one "
                            "graph (selseg export --checkpoint A B) and predict with that")
    check_scorer(score, classwise=True)
    if score in ENSEMBLE_SCORERS:
        raise ArgumentError(f"score={score!r} is a score of an ensemble, which predict does not run")
    class_map = class_map_argument(label_map) if label_map is not None else None
    if score in NATIVE_SCORERS and class_map is None:
        raise ArgumentError(f"score={score!r} is a softmax score before a class map groups the classes: it needs "
                            "label_map")
    resize = check_resize(resize)
    if threshold is not None:
        check_fraction(threshold, "threshold")  # every scorer's values lie in [0, 1]
    if coverage is not None:
        check_fraction(coverage, "coverage", zero=False)
    if risk is not None:
        check_fraction(risk, "risk", zero=False, one=False)
    check_operating_point(threshold, coverage, risk)  # before the paths: named twice whatever the files
    if threads is not None:
        check_positive(threads, "threads")
    checkpoint = checkpoint_file(checkpoint, "checkpoint", "checkpoint or ONNX graph")  # a path or a shipped name
    calibration = read_calibration(checkpoint, threshold, coverage, score, risk)  # once: the threshold and the CDFs
    t = resolve_threshold(calibration, threshold, coverage, score, risk)
    cdf = None
    if score not in ALL_SCORERS:  # a classwise scorer: its CDFs come from the calibration
        cdfs = calibration.class_cdfs()
        if score not in cdfs:
            raise ArgumentError(f"score={score!r} ranks within the predicted classes by a validation set: "
                                f"{calibration.path} does not hold its class counts (run selseg calibrate again)")
        cdf = cdfs[score]
    if out is not None:
        check_output_folder(out)
        check_outside_inputs(out, inputs)
    try:
        predictor = Predictor(checkpoint, score=score, threshold=t, size=tuple(resize) if resize else None,
                              threads=threads, class_cdf=cdf, class_map=class_map)
    except ValueError as err:
        if class_map is None:
            raise
        raise ArgumentError(str(err)) from None
    reason = calibration.mismatch(predictor.class_table.name, predictor.size, "predicting") if calibration else None
    if reason is not None:
        raise ArgumentError(f"{calibration.path}: {reason}")
    return t, predictor, shift_alarm(calibration, score, risk)


def shift_alarm(calibration: Calibration | None, score: str, risk: float | None) -> ShiftAlarm | None:
    """With a certified ``risk``, the alarm that watches whether its guarantee still holds
    (:mod:`selseg.evaluation.shift_alarm`): the calibration frames' mean scores, when the
    calibration kept them."""
    if risk is None or calibration is None or not calibration.frame_statistics.get(score):
        return None
    return ShiftAlarm(np.asarray(calibration.frame_statistics[score]))


def alarm_record(alarm: ShiftAlarm | None, score: np.ndarray) -> dict:
    """One frame through the alarm: its statistic, p-value, Shiryaev-Roberts value, whether the
    alarm fired at it, and ``guarantee_holds`` (no alarm yet in this stream); {} without one."""
    if alarm is None:
        return {}
    step = alarm.update(float(np.mean(score)))
    return {"shift": {**step.to_dict(), "guarantee_holds": alarm.alarms == 0}}
