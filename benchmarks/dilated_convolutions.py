"""The dilated convolutions of the encoders, as torch computes them and as selseg.model.atrous does.

    .venv/bin/python benchmarks/dilated_convolutions.py [--repeats 15] [--rounds 3] [--onednn-paths]

1. Each dilated depthwise layer of EfficientNet-Lite0 at output stride 8 on the 16x16 features of
   a 128x128 crop (batch 8): forward + backward, torch's convolution against ``atrous_conv2d``,
   medians of ``--repeats``, the two interleaved.
2. A whole stage-1 training step of the Lite0 OS8 network (CE + OoDCon, AdamW, batch 8, 128x128,
   synthetic inputs) with torch's convolutions (``plain_convolutions()``) or the rewrites, each in
   the default and the channels-last memory format: one process, the four interleaved for
   ``--rounds`` rounds of 5 steps (after 2 warm-up steps each), median step.
3. ``--onednn-paths``: which oneDNN implementation runs a depthwise forward (``ONEDNN_VERBOSE=1``,
   in a child process) for kernels and dilations whose "same" padding is below and above 4 px.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import time

import torch
import torch.nn.functional as F

from selseg import build_model
from selseg.losses.criterion import Criterion
from selseg.model.atrous import atrous_conv2d, plain_convolutions
from selseg.training.freezing import apply_trainable, set_stage_modes

# (channels, kernel, dilation) of Lite0's dilated depthwise layers at output stride 8
LITE0_OS8_LAYERS = [(480, 3, 2), (480, 5, 2), (672, 5, 2), (1152, 5, 4), (1152, 3, 4)]
PATH_CASES = [(5, 2), (3, 4), (5, 3), (5, 4), (3, 8)]


def median_ms(fn, repeats: int) -> float:
    for _ in range(2):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times)


def layers(repeats: int) -> None:
    print("| channels, kernel, dilation (16x16, batch 8) | torch: fwd + bwd ms | atrous: fwd + bwd ms |")
    print("|---|---|---|")
    for c, k, d in LITE0_OS8_LAYERS:
        x = torch.randn(8, c, 16, 16, requires_grad=True)
        w = torch.randn(c, 1, k, k, requires_grad=True)
        grad = torch.randn(8, c, 16, 16)
        plain = median_ms(lambda: torch.autograd.backward(F.conv2d(x, w, padding=d * (k // 2), dilation=d, groups=c),
                                                          grad), repeats)
        ours = median_ms(lambda: torch.autograd.backward(atrous_conv2d(x, w, None, (d, d), c), grad), repeats)
        print(f"| {c}, {k}x{k}, {d} | {plain:.1f} | {ours:.1f} |")


def network_steps(rounds: int) -> None:
    torch.manual_seed(0)
    variants = {}
    for plain in (True, False):
        for channels_last in (False, True):
            model = build_model(11, "tf_efficientnet_lite0", output_stride=8)
            parts = ["encoder", "seg_decoder", "projection_head"]
            apply_trainable(model, parts)
            model.train()
            set_stage_modes(model, parts)
            fmt = torch.channels_last if channels_last else torch.contiguous_format
            model = model.to(memory_format=fmt)
            opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
            name = ("torch" if plain else "atrous") + (", channels-last" if channels_last else "")
            variants[name] = (model, opt, plain, fmt)
    criterion = Criterion({"ce": 1.0, "oodcon": 1.0}, torch.ones(11))
    x = torch.randint(0, 256, (8, 3, 128, 128), dtype=torch.uint8)
    seg = torch.randint(0, 11, (8, 128, 128))
    ood = torch.zeros(8, 128, 128, dtype=torch.uint8)
    ood[:, :40, :40] = 1
    seg[ood == 1] = 255

    def step(model, opt, plain, fmt):
        with plain_convolutions() if plain else contextlib.nullcontext():
            out = model(x.contiguous(memory_format=fmt), return_embeddings=True, heads=("seg_logits",))
            loss = criterion(out, seg, ood)["loss"]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

    times = {name: [] for name in variants}
    for _ in range(rounds):
        for name, args in variants.items():
            for _ in range(2):
                step(*args)
            for _ in range(5):
                start = time.perf_counter()
                step(*args)
                times[name].append(time.perf_counter() - start)
    print("\n| Lite0 OS8 stage-1 step (batch 8, 128x128) | median s | min s |")
    print("|---|---|---|")
    for name, t in times.items():
        print(f"| {name} | {statistics.median(t):.3f} | {min(t):.3f} |")


def onednn_paths() -> None:
    code = ("import torch, torch.nn.functional as F\n"
            f"for k, d in {PATH_CASES}:\n"
            "    x, w = torch.randn(8, 1152, 16, 16), torch.randn(1152, 1, k, k)\n"
            "    print(f'CASE {k} {d}', flush=True)\n"
            "    for _ in range(2): F.conv2d(x, w, padding=d * (k // 2), dilation=d, groups=1152)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "ONEDNN_VERBOSE": "1"}).stdout
    print("\n| depthwise forward, 1152 x 16x16, batch 8 | padding | oneDNN implementation | ms (2nd call) |")
    print("|---|---|---|---|")
    case, seen = None, 0
    for line in out.splitlines():
        if line.startswith("CASE"):
            case, seen = tuple(int(v) for v in line.split()[1:]), 0
        elif ",exec,cpu,convolution," in line and case is not None:
            seen += 1
            if seen == 2:
                fields = line.split(",")
                k, d = case
                print(f"| {k}x{k}, dilation {d} | {d * (k // 2)} | {fields[6]} | {float(fields[-1]):.2f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--onednn-paths", action="store_true")
    args = parser.parse_args()
    if args.repeats < 1 or args.rounds < 1:
        parser.error(f"--repeats and --rounds must be >= 1, got {args.repeats} and {args.rounds}")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    layers(args.repeats)
    network_steps(args.rounds)
    if args.onednn_paths:
        onednn_paths()


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "dilated_convolutions.py")
