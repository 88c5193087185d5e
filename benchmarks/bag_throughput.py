"""A bag in and out at the folder path's frames per second? (issue 49's goal: within 10%).

Writes N frames of H x W (CamVid test frames, cycled and resized, or noise without them) once
as a bag of each asked kind (rgb8 Images, or jpeg CompressedImages with --compressed) and once
as a folder of PNGs (JPEGs with --compressed), then times, one after the other in this process,
``selseg.predict`` on the folder and ``selseg.api.bag_prediction.predict_bag`` on each bag
(same checkpoint, threshold and threads), and prints frames/s and the ratio. Run it on an idle
machine.

    PYTHONPATH=src .venv/bin/python benchmarks/bag_throughput.py --checkpoint CKPT_OR_NAME \\
        [--frames 1000] [--size 360 480] [--formats rosbag1 rosbag2-sqlite3 rosbag2-mcap] [--compressed] \\
        [--threads 2] [--out figures.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

CAMVID_TEST = Path("../shared/data/camvid/test")


def frames(n: int, size: tuple[int, int]) -> list[np.ndarray]:
    files = sorted(CAMVID_TEST.glob("*.jpg")) if CAMVID_TEST.is_dir() else []
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        if files:
            image = Image.open(files[i % len(files)]).convert("RGB").resize((size[1], size[0]), Image.BILINEAR)
            out.append(np.asarray(image))
        else:
            out.append(rng.integers(0, 255, (*size, 3), dtype=np.uint8))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--size", type=int, nargs=2, default=[360, 480])
    parser.add_argument("--formats", nargs="+", default=["rosbag1", "rosbag2-sqlite3", "rosbag2-mcap"])
    parser.add_argument("--compressed", action="store_true", help="jpeg CompressedImage messages and JPEG files")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--threshold", type=float, default=0.5)
    parser.add_argument("--out")
    args = parser.parse_args()

    import selseg
    from selseg.api.bag_prediction import predict_bag
    from selseg.deployment.bags import BagWriter
    from selseg.provenance import machine

    images = frames(args.frames, tuple(args.size))
    result = {"checkpoint": args.checkpoint, "frames": args.frames, "size": args.size, "compressed": args.compressed,
              "threads": args.threads, "machine": machine(args.threads), "frames_per_s": {}}
    with tempfile.TemporaryDirectory(prefix="selseg-bag-throughput-") as tmp:
        tmp = Path(tmp)
        folder = tmp / "frames"
        folder.mkdir()
        for i, image in enumerate(images):
            Image.fromarray(image).save(folder / (f"{i:05d}.jpg" if args.compressed else f"{i:05d}.png"),
                                        quality=90)
        bags = {}
        for fmt in args.formats:
            bags[fmt] = tmp / ("in.bag" if fmt == "rosbag1" else f"in-{fmt}")
            with BagWriter(bags[fmt], fmt) as w:
                for i, image in enumerate(images):
                    where = (1_000_000 * (i + 1), (i // 10, (i % 10) * 100_000_000), "camera")
                    if args.compressed:
                        w.write_compressed("/camera/image/compressed", *where, image)
                    else:
                        w.write_image("/camera/image_raw", *where, image, "rgb8")
        topic = "/camera/image/compressed" if args.compressed else "/camera/image_raw"
        start = time.perf_counter()
        selseg.predict(args.checkpoint, [folder], out=tmp / "folder-out", threshold=args.threshold,
                       threads=args.threads)
        result["frames_per_s"]["folder"] = args.frames / (time.perf_counter() - start)
        for fmt, bag in bags.items():
            start = time.perf_counter()
            run = predict_bag(args.checkpoint, bag, [topic], out=tmp / ("out.bag" if fmt == "rosbag1" else f"out-{fmt}"),
                              threshold=args.threshold, threads=args.threads)
            result["frames_per_s"][fmt] = run.total_frames / (time.perf_counter() - start)
    folder_fps = result["frames_per_s"]["folder"]
    result["ratio_to_folder"] = {k: v / folder_fps for k, v in result["frames_per_s"].items() if k != "folder"}
    print(f"{args.frames} frames {args.size[0]}x{args.size[1]} ({'jpeg' if args.compressed else 'raw rgb8 / png'}), "
          f"{args.threads} threads, {result['machine']['cpu']}:")
    for k, v in result["frames_per_s"].items():
        ratio = "" if k == "folder" else f" ({result['ratio_to_folder'][k]:.2f}x the folder path)"
        print(f"  {k}: {v:.2f} frames/s{ratio}")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(lambda: sys.exit(main()), "bag_throughput.py")
