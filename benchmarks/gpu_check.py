"""The GPU check, for the session that is lent a GPU (docs/performance.md says whether one
has been): in well under ten minutes on one device,

1. the cross-rank OoDCon on a one-rank process group (NCCL on a GPU, gloo on the CPU) against
   the per-rank loss: the same value and gradients (a smoke test of the collectives' path);
2. stage-1 training steps (CE + OoDCon, max_vectors null as the GPU schedule has it) of the full
   network at the GPU schedule's crops (352 x 352, batch 8), synthetic inputs, for fp32,
   bf16-mixed, bf16 + channels_last and bf16 + channels_last + torch.compile: seconds per step
   (median after warm-up), images/s, peak device memory;

written to OUT/gpu_check.json and OUT/gpu_check.md. ``--device cpu --steps 2 --size 64`` runs
the same code here, as a dry run.

    python benchmarks/gpu_check.py --out OUT [--backbone tf_efficientnet_lite0] [--steps 200]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import torch


def cross_rank_smoke(device: str) -> dict:
    import torch.distributed as dist

    from selseg.losses.oodcon_gathered import cross_rank_oodcon
    from selseg.losses.oodcon_streamed import streamed_oodcon_loss

    with tempfile.TemporaryDirectory() as tmp:
        dist.init_process_group("nccl" if device == "cuda" else "gloo", init_method=f"file://{tmp}/rv",
                                rank=0, world_size=1)
        try:
            g = torch.Generator().manual_seed(0)
            z = torch.randn(4096, 64, generator=g).to(device)
            labels = (torch.rand(4096, generator=g) < 0.25).to(torch.uint8).to(device)
            a, b = z.clone().requires_grad_(True), z.clone().requires_grad_(True)
            local = streamed_oodcon_loss(a, labels == 1, 0.1, 0.2)
            local.backward()
            gathered = cross_rank_oodcon(b, labels, streamed_oodcon_loss, 0.1, 0.2, None, seed=0)
            gathered.backward()
            return {"local": local.item(), "gathered": gathered.item(),
                    "max_grad_difference": (a.grad - b.grad).abs().max().item(),
                    "ok": abs(local.item() - gathered.item()) < 1e-4 and (a.grad - b.grad).abs().max().item() < 1e-5}
        finally:
            dist.destroy_process_group()


def train_steps(device: str, backbone: str, size: int, batch: int, steps: int, precision: str,
                channels_last: bool, compile_: bool) -> dict:
    from selseg import build_model
    from selseg.losses import Criterion
    from selseg.training.freezing import apply_trainable, set_stage_modes

    torch.manual_seed(0)
    trainable = ["encoder", "seg_decoder", "projection_head"]
    model = build_model(11, backbone=backbone, pretrained=False).to(device)
    apply_trainable(model, trainable)
    model.train()
    set_stage_modes(model, trainable)
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    network = torch.compile(model) if compile_ else model
    criterion = Criterion({"ce": 1.0, "oodcon": 1.0}, torch.ones(11, device=device), max_vectors=None).to(device)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    x = torch.rand(batch, 3, size, size, device=device)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    seg = torch.randint(0, 11, (batch, size, size), device=device)
    ood = torch.zeros(batch, size, size, dtype=torch.uint8, device=device)
    ood[:, : size // 2, : size // 2] = 1
    seg[ood == 1] = 255
    if device == "cuda":
        torch.cuda.reset_peak_memory_stats()
    warm = 5 if compile_ else 3
    times, start_all = [], time.perf_counter()
    for i in range(steps + warm):
        t = time.perf_counter()
        with torch.autocast(device_type=device, dtype=torch.bfloat16, enabled=precision == "bf16-mixed"):
            out = network(x, return_embeddings=True)
            loss = criterion(out, seg, ood)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if device == "cuda":
            torch.cuda.synchronize()
        if i >= warm:
            times.append(time.perf_counter() - t)
    step = statistics.median(times)
    return {"precision": precision, "channels_last": channels_last, "compile": compile_, "s_per_step": step,
            "p95_s": sorted(times)[max(0, math.ceil(0.95 * len(times)) - 1)], "images_per_s": batch / step,
            "peak_memory_mib": torch.cuda.max_memory_allocated() / 2**20 if device == "cuda" else None,
            "wall_s_incl_warmup": time.perf_counter() - start_all, "loss": loss.item()}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--out", default=os.environ.get("OUT", "gpu_check"))
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--backbones", nargs="+", default=["resnet18", "tf_efficientnet_lite0"])
    p.add_argument("--size", type=int, default=352)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--steps", type=int, default=200)
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.device == "cuda":
        torch.backends.cudnn.benchmark = True
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
    report = {"device": torch.cuda.get_device_name() if args.device == "cuda" else platform.processor() or "cpu",
              "torch": torch.__version__, "size": args.size, "batch": args.batch, "steps": args.steps,
              "cross_rank_smoke": cross_rank_smoke(args.device), "training": []}
    print(json.dumps(report["cross_rank_smoke"]), flush=True)
    configs = [("32-true", False, False), ("bf16-mixed", False, False), ("bf16-mixed", True, False),
               ("bf16-mixed", True, True)]
    for backbone in args.backbones:
        for precision, cl, comp in configs:
            try:
                row = {"backbone": backbone, **train_steps(args.device, backbone, args.size, args.batch, args.steps,
                                                           precision, cl, comp)}
            except Exception as err:  # one configuration failing (e.g. compile) must not lose the others
                row = {"backbone": backbone, "precision": precision, "channels_last": cl, "compile": comp,
                       "error": f"{type(err).__name__}: {str(err)[:300]}"}
            report["training"].append(row)
            print(json.dumps(row), flush=True)
            (out / "gpu_check.json").write_text(json.dumps(report, indent=2))
    lines = [f"device {report['device']}, torch {report['torch']}; stage 1 (CE + OoDCon, max_vectors null), "
             f"batch {args.batch} x {args.size}x{args.size}, {args.steps} timed steps, synthetic inputs", "",
             f"cross-rank OoDCon on one rank = local loss: {report['cross_rank_smoke']['ok']}", "",
             "| backbone | precision | channels_last | compile | s/step | p95 | images/s | peak memory (MiB) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in report["training"]:
        if "error" in r:
            lines.append(f"| {r['backbone']} | {r['precision']} | {r['channels_last']} | {r['compile']} | {r['error']} |||| ")
            continue
        mem = "n/a" if r["peak_memory_mib"] is None else f"{r['peak_memory_mib']:.0f}"
        lines.append(f"| {r['backbone']} | {r['precision']} | {r['channels_last']} | {r['compile']} | "
                     f"{r['s_per_step']:.4f} | {r['p95_s']:.4f} | {r['images_per_s']:.1f} | {mem} |")
    (out / "gpu_check.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "gpu_check.py")
