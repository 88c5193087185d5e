"""Throughput and memory of the streaming evaluation, against the number of images.

    .venv/bin/python benchmarks/evaluation.py [--height 360 --width 480] [--counts 10 1000] [--bootstrap R]

Feeds synthetic model outputs (random logits for 11 classes, labels, an OoD region) to the
Evaluator with every scorer, each count in a fresh process; reports labelled pixels per
second of the metric updates (the network is not run) and the peak RSS growth. With
``--bootstrap R`` the per-image summaries are kept too and the R-resample bootstrap is timed.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

from _memory import rss_mib


def measure(count: int, h: int, w: int, resamples: int = 0) -> dict:
    import torch

    from selseg.evaluation.evaluate import Evaluator

    torch.manual_seed(0)
    logits = torch.randn(1, 11, h, w) * 3
    ood_logits = torch.randn(1, 1, h, w)
    seg = torch.randint(0, 11, (1, h, w)).to(torch.uint8)
    ood = torch.zeros(1, h, w, dtype=torch.uint8)
    ood[:, : h // 4, : w // 4] = 1
    ev = Evaluator(tuple(f"c{i}" for i in range(11)), per_image=resamples > 0)
    before = rss_mib()
    t = time.perf_counter()
    for i in range(count):
        ev.update({"seg_logits": logits.roll(i, dims=-1), "ood_logits": ood_logits}, {"seg": seg, "ood_target": ood})
    ev.segmentation(), ev.ood()
    dt = time.perf_counter() - t
    boot = time.perf_counter()
    if resamples:
        ev.per_image.bootstrap(resamples)
    boot = time.perf_counter() - boot
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"count": count, "s": dt, "mpix_per_s": count * h * w / dt / 1e6, "rss_growth_mib": peak - before,
            "bootstrap_s": boot}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--height", type=int, default=360)
    p.add_argument("--width", type=int, default=480)
    p.add_argument("--counts", type=int, nargs="+", default=[10, 1000])
    p.add_argument("--bootstrap", type=int, default=0, metavar="R", help="also keep per-image summaries and time R resamples")
    p.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one:
        print(json.dumps(measure(args.one, args.height, args.width, args.bootstrap)))
        return
    from selseg.evaluation.scores import SCORERS

    print(f"{args.height}x{args.width} images, {len(SCORERS)} scorers, 11 classes, bootstrap {args.bootstrap}")
    print("| images | seconds | megapixels/s | peak RSS growth (MiB) | bootstrap seconds |")
    print("|---|---|---|---|---|")
    for n in args.counts:
        out = subprocess.run([sys.executable, __file__, "--one", str(n), "--height", str(args.height), "--width",
                              str(args.width), "--bootstrap", str(args.bootstrap)], capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"| {n} | {r['s']:.1f} | {r['mpix_per_s']:.2f} | {r['rss_growth_mib']:.0f} | {r['bootstrap_s']:.1f} |", flush=True)


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "evaluation.py")
