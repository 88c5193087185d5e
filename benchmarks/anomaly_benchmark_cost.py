"""Wall time and peak memory of ``selseg benchmark`` at a benchmark's native resolution.

    .venv/bin/python benchmarks/anomaly_benchmark_cost.py --checkpoint CKPT [--frames 3]
        [--size 1024 2048] [--resize H W] [--export smiyc]

Writes ``--frames`` random frames with a labelled obstacle at ``--size`` in the
SegmentMeIfYouCan ObstacleTrack layout (so the component metrics run too), runs the benchmark
in a fresh process and prints its wall time, seconds per frame and peak RSS (the network's
activations at that size dominate; the metrics are bounded: 2^20 score bins per score), and
the CPU it ran on.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path


def write_frames(root: Path, count: int, size: tuple[int, int]) -> None:
    import numpy as np
    from PIL import Image

    rng = np.random.default_rng(0)
    base = root / "dataset_ObstacleTrack"
    (base / "images").mkdir(parents=True)
    (base / "labels_masks").mkdir(parents=True)
    h, w = size
    for i in range(count):
        fid = f"validation_{i + 1}"
        Image.fromarray(rng.integers(0, 256, (h, w, 3), dtype=np.uint8)).save(base / "images" / f"{fid}.webp",
                                                                            quality=80)
        label = np.full((h, w), 255, np.uint8)
        label[h // 2:, w // 4: 3 * w // 4] = 0  # the road
        label[3 * h // 4: 3 * h // 4 + h // 16, w // 2: w // 2 + w // 32] = 1  # an obstacle on it
        Image.fromarray(label).save(base / "labels_masks" / f"{fid}_labels_semantic.png")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--frames", type=int, default=3)
    parser.add_argument("--size", type=int, nargs=2, default=[1024, 2048])
    parser.add_argument("--resize", type=int, nargs=2)
    parser.add_argument("--export", choices=("smiyc", "fishyscapes"))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        write_frames(Path(tmp) / "data", args.frames, tuple(args.size))
        command = [sys.executable, "-m", "selseg.cli.main", "benchmark", "smiyc-obstacle", "--root",
                   str(Path(tmp) / "data"), "--checkpoint", args.checkpoint, "--out", str(Path(tmp) / "out"),
                   "--quiet", "--figure-frames", "0"]
        if args.resize:
            command += ["--resize", *map(str, args.resize)]
        if args.export:
            command += ["--export", args.export]
        subprocess.run(command, check=True)
        manifest = json.loads((Path(tmp) / "out" / "benchmark.json").read_text())["manifest"]
    wall = manifest["wall_time_s"]
    from selseg.provenance import machine

    print(json.dumps({"machine": machine(), "frames": args.frames, "size": args.size, "resize": args.resize,
                      "export": args.export, "wall_s": wall, "s_per_frame_two_passes": round(wall / args.frames, 2),
                      "peak_rss_mib": manifest["peak_rss_mib"]}))


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "anomaly_benchmark_cost.py")
