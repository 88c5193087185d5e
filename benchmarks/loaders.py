"""Items per second of each dataset reader, on fixtures written in the official layouts at
the official frame sizes (the writers of tests/official_layouts.py).

    .venv/bin/python benchmarks/loaders.py [--items 24] [--workers 0 2] [--out DIR]
        [--camvid ../shared/data/camvid] [--images ../shared/data/ood-images]

Each reader goes through a DataLoader exactly as training uses it (decode, raw id -> train id
lookup, resize to the config's frame size, random crop of up to 512x512, flip; batch 4), the OoD
folder through its random-resized crop; one warm-up pass, then a timed pass. PNG decoding of
the full-size frames dominates; the fixtures' synthetic scenes have flat colours and compress
better than photographs, so real frames of the same size decode slower: ``--camvid`` and
``--images`` add rows for real data on disk. Run on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from torch.utils.data import DataLoader

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/official_layouts.py

from selseg.data.formats import labelled_dataset  # noqa: E402
from selseg.data.image_folder import UnlabelledImageFolder  # noqa: E402
from selseg.data.transforms import OoDImageTransform, PairedTransform  # noqa: E402
from tests.official_layouts import write_bdd100k, write_cityscapes, write_imagenet, write_wilddash  # noqa: E402
from tests.fakedata import write_segnet_tree  # noqa: E402

# reader -> (writer of `n` items at the official size, split, training frame size)
READERS = {
    "cityscapes": (lambda root, n: write_cityscapes(root, {"train": {"aachen": n}}, (1024, 2048)), "train", (512, 1024)),
    "bdd100k": (lambda root, n: write_bdd100k(root, {"train": n, "val": 1}, (720, 1280), test_images=0), "train", (512, 910)),
    "wilddash": (lambda root, n: write_wilddash(root, n, (1080, 1920)), "val", (512, 910)),
    "segnet": (lambda root, n: (write_segnet_tree(root, {"train": n}, (360, 480)), None), "train", (360, 480)),
}


def items_per_second(dataset, workers: int, batch: int = 4) -> float:
    loader = DataLoader(dataset, batch_size=batch, num_workers=workers, persistent_workers=workers > 0)
    for _ in loader:  # warm-up: worker start, page cache
        pass
    start = time.perf_counter()
    n = sum(len(b["image"] if isinstance(b, dict) else b) for b in loader)
    return n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--items", type=int, default=24)
    parser.add_argument("--workers", type=int, nargs="+", default=[0, 2])
    parser.add_argument("--out", help="where the fixtures are written (reused when given; default: a fresh "
                                      "temporary folder, removed afterwards)")
    parser.add_argument("--camvid", help="a real CamVid (SegNet layout) root: its train split as one more row")
    parser.add_argument("--images", help="a real image folder: one more row")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="selseg-loaders-") as tmp:
        measure(args, Path(args.out) if args.out else Path(tmp))


def measure(args, out: Path) -> None:
    print(f"| reader | frame | training size | " + " | ".join(f"items/s, {w} workers" for w in args.workers) + " |")
    print("|---|---|---|" + "---|" * len(args.workers))
    for name, (writer, split, size) in READERS.items():
        root = out / name
        if not root.exists():
            writer(root, args.items)
        ds = labelled_dataset(name, root, split, "synthetic_streets" if name == "segnet" else None,
                              PairedTransform(resize=size, crop=(min(512, size[0]), min(512, size[1])), hflip=True))
        frame = _frame(ds)
        rates = [items_per_second(ds, w) for w in args.workers]
        print(f"| {name} | {frame} | {size[0]}x{size[1]} | " + " | ".join(f"{r:.1f}" for r in rates) + " |")
    root = out / "imagenet"
    if not root.exists():
        write_imagenet(root, synsets=4, per_synset=args.items // 4, size=(375, 500))
    ood = UnlabelledImageFolder(root / "train", transform=OoDImageTransform((512, 512)))
    rates = [items_per_second(ood, w) for w in args.workers]
    print(f"| images (ImageNet tree) | 375x500 | 512x512 crop | " + " | ".join(f"{r:.1f}" for r in rates) + " |")
    if args.camvid:
        ds = labelled_dataset("segnet", args.camvid, "train", "camvid", PairedTransform(resize=(360, 480), crop=(352, 352), hflip=True))
        rates = [items_per_second(ds, w) for w in args.workers]
        print(f"| segnet, real CamVid train | {_frame(ds)} | 360x480, 352x352 crop | " + " | ".join(f"{r:.1f}" for r in rates) + " |")
    if args.images:
        ood = UnlabelledImageFolder(args.images, transform=OoDImageTransform((512, 512)))
        rates = [items_per_second(ood, w) for w in args.workers]
        print(f"| images, real ({len(ood)} files) | various | 512x512 crop | " + " | ".join(f"{r:.1f}" for r in rates) + " |")


def _frame(ds) -> str:
    from selseg.data.image_io import image_size

    h, w = image_size(ds.pairs[0].image)
    return f"{h}x{w}"


if __name__ == "__main__":
    from selseg.cli.script import one_line_errors

    one_line_errors(main, "loaders.py")
