"""Training throughput of a config against the machine's measured peak: where a step's time goes.

    .venv/bin/python benchmarks/training_throughput.py --config configs/camvid/oodcon_cutmix.yaml \
        [--set KEY=VALUE ...] [--stage stage1] [--steps 20] [--loop-steps 30] [--out FILE.json]

Four measurements, in one process, on the threads torch uses (``torch.get_num_threads()``):

1. **peak**: a large fp32 matrix multiply (2048 x 2048, best of 5): the GFLOP/s this machine's
   BLAS reaches on these threads.
2. **FLOPs of a training step**: forward, loss and backward of one real batch counted by
   ``torch.utils.flop_counter.FlopCounterMode`` (the network's plain convolutions: the rewrites
   of ``selseg.model.atrous`` drop multiplications by padding and are switched off while
   counting, so the figure is the same before and after them).
3. **parts of a step**, in a loop of ``--steps`` steps (after 3 warm-up steps) over the
   config's training items read in this process: the loader's work for one batch (decode,
   resize, crop, OoD image; from a frame cache in a temporary folder when the config caches
   frames, as a run does), the paste augmentation, each part's forward (encoder, decoders,
   projection head), each loss term, the backward pass, the optimizer; medians.
4. **the real loop**: ``selseg.train`` itself for ``--loop-steps`` steps of the stage (the
   config's loaders and workers, Lightning's loop, no validation, no checkpoint inside the timed
   steps), timing each step from ``on_train_batch_start`` to ``on_train_batch_end`` (the
   network's work, the augmentation included) and the gap before the next one (waiting for the
   loader, Lightning's bookkeeping): images per second and the share of the wall time that is
   the network's.

Everything is printed as markdown and, with ``--out``, written as JSON. Run it alone on the
machine (no training or test run beside it): the figures are wall times.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import lightning as L
import torch
from torch.utils.data import DataLoader


def cpu_name() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines() if Path("/proc/cpuinfo").is_file() else []:
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def matmul_peak_gflops(n: int = 2048, repeats: int = 5) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    best = min(_timed(lambda: a @ b) for _ in range(repeats))
    return 2 * n**3 / best / 1e9


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


@contextlib.contextmanager
def plain_convolutions():
    """The network's convolutions as torch computes them (no rewrite), where selseg has one."""
    try:
        from selseg.model.atrous import plain_convolutions as plain
    except ImportError:  # a selseg before the rewrites
        yield
        return
    with plain():
        yield


class PartTimer:
    """Wall time of named calls: forward hooks on model parts, wrappers around callables."""

    def __init__(self) -> None:
        self.times: dict[str, list[float]] = {}
        self._open: dict[str, float] = {}

    def add(self, name: str, seconds: float) -> None:
        self.times.setdefault(name, []).append(seconds)

    def hook(self, module: torch.nn.Module, name: str) -> None:
        module.register_forward_pre_hook(lambda *_: self._open.__setitem__(name, time.perf_counter()))
        module.register_forward_hook(lambda *_: self.add(name, time.perf_counter() - self._open.pop(name)))

    def wrap(self, name: str, fn):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            out = fn(*args, **kwargs)
            self.add(name, time.perf_counter() - start)
            return out
        return timed

    def medians(self, skip: int) -> dict[str, float]:
        return {name: statistics.median(t[skip:]) for name, t in self.times.items() if len(t) > skip}


def build_stage(cfg, stage_name: str, cache: str):
    """(datamodule, module) of a stage as ``selseg.train`` builds them, its frames cached in
    the folder ``cache`` (as a run folder's frame_cache)."""
    from selseg.data.datamodule import SelSegDataModule
    from selseg.losses.weighted_ce import enet_class_weights
    from selseg.model.checkpoint import model_from_config
    from selseg.training.runner import stage_module

    datamodule = SelSegDataModule(cfg.data, cache_dir=cache)
    L.seed_everything(cfg.seed, verbose=False)
    model = model_from_config(cfg.model, datamodule.network_table.num_classes)
    if cfg.model.channels_last:
        model = model.to(memory_format=torch.channels_last)
    return datamodule, stage_module(cfg, stage_name, model, datamodule, enet_class_weights(datamodule.class_pixel_counts))


def conv_backward_flops(grad_out_shape, x_shape, w_shape, _bias, _stride, _padding, _dilation, transposed,
                        _output_padding, _groups, output_mask, out_shape=None, **kwargs) -> int:
    """FLOPs of ``aten.convolution_backward``: each gradient asked for (input, weight) costs as
    many multiply-adds as the forward, ``grad_out`` elements x ``Cin / groups x kh x kw``.
    (torch 2.14's own formula ignores ``groups``: a depthwise layer's backward is counted as a
    dense layer's.)"""
    if transposed:
        raise NotImplementedError("transposed convolutions are not counted")
    forward = 2 * _prod(grad_out_shape) * _prod(w_shape[1:])
    return forward * (int(output_mask[0]) + int(output_mask[1]))


def _prod(shape) -> int:
    out = 1
    for n in shape:
        out *= int(n)
    return out


def step_flops(module, batch) -> int:
    from torch.utils.flop_counter import FlopCounterMode

    mapping = {torch.ops.aten.convolution_backward: conv_backward_flops}
    with plain_convolutions(), FlopCounterMode(display=False, custom_mapping=mapping) as counter:
        terms, _ = module._common_step(batch, "train")
        terms["loss"].backward()
    module.zero_grad(set_to_none=True)
    return counter.get_total_flops()


def measure_parts(module, datamodule, steps: int, warmup: int = 3) -> tuple[dict[str, float], dict]:
    """Median seconds of each part of a training step, over ``steps`` steps after ``warmup``."""
    timer = PartTimer()
    model = module.model
    # the encoder's timm body: a skip decoder's encoder is called through forward_with_low_level
    timer.hook(getattr(model.encoder, "body", model.encoder), "forward: encoder")
    for part in ("seg_decoder", "ood_decoder", "projection_head"):
        timer.hook(getattr(model, part), f"forward: {part}")
    criterion = module.criterion
    for term in criterion.weights:
        setattr(criterion, f"_{term}", timer.wrap(f"loss: {term}", getattr(criterion, f"_{term}")))
    module.augmentation = timer.wrap("augmentation", module.augmentation)
    optimizer = module.configure_optimizers()
    optimizer = optimizer["optimizer"] if isinstance(optimizer, dict) else optimizer
    loader = DataLoader(datamodule.training_items(), batch_size=datamodule.cfg.batch_size, shuffle=True,
                        drop_last=True, num_workers=0)
    batches = iter(loader)
    module.train()
    flops = None
    for i in range(steps + warmup):
        start = time.perf_counter()
        try:
            batch = next(batches)
        except StopIteration:
            batches = iter(loader)
            batch = next(batches)
        timer.add("data: loader's work for one batch (one process)", time.perf_counter() - start)
        if i == 1:  # counted once, outside the timed parts
            flops = step_flops(module, batch)
        step_start = time.perf_counter()
        terms, _ = module._common_step(batch, "train")
        loss_end = time.perf_counter()
        optimizer.zero_grad(set_to_none=True)
        terms["loss"].backward()
        backward_end = time.perf_counter()
        optimizer.step()
        end = time.perf_counter()
        timer.add("backward", backward_end - loss_end)
        timer.add("optimizer", end - backward_end)
        timer.add("step (network's work)", end - step_start)
    return timer.medians(warmup), {"flops": flops, "batch": int(batch["image"].shape[0]),
                                   "crop": list(batch["image"].shape[-2:])}


class StepClock(L.Callback):
    """Wall time of each training step (batch start to batch end) and of the gap before it."""

    def __init__(self) -> None:
        self.steps: list[float] = []
        self.gaps: list[float] = []
        self._end = self._start = None

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        self._start = time.perf_counter()
        if self._end is not None:
            self.gaps.append(self._start - self._end)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self._end = time.perf_counter()
        self.steps.append(self._end - self._start)


def measure_loop(config: str, overrides: list[str], stage_name: str, steps: int, warmup: int = 5) -> dict:
    """``selseg.train`` for ``steps`` steps of ``stage_name`` (its other stages dropped)."""
    from selseg.config import load_config
    from selseg.training.runner import train

    with tempfile.TemporaryDirectory(prefix="selseg-throughput-") as tmp:
        cfg = load_config(config, [*overrides, f"run_dir={tmp}/run", f"stages.{stage_name}.max_steps={steps + warmup}",
                                   f"stages.{stage_name}.val_every_n_steps=null",
                                   f"stages.{stage_name}.checkpoint_every_n_steps={steps + warmup}",
                                   "trainer.limit_val_batches=0", "trainer.enable_progress_bar=false",
                                   "trainer.progress_every_n_steps=100000", "trainer.progress_every_s=1e9"])
        for other in [name for name in cfg.stages if name != stage_name]:
            del cfg.stages[other]
        clock = StepClock()
        start = time.perf_counter()
        train(cfg, callbacks=[clock])
        total = time.perf_counter() - start
    timed_steps, gaps = clock.steps[warmup:], clock.gaps[warmup - 1:]
    wall = sum(timed_steps) + sum(gaps)
    batch = cfg.data.batch_size
    return {"steps": len(timed_steps), "median_step_s": statistics.median(timed_steps),
            "first_step_s": clock.steps[0],  # with trainer.compile: the compilation's cost
            "median_gap_s": statistics.median(gaps), "images_per_s": batch * len(timed_steps) / wall,
            "network_share": sum(timed_steps) / wall, "wall_s_with_setup": total,
            "data_workers": cfg.data.num_workers}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", required=True)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--stage", default="stage1")
    parser.add_argument("--steps", type=int, default=20, help="timed steps of the parts loop (>= 1)")
    parser.add_argument("--loop-steps", type=int, default=30, help="timed steps of selseg.train (0: skip)")
    parser.add_argument("--out", help="write the figures as JSON here")
    args = parser.parse_args()
    if args.steps < 1 or args.loop_steps < 0:
        parser.error(f"--steps must be >= 1 and --loop-steps >= 0, got {args.steps} and {args.loop_steps}")

    from selseg.config import ConfigError, load_config

    try:
        cfg = load_config(args.config, args.overrides)
    except ConfigError as err:
        parser.error(str(err))
    if args.stage not in cfg.stages:
        parser.error(f"--stage {args.stage!r}: the config's stages are {list(cfg.stages)}")
    threads = torch.get_num_threads()
    peak = matmul_peak_gflops()
    with tempfile.TemporaryDirectory(prefix="selseg-throughput-cache-") as cache:  # removed when measured
        datamodule, module = build_stage(cfg, args.stage, cache)
        parts, info = measure_parts(module, datamodule, args.steps)
        del datamodule, module  # the memory maps of the cache closed before it is removed
    step = parts["step (network's work)"]
    result = {"config": args.config, "overrides": args.overrides, "stage": args.stage, "cpu": cpu_name(),
              "threads": threads, "torch": torch.__version__, "peak_gflops": peak, **info, "parts_s": parts,
              "achieved_gflops": info["flops"] / step / 1e9, "images_per_s_network": info["batch"] / step}
    result["fraction_of_peak"] = result["achieved_gflops"] / peak
    if args.loop_steps:
        result["loop"] = measure_loop(args.config, args.overrides, args.stage, args.loop_steps)
    print(report(result))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))


def report(r: dict) -> str:
    lines = [f"{r['config']} {' '.join(r['overrides'])} ({r['stage']}): batch {r['batch']} x {r['crop'][0]}x{r['crop'][1]}, "
             f"{r['cpu']}, {r['threads']} threads, torch {r['torch']}",
             f"peak (fp32 matmul 2048^3): {r['peak_gflops']:.1f} GFLOP/s; a step: {r['flops'] / 1e9:.1f} GFLOP, "
             f"{r['parts_s']['step (network' + chr(39) + 's work)']:.3f} s -> {r['achieved_gflops']:.1f} GFLOP/s, "
             f"{r['fraction_of_peak']:.1%} of peak, {r['images_per_s_network']:.2f} images/s",
             "", "| part | median s | share of the step |", "|---|---|---|"]
    step = r["parts_s"]["step (network's work)"]
    for name, seconds in r["parts_s"].items():
        share = "" if name.startswith(("step", "data")) else f"{seconds / step:.1%}"
        lines.append(f"| {name} | {seconds:.4f} | {share} |")
    if "loop" in r:
        loop = r["loop"]
        lines += ["", f"selseg.train, {loop['steps']} steps, {loop['data_workers']} loader workers: "
                  f"{loop['images_per_s']:.2f} images/s, step {loop['median_step_s']:.3f} s, gap "
                  f"{loop['median_gap_s']:.4f} s (median), network's share of the wall time {loop['network_share']:.1%}; "
                  f"first step {loop['first_step_s']:.1f} s"]
    return "\n".join(lines)


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(lambda: sys.exit(main()), "training_throughput.py")
