"""Time and peak memory of one training step of the full network, per stage.

    .venv/bin/python benchmarks/train_step.py [--batch 8] [--size 128] [--steps 10]

Each stage runs in its own process, so its peak resident memory (ru_maxrss) is its own. Reports
seconds per step (median of the timed steps, after 2 warm-up steps), images per second, the
peak RSS of the process and its growth over the RSS before the first step. Synthetic inputs:
random images, random labels, a pasted-OoD quarter of each image.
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

STAGES = {
    "seg-only (ce)": (["encoder", "seg_decoder"], {"ce": 1.0}),
    "stage 1 (ce + oodcon)": (["encoder", "seg_decoder", "projection_head"], {"ce": 1.0, "oodcon": 1.0}),
    "stage 2 (bce, OoD decoder only)": (["ood_decoder"], {"bce": 1.0}),
}


def measure(stage: str, batch: int, size: int, steps: int, max_vectors: int) -> dict:
    import torch

    from selseg import build_model
    from selseg.losses import Criterion
    from selseg.training.freezing import apply_trainable, set_stage_modes

    torch.manual_seed(0)
    trainable, losses = STAGES[stage]
    model = build_model(11)
    apply_trainable(model, trainable)
    model.train()
    set_stage_modes(model, trainable)
    criterion = Criterion(losses, torch.ones(11), max_vectors=max_vectors)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    x = torch.randn(batch, 3, size, size)
    seg = torch.randint(0, 11, (batch, size, size))
    ood = torch.zeros(batch, size, size, dtype=torch.uint8)
    ood[:, : size // 2, : size // 2] = 1
    seg[ood == 1] = 255
    before = rss_mib()
    times = []
    for i in range(steps + 2):
        t = time.perf_counter()
        out = model(x, return_embeddings=criterion.needs_embeddings)
        loss = criterion(out, seg, ood)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i >= 2:
            times.append(time.perf_counter() - t)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    step = statistics.median(times)
    return {"stage": stage, "s_per_step": step, "images_per_s": batch / step, "peak_rss_mib": peak,
            "rss_growth_mib": peak - before, "threads": torch.get_num_threads()}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--max-vectors", type=int, default=4096)
    p.add_argument("--stage", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.stage:
        print(json.dumps(measure(args.stage, args.batch, args.size, args.steps, args.max_vectors)))
        return
    print(f"batch {args.batch} x {args.size}x{args.size}, {args.steps} timed steps, max_vectors {args.max_vectors}")
    print("| step | s/step | images/s | peak RSS (MiB) | RSS growth during steps (MiB) |")
    print("|---|---|---|---|---|")
    for stage in STAGES:
        out = subprocess.run([sys.executable, __file__, "--stage", stage, "--batch", str(args.batch), "--size",
                              str(args.size), "--steps", str(args.steps), "--max-vectors", str(args.max_vectors)],
                             capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"| {r['stage']} | {r['s_per_step']:.3f} | {r['images_per_s']:.1f} | {r['peak_rss_mib']:.0f} | "
              f"{r['rss_growth_mib']:.0f} |")


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "train_step.py")
