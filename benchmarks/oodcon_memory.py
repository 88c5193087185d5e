"""Time and peak memory of OoDCon forward + backward, dense vs streamed, against N.

    .venv/bin/python benchmarks/oodcon_memory.py [--sizes 1024 2048 ...] [--dense-max 16384]

D = 64, half of the vectors OoD, R = 0.2, float32. Each measurement runs in a fresh process:
"memory" is the peak RSS growth over the RSS just before the loss (inputs already allocated),
"time" the median of the repeats after one warm-up (one run for N >= 32768). GFLOP/s counts
the three N_a x N x D matrix products of forward + backward (the matmul bound).
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time

from _memory import rss_mib


def measure(impl: str, n: int, repeats: int) -> dict:
    import torch

    from selseg.losses.oodcon import oodcon_loss
    from selseg.losses.oodcon_streamed import matmul_flops, streamed_oodcon_loss

    fn = oodcon_loss if impl == "dense" else streamed_oodcon_loss
    g = torch.Generator().manual_seed(0)
    z = torch.randn(n, 64, generator=g, requires_grad=True)
    is_ood = torch.arange(n) % 2 == 1
    before = rss_mib()
    times = []
    for i in range(repeats + (1 if n < 32768 else 0)):
        t = time.perf_counter()
        fn(z, is_ood, 0.1, 0.2).backward()
        times.append(time.perf_counter() - t)
        z.grad = None
    times = times[1:] if n < 32768 else times
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t = statistics.median(times)
    return {"impl": impl, "n": n, "s": t, "mib": peak - before, "gflops": matmul_flops(n, n // 2, 64) / t / 1e9}


def primitives() -> None:
    """Throughput of the streamed loss's building blocks at its block shapes."""
    import torch

    def rate(fn, work, n=20):
        fn()
        t = time.perf_counter()
        for _ in range(n):
            fn()
        return work * n / (time.perf_counter() - t) / 1e9

    a, b, p = torch.randn(1024, 64), torch.randn(8192, 64), torch.randn(1024, 8192)
    print(f"sgemm 1024x64 @ 64x8192: {rate(lambda: a @ b.T, 2 * 1024 * 8192 * 64):.1f} GFLOP/s")
    print(f"sgemm 1024x8192 @ 8192x64: {rate(lambda: p @ b, 2 * 1024 * 8192 * 64):.1f} GFLOP/s")
    print(f"exp over 1024x8192: {rate(lambda: torch.exp(p), 1024 * 8192):.2f} G elements/s")


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--sizes", type=int, nargs="+", default=[1024, 2048, 4096, 8192, 16384, 32768, 65536])
    p.add_argument("--dense-max", type=int, default=16384)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--one", nargs=2, help=argparse.SUPPRESS)
    p.add_argument("--primitives", action="store_true", help="only the matmul / exp throughput at block shapes")
    args = p.parse_args()
    if args.primitives:
        primitives()
        return
    if args.one:
        print(json.dumps(measure(args.one[0], int(args.one[1]), args.repeats)))
        return
    print("| N | dense: s | dense: MiB | streamed: s | streamed: MiB | streamed / dense time | streamed GFLOP/s |")
    print("|---|---|---|---|---|---|---|")
    for n in args.sizes:
        rows = {}
        for impl in ("dense", "streamed"):
            if impl == "dense" and n > args.dense_max:
                continue
            out = subprocess.run([sys.executable, __file__, "--one", impl, str(n), "--repeats", str(args.repeats)],
                                 capture_output=True, text=True, check=True)
            rows[impl] = json.loads(out.stdout.strip().splitlines()[-1])
        d, s = rows.get("dense"), rows["streamed"]
        dense = f"{d['s']:.3f} | {d['mib']:.0f}" if d else "- | -"
        ratio = f"{s['s'] / d['s']:.2f}x" if d else "-"
        print(f"| {n} | {dense} | {s['s']:.3f} | {s['mib']:.0f} | {ratio} | {s['gflops']:.1f} |", flush=True)


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "oodcon_memory.py")
