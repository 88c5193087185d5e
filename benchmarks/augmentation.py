"""Throughput of the paste augmentations next to the training step.

    .venv/bin/python benchmarks/augmentation.py [--batch 8] [--repeats 5]

For each resolution: DomainMix and CutMix images/s in this process (on a collated uint8
batch, as after the loader), DomainMix inside 2 DataLoader workers (applied in collate_fn;
the dataset hands out ready random uint8 tensors, so the loader's own cost is measured
separately and subtracted), and images/s of one full stage-1 training step (CE + OoDCon,
forward + backward + AdamW) at the same resolution.
"""

from __future__ import annotations

import argparse
import time

import torch
from torch.utils.data import DataLoader, Dataset

from selseg import build_model
from selseg.augmentation import CutMix, DomainMix
from selseg.losses import Criterion


def make_batch(b: int, h: int, w: int) -> dict:
    g = torch.Generator().manual_seed(0)
    return {"image": torch.randint(0, 256, (b, 3, h, w), generator=g, dtype=torch.uint8),
            "seg": torch.randint(0, 11, (b, h, w), generator=g).to(torch.uint8),
            "ood_target": torch.zeros(b, h, w, dtype=torch.uint8),
            "ood_image": torch.randint(0, 256, (b, 3, h, w), generator=g, dtype=torch.uint8)}


def images_per_s(fn, batch: int, repeats: int) -> float:
    fn()  # warm-up
    t = time.perf_counter()
    for _ in range(repeats):
        fn()
    return batch * repeats / (time.perf_counter() - t)


class RandomItems(Dataset):
    def __init__(self, n: int, h: int, w: int) -> None:
        self.n, self.h, self.w = n, h, w

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict:
        return {k: v[0] for k, v in make_batch(1, self.h, self.w).items()}


def loader_images_per_s(h: int, w: int, batch: int, batches: int, augment) -> float:
    def collate(items):
        out = torch.utils.data.default_collate(items)
        return augment(out) if augment is not None else out

    loader = DataLoader(RandomItems(batch * (batches + 2), h, w), batch_size=batch, num_workers=2, collate_fn=collate)
    it = iter(loader)
    next(it)
    next(it)  # workers started and warm
    t = time.perf_counter()
    for _ in range(batches):
        next(it)
    return batch * batches / (time.perf_counter() - t)


def train_step_images_per_s(h: int, w: int, batch: int, steps: int) -> float:
    model = build_model(11).train()
    crit = Criterion({"ce": 1.0, "oodcon": 1.0}, max_vectors=4096)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    x, seg = torch.randn(batch, 3, h, w), torch.randint(0, 11, (batch, h, w))
    ood = torch.zeros(batch, h, w, dtype=torch.uint8)
    ood[:, : h // 3] = 1

    def step():
        loss = crit(model(x), seg, ood)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()

    return images_per_s(step, batch, steps)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    print(f"torch threads: {torch.get_num_threads()}, batch {args.batch}")
    print("| resolution | DomainMix, 1 process | CutMix, 1 process | DomainMix in 2 workers | loader alone, 2 workers "
          "| train step (stage 1) | DomainMix share of a step |")
    print("|---|---|---|---|---|---|---|")
    for h, w, step_batch in ((128, 128, 8), (360, 480, 2), (512, 1024, 2)):
        batch = make_batch(args.batch, h, w)
        dm, cm = DomainMix(max_crops=3), CutMix(max_crops=3)
        dm_ips = images_per_s(lambda: dm(batch), args.batch, args.repeats)
        cm_ips = images_per_s(lambda: cm(batch), args.batch, args.repeats)
        workers_dm = loader_images_per_s(h, w, args.batch, args.repeats, DomainMix(max_crops=3))
        workers_none = loader_images_per_s(h, w, args.batch, args.repeats, None)
        step_ips = train_step_images_per_s(h, w, step_batch, 2)
        share = (1 / dm_ips) / (1 / step_ips)
        print(f"| {h}x{w} | {dm_ips:.1f} img/s | {cm_ips:.1f} img/s | {workers_dm:.1f} img/s | {workers_none:.1f} img/s "
              f"| {step_ips:.2f} img/s (batch {step_batch}) | {share:.1%} |")


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "augmentation.py")
