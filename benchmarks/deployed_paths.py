"""Latency of the deployed paths, frame by frame through ``selseg.Predictor`` (uint8 frame in:
seg ids, OoD probability, rejection score and mask out, at the frame's size, which is the
network's: no resizing, the post-processing included):
any checkpoint (PyTorch) or exported graph (onnxruntime, graph optimisations on), at each size
and thread count, batch 1. Median and p95 over --repeats after two warm-up frames; frames/s
from the median. Run it on an idle machine.

    .venv/bin/python benchmarks/deployed_paths.py --paths pytorch=CKPT "onnx fp32=M.onnx" "onnx int8=M.int8.onnx" \\
        --sizes 360x480 512x1024 --threads 1 2 --repeats 30 [--ood-share CKPT] [--out figures.json]
    .venv/bin/python benchmarks/deployed_paths.py --upsample-cost M.int8.onnx --camera 720x1280 --network-size 180x240 \
        --threads 2 --repeats 10

``--ood-share CKPT`` measures what the OoD decoder costs in the deployed graph: CKPT exported
twice (fp32, opset 17), the whole graph (seg + OoD logits) and one with the segmentation logits
only (the OoD decoder is not in it: the exporter drops what no output needs), timed alternately
on onnxruntime at every size and thread count (raw graphs, no pre- or post-processing); the
share is the OoD decoder's overhead over the segmentation, (whole - seg only) / seg only, of
the minimum and of the median.

``--upsample-cost GRAPH`` times what a perception node pays when its camera's frames are
larger than the network's input: a ``--camera`` frame through ``Predictor(size=--network-size)``
with ``upsample="logits"`` and ``"outputs"``, beside a frame already at the network's size.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def measure(predictor, frame, repeats: int) -> tuple[float, float]:
    for _ in range(2):
        predictor(frame)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        predictor(frame)
        times.append(time.perf_counter() - start)
    return statistics.median(times), sorted(times)[max(0, math.ceil(0.95 * len(times)) - 1)]


class SegOnly(torch.nn.Module):
    def __init__(self, model: torch.nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.model(images, return_embeddings=False)["seg_logits"]


def ood_share(checkpoint: str, sizes: list[tuple[int, int]], threads: list[int], repeats: int) -> list[dict]:
    import onnx
    import onnxruntime

    from selseg.api.export import export_onnx
    from selseg.model.checkpoint import load_checkpoint

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        whole = export_onnx(checkpoint, out=Path(tmp) / "whole.onnx", height=sizes[0][0], width=sizes[0][1]).path
        model, _ = load_checkpoint(checkpoint)
        seg_only = Path(tmp) / "seg_only.onnx"
        torch.onnx.export(SegOnly(model).eval(), (torch.rand(1, 3, *sizes[0]),), str(seg_only), input_names=["images"],
                          output_names=["seg_logits"], opset_version=17, dynamo=False,
                          dynamic_axes={"images": {2: "height", 3: "width"}, "seg_logits": {2: "height", 3: "width"}})
        nodes = {name: len(onnx.load(str(p)).graph.node) for name, p in (("whole", whole), ("seg_only", seg_only))}
        for (h, w) in sizes:
            images = np.random.default_rng(0).random((1, 3, h, w), dtype=np.float32)
            for n in threads:
                options = onnxruntime.SessionOptions()
                options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_ALL
                options.intra_op_num_threads = n
                sessions = [onnxruntime.InferenceSession(str(p), options, providers=["CPUExecutionProvider"])
                            for p in (whole, seg_only)]
                for s in sessions:
                    s.run(None, {"images": images})
                times: list[list[float]] = [[], []]
                for _ in range(repeats):
                    for i, s in enumerate(sessions):
                        start = time.perf_counter()
                        s.run(None, {"images": images})
                        times[i].append(time.perf_counter() - start)
                row = {"size": f"{h}x{w}", "threads": n, "nodes": nodes}
                for stat, f in (("min", min), ("median", statistics.median)):
                    a, b = f(times[0]), f(times[1])
                    row[f"whole_{stat}_s"], row[f"seg_only_{stat}_s"], row[f"share_{stat}"] = a, b, (a - b) / b
                rows.append(row)
                print(f"| {h}x{w} | {n} | {1000 * row['seg_only_min_s']:.1f} / {1000 * row['seg_only_median_s']:.1f} | "
                      f"{1000 * row['whole_min_s']:.1f} / {1000 * row['whole_median_s']:.1f} | "
                      f"{100 * row['share_min']:+.1f}% / {100 * row['share_median']:+.1f}% |", flush=True)
    return rows


def upsample_cost(graph: str, camera: tuple[int, int], size: tuple[int, int], threads: int, repeats: int) -> list[dict]:
    """A camera-sized frame through ``Predictor(size=size)`` with each ``upsample`` mode, beside
    a frame already at the network's size (no resize at all); alternated, min and median."""
    from selseg.deployment.predictor import Predictor

    rng = np.random.default_rng(0)
    frames = {"camera": rng.integers(0, 255, (*camera, 3), dtype=np.uint8),
              "network": rng.integers(0, 255, (*size, 3), dtype=np.uint8)}
    cases = {"upsample=logits": (Predictor(graph, size=size, threads=threads), "camera"),
             "upsample=outputs": (Predictor(graph, size=size, threads=threads, upsample="outputs"), "camera"),
             "frame at the network's size": (Predictor(graph, threads=threads), "network")}
    times: dict[str, list[float]] = {name: [] for name in cases}
    for r in range(repeats + 2):
        for name, (predictor, frame) in cases.items():
            start = time.perf_counter()
            predictor(frames[frame])
            if r >= 2:
                times[name].append(time.perf_counter() - start)
    rows = []
    for name, t in times.items():
        rows.append({"case": name, "camera": f"{camera[0]}x{camera[1]}", "size": f"{size[0]}x{size[1]}",
                     "threads": threads, "min_s": min(t), "median_s": statistics.median(t)})
        print(f"| {name} | {1000 * min(t):.0f} / {1000 * statistics.median(t):.0f} |", flush=True)
    return rows


def main() -> None:
    from selseg.deployment.predictor import Predictor

    p = argparse.ArgumentParser()
    p.add_argument("--paths", nargs="*", default=[], metavar="NAME=FILE", help="a .ckpt or an .onnx, named")
    p.add_argument("--sizes", nargs="+", default=["360x480", "512x1024"])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--score", default="ood_decoder")
    p.add_argument("--ood-share", metavar="CKPT")
    p.add_argument("--upsample-cost", metavar="GRAPH", help="time a --camera frame through GRAPH at --network-size")
    p.add_argument("--camera", default="720x1280")
    p.add_argument("--network-size", default="180x240")
    p.add_argument("--out", help="also write the figures as JSON")
    args = p.parse_args()
    if any("=" not in item for item in args.paths):
        p.error("--paths takes NAME=FILE items")
    paths = [item.split("=", 1) for item in args.paths]
    sizes = [tuple(int(v) for v in size.split("x")) for size in args.sizes]
    rng = np.random.default_rng(0)
    from selseg.provenance import describe_machine, machine

    figures: dict = {"machine": machine(), "paths": [], "ood_share": [], "upsample_cost": []}
    # absolute times hold on this CPU only; the ratios between paths carry across machines
    print(f"machine: {describe_machine(figures['machine'])}")
    if paths:
        print("| path | size | threads | median (ms) | p95 (ms) | frames/s |")
        print("|---|---|---|---|---|---|")
    for h, w in sizes:
        frame = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
        for threads in args.threads:
            for name, path in paths:
                median, p95 = measure(Predictor(path, score=args.score, threshold=0.5, threads=threads), frame,
                                      args.repeats)
                figures["paths"].append({"path": name, "file": path, "size": f"{h}x{w}", "threads": threads,
                                         "median_s": median, "p95_s": p95})
                print(f"| {name} | {h}x{w} | {threads} | {1000 * median:.1f} | {1000 * p95:.1f} | {1 / median:.2f} |",
                      flush=True)
    if args.ood_share:
        print("\n| size | threads | seg only min / median (ms) | seg + OoD min / median (ms) | OoD decoder share |")
        print("|---|---|---|---|---|")
        figures["ood_share"] = ood_share(args.ood_share, sizes, args.threads, args.repeats)
    if args.upsample_cost:
        print(f"\n| {args.camera} frame, network at {args.network_size}, {args.threads[-1]} threads | min / median ms |")
        print("|---|---|")
        figures["upsample_cost"] = upsample_cost(args.upsample_cost, tuple(int(v) for v in args.camera.split("x")),
                                                 tuple(int(v) for v in args.network_size.split("x")), args.threads[-1],
                                                 args.repeats)
    if args.out:
        Path(args.out).write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "deployed_paths.py")
