"""How a stage-1 training step (CE + OoDCon) grows with resolution and batch size.

    .venv/bin/python benchmarks/scaling.py --out docs/figures/scaling.png

Square crops of side S in --sizes, batches in --batches; each point runs in a fresh process
(train_step.py's measurement: median of the timed steps after 2 warm-ups, peak RSS). Prints
a table and draws time per step and peak memory against the number of pixels per batch.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).parent


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--sizes", type=int, nargs="+", default=[96, 128, 192, 256])
    p.add_argument("--batches", type=int, nargs="+", default=[2, 4, 8])
    p.add_argument("--steps", type=int, default=3)
    p.add_argument("--out", default="scaling.png")
    args = p.parse_args()
    rows = []
    print("| crop | batch | s/step | images/s | peak RSS (MiB) |")
    print("|---|---|---|---|---|")
    for size in args.sizes:
        for batch in args.batches:
            out = subprocess.run([sys.executable, str(HERE / "train_step.py"), "--stage", "stage 1 (ce + oodcon)",
                                  "--batch", str(batch), "--size", str(size), "--steps", str(args.steps)],
                                 capture_output=True, text=True, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            rows.append({"size": size, "batch": batch, **r})
            print(f"| {size}x{size} | {batch} | {r['s_per_step']:.3f} | {r['images_per_s']:.1f} | {r['peak_rss_mib']:.0f} |",
                  flush=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(9, 3.6))
    for batch in args.batches:
        pts = [r for r in rows if r["batch"] == batch]
        mpx = [r["size"] ** 2 * batch / 1e6 for r in pts]
        ax_t.plot(mpx, [r["s_per_step"] for r in pts], "o-", label=f"batch {batch}")
        ax_m.plot(mpx, [r["peak_rss_mib"] / 1024 for r in pts], "o-", label=f"batch {batch}")
    for ax, label in ((ax_t, "seconds per step"), (ax_m, "peak RSS (GiB)")):
        ax.set_xlabel("megapixels per batch (crop side: " + ", ".join(map(str, args.sizes)) + ")")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("stage-1 training step (CE + OoDCon, streamed), 2 CPU cores", fontsize=10)
    fig.tight_layout()
    fig.savefig(args.out, dpi=130)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "scaling.py")
