"""``selseg predict --bag``: segment the camera topics of a ROS bag and write the outputs as a
bag of the same kind (or another, or image files named by their stamps), every message
stamped as its input (:mod:`selseg.deployment.bags`)."""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from selseg.api.arguments import ArgumentError
from selseg.api.prediction import _predictor, alarm_record, write_frame_outputs
from selseg.conventions import DEFAULT_SCORER
from selseg.deployment.bags import BAG_FORMATS, BagWriter, bag_format, check_topics, output_topic, read_frames
from selseg.deployment.overlay import overlay
from selseg.files import atomic_write_text
from selseg.progress import ProgressCallback
from selseg.provenance import machine

OUT_FORMATS = (*BAG_FORMATS, "folder")


@dataclass
class BagRun:
    """What :func:`predict_bag` wrote: the output, its format, frames per topic, the time."""

    bag: Path
    out: Path
    out_format: str
    threshold: float | None
    frames: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    network_seconds: list[float] = field(default_factory=list)
    machine: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)  # e.g. a bag cut off mid-write, read to its last whole message

    @property
    def total_frames(self) -> int:
        return sum(self.frames.values())

    @property
    def frames_per_second(self) -> float:
        return self.total_frames / self.seconds if self.seconds else float("nan")


def record_path(out: Path) -> Path:
    """The run's record beside the output: ``OUT.selseg.json`` (in the folder for ``folder``)."""
    return out / "predict.json" if out.is_dir() and not (out / "metadata.yaml").exists() else Path(f"{out}.selseg.json")


def _check_out(bag: Path, out: Path, out_format: str, overwrite: bool) -> None:
    if out_format not in OUT_FORMATS:
        raise ArgumentError(f"out_format={out_format!r} must be one of {list(OUT_FORMATS)}")
    if out_format == "rosbag1" and out.suffix != ".bag":
        raise ArgumentError(f"out={out}: a ROS 1 bag is a file named NAME.bag")
    if out_format != "rosbag1" and out.suffix == ".bag":
        raise ArgumentError(f"out={out}: a {out_format} output is a folder, not NAME.bag")
    if out.resolve() == bag.resolve() or bag.resolve() in out.resolve().parents:
        raise ArgumentError(f"out={out} would write into the input bag {bag}: nothing of the input is modified")
    if out.exists() and not overwrite:
        raise ArgumentError(f"out={out} exists; give overwrite (--overwrite) to replace it")


def predict_bag(checkpoint, bag: str | Path, topics: list[str], *, out: str | Path, out_format: str | None = None,
                copy_input: bool = False, overwrite: bool = False, threshold: float | None = None,
                coverage: float | None = None, risk: float | None = None, score: str = DEFAULT_SCORER,
                resize: tuple[int, int] | None = None, threads: int | None = None, label_map: str | None = None,
                progress: ProgressCallback | None = None) -> BagRun:
    """Segments every frame of ``topics`` in ``bag`` (a ROS 1 ``.bag``, or a ROS 2 bag folder)
    and writes, per topic T, ``T/selseg/labels``, ``T/selseg/score``, ``T/selseg/rejected``
    (with a threshold, calibrated coverage or certified risk) and ``T/selseg/overlay/compressed``
    into a new bag ``out`` of ``out_format`` (default: the input's), each message with its
    input's header and receive time; ``copy_input`` also copies the input topics, so the output
    replays alone. ``out_format="folder"``: image files ``T_SEC_NANOSEC_{seg_ids,score,...}``
    instead. The output is written under a temporary name and moved into place when whole; an
    existing ``out`` is refused without ``overwrite`` (and then replaced whole)."""
    bag, out = Path(bag), Path(out)
    if not topics:
        raise ArgumentError("topics: give at least one image topic of the bag (--topic)")
    fmt = bag_format(bag)
    out_format = out_format or fmt
    _check_out(bag, out, out_format, overwrite)
    announced = check_topics(bag, list(topics))
    t, predictor, alarm = _predictor(checkpoint, threshold=threshold, coverage=coverage, score=score, resize=resize,
                                     threads=threads, label_map=label_map, risk=risk)
    table = predictor.class_table
    partial = out.with_name(out.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial) if partial.is_dir() else partial.unlink()
    run = BagRun(bag, out, out_format, t, {topic: 0 for topic in topics}, machine=machine(threads))
    total = sum(n for _, n in announced.values())
    start = time.perf_counter()
    shifts = []
    writer = BagWriter(partial, out_format) if out_format != "folder" else None
    if writer is None:
        partial.mkdir(parents=True)
    try:
        if writer is not None:
            writer.__enter__()
        for i, frame in enumerate(read_frames(bag, list(topics), run.warnings)):
            tick = time.perf_counter()
            image = predictor.network_frame(frame.rgb)
            p = predictor(image)
            run.network_seconds.append(time.perf_counter() - tick)
            shifts.append({"topic": frame.topic, "stamp": list(frame.stamp), **alarm_record(alarm, p.score)})
            if writer is not None:
                drawn = overlay(image, p.seg_ids, table, p.rejected)
                where = (frame.timestamp, frame.stamp, frame.frame_id)
                if copy_input:
                    writer.copy_frame(frame)
                writer.write_image(output_topic(frame.topic, "labels"), *where, p.seg_ids, "mono8")
                writer.write_image(output_topic(frame.topic, "score"), *where, p.score.astype(np.float32), "32FC1")
                if p.rejected is not None:
                    writer.write_image(output_topic(frame.topic, "rejected"), *where,
                                       p.rejected.astype(np.uint8) * 255, "mono8")
                writer.write_compressed(output_topic(frame.topic, "overlay"), *where, drawn)
            else:
                stem = f"{frame.topic.strip('/').replace('/', '_')}_{frame.stamp[0]}_{frame.stamp[1]:09d}"
                write_frame_outputs(partial, stem, image, p, table, t)
            run.frames[frame.topic] += 1
            if progress is not None:
                progress("predicting", i + 1, total)
        if writer is not None:
            writer.__exit__(None, None, None)
            writer = None
    except BaseException:
        if writer is not None:
            try:
                writer.__exit__(None, None, None)
            except Exception:
                pass
        shutil.rmtree(partial, ignore_errors=True) if partial.is_dir() else partial.unlink(missing_ok=True)
        raise
    run.seconds = time.perf_counter() - start
    if out.exists():  # --overwrite: the old output replaced whole, never mixed with the new
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    partial.rename(out)
    atomic_write_text(record_path(out), json.dumps({
        "checkpoint": str(checkpoint), "bag": str(bag), "format": fmt, "out": str(out), "out_format": out_format,
        "topics": list(topics), "frames": run.frames, "score": score, "threshold": t, "coverage": coverage,
        "risk": risk, "copy_input": copy_input, "seconds": run.seconds, "frames_per_second": run.frames_per_second,
        "network_seconds_median": float(np.median(run.network_seconds)) if run.network_seconds else None,
        "machine": run.machine, "warnings": run.warnings, "per_frame": shifts}, indent=2))
    return run
