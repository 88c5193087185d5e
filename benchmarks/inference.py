"""Inference latency per frame: segmentation only vs segmentation + OoD decoder.

    .venv/bin/python benchmarks/inference.py [--repeats 5] [--parts] [--fuse]

Eval mode, torch.no_grad, batch 1, float32. "seg only" runs encoder + ASPP decoder; "seg +
OoD" the full inference forward (the projection head never runs at inference). The two are
timed alternately (so slow phases of a noisy machine hit both), after one warm-up each;
the table gives the minimum and the median over the repeats. With onnxruntime installed, the
same network (seg + OoD decoder, normalisation included) exported by `selseg export`'s code
is timed on onnxruntime's CPU provider beside them.

``--parts`` decides the OoD decoder's share without the noise of two whole-network timings:
FLOPs of each part counted by ``torch.utils.flop_counter`` (deterministic), and each part
timed alone on fixed inputs (the OoD decoder on precomputed encoder features), minimum over
the repeats. ``--fuse`` folds every BatchNorm into its convolution first
(``selseg.model.fusion``), as a deployment would.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from selseg import build_model


def alternate(fns, repeats: int) -> list[list[float]]:
    for fn in fns:
        fn()
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t = time.perf_counter()
            fn()
            times[i].append(time.perf_counter() - t)
    return times


def onnx_session(model):
    """An onnxruntime session of the deployed network, or None without onnxruntime."""
    try:
        import onnxruntime
    except ImportError:
        return None
    import tempfile

    from selseg.model.deployed import DeployedSegmenter

    with tempfile.NamedTemporaryFile(suffix=".onnx", delete=False) as f:
        path = f.name
    torch.onnx.export(DeployedSegmenter(model).eval(), (torch.rand(1, 3, 64, 64),), path, input_names=["images"],
                      dynamic_axes={"images": {2: "h", 3: "w"}}, opset_version=17, dynamo=False)
    return onnxruntime.InferenceSession(path, providers=["CPUExecutionProvider"])


def parts(model, repeats: int) -> None:
    from torch.utils.flop_counter import FlopCounterMode

    print("| resolution | GFLOP encoder / ASPP decoder / OoD decoder | OoD decoder share of FLOPs (of seg only) "
          "| min s encoder / ASPP decoder / OoD decoder | OoD decoder share of time (of seg only) |")
    print("|---|---|---|---|---|")
    with torch.no_grad():
        for h, w in ((360, 480), (1024, 2048)):
            x = torch.randn(1, 3, h, w)
            features = model.encoder(x)
            calls = {"encoder": lambda: model.encoder(x), "seg_decoder": lambda: model.seg_decoder(features, (h, w)),
                     "ood_decoder": lambda: model.ood_decoder(features, (h, w))}
            flops = {}
            for name, fn in calls.items():
                counter = FlopCounterMode(display=False)
                with counter:
                    fn()
                flops[name] = counter.get_total_flops() / 1e9
            times = {name: min(t) for name, t in zip(calls, alternate(list(calls.values()), repeats))}
            seg_flops, seg_time = flops["encoder"] + flops["seg_decoder"], times["encoder"] + times["seg_decoder"]
            print(f"| {h}x{w} | {flops['encoder']:.1f} / {flops['seg_decoder']:.1f} / {flops['ood_decoder']:.2f} | "
                  f"{flops['ood_decoder'] / seg_flops:.2%} | {times['encoder']:.3f} / {times['seg_decoder']:.3f} / "
                  f"{times['ood_decoder']:.4f} | {times['ood_decoder'] / seg_time:.2%} |", flush=True)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--parts", action="store_true", help="FLOPs and alone-timings of encoder, ASPP and OoD decoders")
    p.add_argument("--fuse", action="store_true", help="fold BatchNorm into the convolutions first")
    args = p.parse_args()
    model = build_model(19).eval()
    if args.fuse:
        from selseg.model.fusion import fuse_for_inference

        model, pairs = fuse_for_inference(model)
        print(f"fused {pairs} Conv2d -> BatchNorm2d pairs")
    if args.parts:
        parts(model, args.repeats)
        return
    session = onnx_session(model)
    print(f"torch threads: {torch.get_num_threads()}")
    print("| resolution | seg only: min / median s | seg + OoD decoder: min / median s | OoD decoder overhead (min / median) "
          "| onnxruntime, seg + OoD: min / median s |")
    print("|---|---|---|---|---|")
    with torch.no_grad():
        for h, w in ((360, 480), (1024, 2048)):
            x = torch.randn(1, 3, h, w)

            def seg_only():
                return model.seg_decoder(model.encoder(x), (h, w))

            fns = [seg_only, lambda: model(x)]
            if session is not None:
                feed = {"images": torch.rand(1, 3, h, w).numpy()}
                fns.append(lambda: session.run(None, feed))
            times = alternate(fns, args.repeats)
            (s_min, f_min), (s_med, f_med) = (min(times[0]), min(times[1])), (statistics.median(times[0]), statistics.median(times[1]))
            ort = f"{min(times[2]):.3f} / {statistics.median(times[2]):.3f}" if session is not None else "-"
            print(f"| {h}x{w} | {s_min:.3f} / {s_med:.3f} | {f_min:.3f} / {f_med:.3f} | "
                  f"{f_min / s_min - 1:+.1%} / {f_med / s_med - 1:+.1%} | {ort} |", flush=True)


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "inference.py")
