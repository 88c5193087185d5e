"""What each network architecture costs on the deployed path, before any is trained: an
untrained network per architecture (weights do not change the time of a graph), exported the
documented way (`selseg export`, fp32 and int8 calibrated on --calibration-images), each frame
through ``selseg.Predictor`` (uint8 frame in: ids, OoD probability, rejection score and mask
out, at the frame's size), one path after the other (interleaved frame by frame, the idle
sessions' spinning thread pools slowed the running one by up to 2x). Median and p95 over
--repeats after two warm-up frames; the CPU recorded.

    .venv/bin/python benchmarks/decoder_latency.py --backbone tf_efficientnet_lite0 \\
        --arch "OS8=output_stride=8" "OS16=output_stride=16" \\
        "OS16+skip=output_stride=16,seg_decoder=deeplabv3plus" \\
        "OS16+skip, ASPP 128=output_stride=16,seg_decoder=deeplabv3plus,decoder_channels=128" \\
        --calibration-images ../shared/data/camvid/train --size 360x480 --threads 2 --repeats 20 --out FIGURES.json

``--arch NAME=KEY=VALUE,...`` sets fields of ``model.*`` (the config's ModelConfig) for that
architecture; ``--int8-only`` skips the fp32 graphs' timing (they are still written: int8 is
made from them). Run it on an idle machine.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch


def parse_arch(item: str) -> tuple[str, dict]:
    name, _, fields = item.partition("=")
    overrides = {}
    for field in filter(None, fields.split(",")):
        key, _, value = field.partition("=")
        value = value.strip()
        overrides[key.strip()] = (int(value) if value.lstrip("-").isdigit() else
                                  {"true": True, "false": False}.get(value.lower(), value))
    return name, overrides


def main() -> None:
    from deployed_paths import measure  # this folder's: the same timing of a predictor
    from selseg.api.export import export_onnx
    from selseg.config import ModelConfig
    from selseg.data.class_table import get_class_table
    from selseg.deployment.predictor import Predictor
    from selseg.model.checkpoint import save_untrained_checkpoint
    from selseg.provenance import describe_machine, machine

    p = argparse.ArgumentParser()
    p.add_argument("--arch", nargs="+", required=True, metavar="NAME=KEY=VALUE,...")
    p.add_argument("--backbone", default="tf_efficientnet_lite0")
    p.add_argument("--calibration-images", required=True)
    p.add_argument("--calibration-count", type=int, default=20)
    p.add_argument("--size", default="360x480")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--int8-only", action="store_true")
    p.add_argument("--out")
    args = p.parse_args()
    h, w = (int(v) for v in args.size.split("x"))
    table = get_class_table("camvid")
    torch.manual_seed(0)
    figures: dict = {"machine": machine(args.threads), "size": args.size, "rows": []}
    print(f"machine: {describe_machine(figures['machine'])}", flush=True)
    predictors: dict[str, Predictor] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for item in args.arch:
            name, overrides = parse_arch(item)
            model = {**asdict(ModelConfig()), "backbone": args.backbone, **overrides}
            ckpt = save_untrained_checkpoint(Path(tmp) / f"{len(predictors)}.ckpt", model, table)
            result = export_onnx(ckpt, out=Path(tmp) / f"{len(predictors)}.onnx", height=h, width=w, int8=True,
                                 calibration_images=args.calibration_images, calibration_count=args.calibration_count)
            params = sum(v.numel() for k, v in torch.load(ckpt, weights_only=True)["state_dict"].items()
                         if "projection_head" not in k and v.dtype.is_floating_point and "running" not in k)
            figures["rows"].append({"name": name, "model": overrides, "parameters_deployed": params})
            if not args.int8_only:
                predictors[f"{name}, fp32"] = Predictor(result.path, threads=args.threads)
            predictors[f"{name}, int8"] = Predictor(result.int8_path, threads=args.threads)
        frame = np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8)
        # one path after the other: interleaved, the sessions' spinning thread pools slow each other down
        stats = {name: measure(predictor, frame, args.repeats) for name, predictor in predictors.items()}
    print(f"| path | {args.size}, {args.threads} threads: median / p95 ms (frames/s) |\n|---|---|")
    figures["paths"] = []
    for name, (median, p95) in stats.items():
        figures["paths"].append({"path": name, "median_s": median, "p95_s": p95, "threads": args.threads})
        print(f"| {name} | {1000 * median:.0f} / {1000 * p95:.0f} ({1 / median:.1f}) |", flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "decoder_latency.py")
