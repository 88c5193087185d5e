"""ImageNet top-1 of the offline encoder weights (selseg.model.pretrained_weights).

    .venv/bin/python benchmarks/imagenet_top1.py [--data ../shared/data/ood-images] [--limit N]

Classifies the ImageNet sample images (one JPEG per class, ``nXXXXXXXX_name.jpg``; sorted file
names give the class index 0..999) with the full classifier of every installed registry
backbone, under two preprocessings:

* ``256/224 bilinear``: shorter side to 256 (bilinear), centre crop 224, for every backbone;
* ``timm native``: timm's eval protocol at the weights' own resolution: shorter side to
  ``floor(size / crop_pct)`` (bicubic), centre crop ``size`` (224/240/260 for lite0/1/2);

each with the weights' own normalisation (``normalization(backbone)``, mean = std = 0.5 here)
and, to show that it matters, with ImageNet's mean/std. Eval mode, no_grad, batch 50, float32,
channels_last (about twice as fast as contiguous on a 2-core CPU), ``--threads`` CPU threads.
One image per class is a small sample: at 85 % top-1, 1000 images give it to about +-1.1
points (one standard error).

Measured (2-core CPU, 2 threads; the published ImageNet-val top-1 of these checkpoints is
75.1 / 76.7 / 77.6 %; the sample images are easier than the validation set):

| backbone | 256/224 bilinear, own | ..., ImageNet norm | timm native, own | ..., ImageNet norm |
|---|---|---|---|---|
| tf_efficientnet_lite0 | 0.839 | 0.753 | 0.853 (224) | 0.759 |
| tf_efficientnet_lite1 | 0.854 | 0.800 | 0.865 (240) | 0.806 |
| tf_efficientnet_lite2 | 0.854 | 0.786 | 0.855 (260) | 0.784 |
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import timm
import torch
from PIL import Image
from torchvision.transforms import v2 as T

from selseg.model.preprocessing import IMAGENET_MEAN, IMAGENET_STD
from selseg.model.pretrained_weights import (PRETRAINED_WEIGHTS, PretrainedWeightsUnavailable, imagenet_state_dict,
                                             load_into, normalization, weights_file)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ood-images"


def load_images(files: list[Path], resize: int, crop: int, interpolation) -> torch.Tensor:
    """uint8 [N, 3, crop, crop]: shorter side to ``resize``, centre crop ``crop``."""
    tf = T.Compose([T.PILToTensor(), T.Resize(resize, interpolation=interpolation, antialias=True),
                    T.CenterCrop(crop)])
    return torch.stack([tf(Image.open(f).convert("RGB")) for f in files])


@torch.no_grad()
def top1(model: torch.nn.Module, images: torch.Tensor, mean, std, batch_size: int = 50) -> float:
    mean_t = torch.tensor(mean).view(1, 3, 1, 1)
    std_t = torch.tensor(std).view(1, 3, 1, 1)
    correct = 0
    for start in range(0, len(images), batch_size):
        x = ((images[start:start + batch_size].float() / 255 - mean_t) / std_t).contiguous(
            memory_format=torch.channels_last)
        pred = model(x).argmax(1)
        correct += int((pred == torch.arange(start, start + len(x))).sum())
    return correct / len(images)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--limit", type=int, default=None, help="first N classes only")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--batch-size", type=int, default=50)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    files = sorted(args.data.glob("n*.jpg"))[: args.limit]
    if not files:
        raise SystemExit(f"no nXXXXXXXX_*.jpg images in {args.data}")
    print(f"{len(files)} images from {args.data}, {args.threads} threads, batch {args.batch_size}")
    cache: dict[tuple, torch.Tensor] = {}
    rows = []
    for name, entry in PRETRAINED_WEIGHTS.items():
        try:
            weights_file(name)
        except PretrainedWeightsUnavailable as err:
            print(f"{name}: skipped ({err})")
            continue
        model = timm.create_model(name, pretrained=False).eval()
        unused = load_into(model, imagenet_state_dict(name))
        assert not unused, unused
        model = model.to(memory_format=torch.channels_last)
        crop_pct = model.pretrained_cfg.get("crop_pct", 0.875)
        protocols = {
            "256/224 bilinear": (256, 224, T.InterpolationMode.BILINEAR),
            f"timm native {entry.input_size}": (math.floor(entry.input_size / crop_pct),
                                                entry.input_size, T.InterpolationMode.BICUBIC),
        }
        for label, (resize, crop, interp) in protocols.items():
            key = (resize, crop, interp)
            if key not in cache:
                cache[key] = load_images(files, resize, crop, interp)
            for norm_label, (mean, std) in (("own", normalization(name)),
                                            ("imagenet", (IMAGENET_MEAN, IMAGENET_STD))):
                t = time.perf_counter()
                acc = top1(model, cache[key], mean, std, args.batch_size)
                rows.append((name, label, norm_label, acc, time.perf_counter() - t))
                print(f"{name:24s} {label:22s} norm={norm_label:8s} top-1 {acc:.3f}  "
                      f"({rows[-1][-1]:.1f} s)", flush=True)

    print("\n| backbone | preprocessing | normalisation | top-1 | seconds |\n|---|---|---|---|---|")
    for name, label, norm_label, acc, secs in rows:
        print(f"| {name} | {label} | {norm_label} | {acc:.3f} | {secs:.1f} |")


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "imagenet_top1.py")
