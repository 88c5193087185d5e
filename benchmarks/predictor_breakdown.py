"""Where a deployed frame's time goes: the whole ``selseg.Predictor`` call against its graph's
``session.run`` alone and the post-processing steps alone (the ids by torch's and by numpy's
argmax over the class axis, the OoD sigmoid), medians over --repeats after two warm-up calls;
and a cProfile of the predictor's calls (the calls inside it, where threads contend).

    .venv/bin/python benchmarks/predictor_breakdown.py --graph M.int8.onnx --size 360x480 --threads 2 --repeats 30
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import time

import numpy as np
import torch


def median_ms(f, repeats: int) -> float:
    f(), f()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times)


def main() -> None:
    from selseg.deployment.predictor import Predictor
    from selseg.provenance import describe_machine, machine

    p = argparse.ArgumentParser()
    p.add_argument("--graph", required=True)
    p.add_argument("--size", default="360x480")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=30)
    args = p.parse_args()
    h, w = (int(v) for v in args.size.split("x"))
    predictor = Predictor(args.graph, threads=args.threads)
    frame = np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8)
    images = (frame.astype(np.float32) / 255.0).transpose(2, 0, 1)[None].copy()
    out = predictor.logits(images)
    seg = out["seg_logits"]
    print(f"machine: {describe_machine(machine(args.threads))}; torch threads {torch.get_num_threads()}")
    rows = {
        "Predictor(frame), whole": lambda: predictor(frame),
        "session.run alone": lambda: predictor.logits(images),
        "ids: torch argmax(1) alone": lambda: seg.argmax(1)[0].numpy().astype(np.uint8),
        "ids: numpy argmax(0) alone": lambda: seg[0].numpy().argmax(0).astype(np.uint8),
        "OoD sigmoid alone": lambda: torch.sigmoid(out["ood_logits"][:, 0].float())[0].numpy(),
    }
    print(f"| step | {args.size}, {args.threads} threads: median ms |\n|---|---|")
    for name, f in rows.items():
        print(f"| {name} | {median_ms(f, args.repeats):.1f} |", flush=True)
    profile = cProfile.Profile()
    profile.enable()
    for _ in range(args.repeats):
        predictor(frame)
    profile.disable()
    print(f"\ncProfile of {args.repeats} Predictor calls (tottime, s):")
    pstats.Stats(profile).sort_stats("tottime").print_stats(6)


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "predictor_breakdown.py")
