"""Latency of the deployed paths, frame by frame through ``selseg.Predictor`` (uint8 frame in:
seg ids, OoD probability, rejection score and mask out; pre- and post-processing included):
the PyTorch checkpoint, the fp32 ONNX graph and the int8 graph (onnxruntime, graph
optimisations on), at each size and thread count, batch 1. Median and p95 over --repeats after
two warm-up frames; frames/s from the median. Run it on an idle machine.

    .venv/bin/python benchmarks/deployed_paths.py --checkpoint CKPT --onnx M.onnx --int8 M.int8.onnx \\
        --sizes 360x480 512x1024 --threads 1 2 --repeats 30
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np


def measure(predictor, frame, repeats: int) -> tuple[float, float]:
    for _ in range(2):
        predictor(frame)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        predictor(frame)
        times.append(time.perf_counter() - start)
    return statistics.median(times), sorted(times)[max(0, math.ceil(0.95 * len(times)) - 1)]


def main() -> None:
    from selseg.deployment.predictor import Predictor

    p = argparse.ArgumentParser()
    p.add_argument("--checkpoint")
    p.add_argument("--onnx")
    p.add_argument("--int8")
    p.add_argument("--sizes", nargs="+", default=["360x480", "512x1024"])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--score", default="ood_decoder")
    args = p.parse_args()
    paths = [(name, path) for name, path in (("pytorch", args.checkpoint), ("onnx fp32", args.onnx),
                                             ("onnx int8", args.int8)) if path]
    rng = np.random.default_rng(0)
    print("| path | size | threads | median (ms) | p95 (ms) | frames/s |")
    print("|---|---|---|---|---|---|")
    for size in args.sizes:
        h, w = (int(v) for v in size.split("x"))
        frame = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
        for threads in args.threads:
            for name, path in paths:
                median, p95 = measure(Predictor(path, score=args.score, threshold=0.5, threads=threads), frame,
                                      args.repeats)
                print(f"| {name} | {size} | {threads} | {1000 * median:.1f} | {1000 * p95:.1f} | {1 / median:.2f} |",
                      flush=True)


if __name__ == "__main__":
    main()
