"""Cost of each encoder choice: training step and inference, PyTorch and onnxruntime.

    .venv/bin/python benchmarks/encoders.py [--steps 5] [--repeats 5] [--only NAME ...]

For resnet18 (from scratch, the paper's encoder) and each EfficientNet-Lite with its offline
ImageNet weights, at output stride 8 and 16: the median time of one stage-1 training step of
the full network (CE + OoDCon, batch 8, 128x128 crops, AdamW; after 2 warm-up steps), and the
median inference time of one 360x480 frame (batch 1, eval, no_grad; seg + OoD decoder, the
network's normalisation included) in PyTorch and in onnxruntime (the graph `selseg export`
writes, CPU provider, default graph optimisations). Each configuration runs in its own
process, one after the other; synthetic inputs. Prints a markdown table (docs/performance.md).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time

CONFIGS = {
    "resnet18 (scratch), OS 8": ("resnet18", False, 8),
    "resnet18 (scratch), OS 16": ("resnet18", False, 16),
    "lite0 (ImageNet), OS 8": ("tf_efficientnet_lite0", True, 8),
    "lite0 (ImageNet), OS 16": ("tf_efficientnet_lite0", True, 16),
    "lite1 (ImageNet), OS 8": ("tf_efficientnet_lite1", True, 8),
    "lite1 (ImageNet), OS 16": ("tf_efficientnet_lite1", True, 16),
    "lite2 (ImageNet), OS 8": ("tf_efficientnet_lite2", True, 8),
    "lite2 (ImageNet), OS 16": ("tf_efficientnet_lite2", True, 16),
}


def measure(name: str, steps: int, repeats: int) -> dict:
    import torch

    from selseg import build_model
    from selseg.losses import Criterion
    from selseg.model.deployed import DeployedSegmenter

    torch.manual_seed(0)
    backbone, pretrained, stride = CONFIGS[name]
    model = build_model(11, backbone, pretrained, output_stride=stride).train()
    criterion = Criterion({"ce": 1.0, "oodcon": 1.0}, torch.ones(11), max_vectors=4096)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    x = torch.rand(8, 3, 128, 128)
    seg = torch.randint(0, 11, (8, 128, 128))
    ood = torch.zeros(8, 128, 128, dtype=torch.uint8)
    ood[:, :64, :64] = 1
    seg[ood == 1] = 255
    times = []
    for i in range(steps + 2):
        t = time.perf_counter()
        loss = criterion(model(x, return_embeddings=True), seg, ood)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i >= 2:
            times.append(time.perf_counter() - t)
    model.eval()
    frame = torch.rand(1, 3, 360, 480)
    infer = []
    with torch.no_grad():
        model(frame)
        for _ in range(repeats):
            t = time.perf_counter()
            model(frame)
            infer.append(time.perf_counter() - t)
    ort = None
    try:
        import onnxruntime

        with tempfile.NamedTemporaryFile(suffix=".onnx") as f:
            torch.onnx.export(DeployedSegmenter(model).eval(), (frame,), f.name, input_names=["images"],
                              dynamic_axes={"images": {2: "h", 3: "w"}}, opset_version=17, dynamo=False)
            session = onnxruntime.InferenceSession(f.name, providers=["CPUExecutionProvider"])
            feed = {"images": frame.numpy()}
            session.run(None, feed)
            ort = []
            for _ in range(repeats):
                t = time.perf_counter()
                session.run(None, feed)
                ort.append(time.perf_counter() - t)
    except ImportError:
        pass
    return {"name": name, "train_s_per_step": statistics.median(times), "torch_s_per_frame": statistics.median(infer),
            "ort_s_per_frame": statistics.median(ort) if ort else None,
            "params_m": sum(p.numel() for p in model.parameters()) / 1e6, "threads": torch.get_num_threads()}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--only", nargs="+", choices=list(CONFIGS), metavar="NAME")
    p.add_argument("--config", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.config:
        print(json.dumps(measure(args.config, args.steps, args.repeats)))
        return
    print(f"train: stage-1 step (CE + OoDCon), batch 8 x 128x128, median of {args.steps}; "
          f"inference: 360x480, batch 1, median of {args.repeats}")
    print("| encoder | parameters (M) | train s/step | PyTorch s/frame | onnxruntime s/frame |")
    print("|---|---|---|---|---|")
    for name in args.only or CONFIGS:
        done = subprocess.run([sys.executable, __file__, "--config", name, "--steps", str(args.steps),
                               "--repeats", str(args.repeats)], capture_output=True, text=True, check=True)
        r = json.loads(done.stdout.strip().splitlines()[-1])
        ort = f"{r['ort_s_per_frame']:.3f}" if r["ort_s_per_frame"] is not None else "-"
        print(f"| {name} | {r['params_m']:.1f} | {r['train_s_per_step']:.2f} | {r['torch_s_per_frame']:.3f} | {ort} |",
              flush=True)


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "encoders.py")
