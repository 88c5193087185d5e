"""The cost of cross-rank OoDCon against the per-rank loss, on 2 gloo ranks (CPU processes).

Per rank N vectors (dimension 64, a quarter OoD), forward + backward of: the local streamed
loss over the rank's own N vectors; the cross-rank loss (labels and vectors gathered, each
rank's N anchors against all 2N vectors); and the gathers alone. Median of --repeats after one
warm-up, rank 0's clock, one thread per rank.

    .venv/bin/python benchmarks/oodcon_gather.py --vectors 4096 16384
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time

import torch
import torch.distributed as dist
import torch.multiprocessing as mp


def _rank(rank: int, world: int, init: str, sizes: list[int], repeats: int, out: str) -> None:
    from selseg.losses.oodcon_gathered import cross_rank_oodcon, gather_labels, gather_rows
    from selseg.losses.oodcon_streamed import streamed_oodcon_loss

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
    results = {}
    for n in sizes:
        g = torch.Generator().manual_seed(rank)
        z = torch.randn(n, 64, generator=g)
        labels = (torch.rand(n, generator=g) < 0.25).to(torch.uint8)

        def local():
            x = z.clone().requires_grad_(True)
            streamed_oodcon_loss(x, labels == 1, 0.1, 0.2).backward()

        def gathered():
            x = z.clone().requires_grad_(True)
            cross_rank_oodcon(x, labels, streamed_oodcon_loss, 0.1, 0.2, None, seed=0).backward()

        def gathers_only():
            x = z.clone().requires_grad_(True)
            gather_labels(labels)
            rows, _ = gather_rows(x)
            rows.sum().backward()

        timings = {}
        for name, fn in (("local", local), ("gathered", gathered), ("gathers_only", gathers_only)):
            fn()
            seconds = []
            for _ in range(repeats):
                dist.barrier()
                start = time.perf_counter()
                fn()
                dist.barrier()
                seconds.append(time.perf_counter() - start)
            timings[name] = statistics.median(seconds)
        results[n] = timings
    if rank == 0:
        with open(out, "w") as f:
            json.dump(results, f)
    dist.destroy_process_group()


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--vectors", type=int, nargs="+", default=[4096, 16384], help="per rank")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = f"{tmp}/result.json"
        mp.spawn(_rank, args=(2, f"file://{tmp}/rendezvous", args.vectors, args.repeats, out), nprocs=2, join=True)
        results = json.load(open(out))
    print("| vectors per rank | local loss (s) | cross-rank loss (s) | ratio | gathers alone (s) |")
    print("|---|---|---|---|---|")
    for n, t in results.items():
        print(f"| {n} | {t['local']:.3f} | {t['gathered']:.3f} | {t['gathered'] / t['local']:.2f} | {t['gathers_only']:.4f} |")


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "oodcon_gather.py")
