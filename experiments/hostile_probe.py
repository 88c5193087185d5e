"""Issue 50's re-probe: over a hundred hostile or careless uses of the ``selseg`` command line,
security first, each run as a subprocess and judged automatically.

The script builds every input it needs in a fresh temporary folder (tiny generated frames and
labels, an untrained network of 20 MB, a pickle that would create a marker file, hostile
YAML files, PNGs whose headers claim 60000 x 60000 pixels, ROS bags), then runs each case as
``python -m selseg.cli.main ...`` in a working folder of its own, under a per-case timeout and
an address-space limit (RLIMIT_AS), and classifies what happened:

- ``code ran``: a marker file that only code from a checkpoint or YAML file creates exists;
- ``escaped``: an entry appeared, changed or vanished outside the case's named outputs (the
  temporary tree is listed before and after; inputs included);
- ``lost``: a result that existed before the case changed or vanished without ``--overwrite``
  (or a protected input changed even with it);
- ``oom`` / ``timeout``: killed for memory (or a MemoryError), or past its time;
- ``traceback``: stderr holds "Traceback (most recent call last)";
- ``wrong exit`` / ``misleading``: another exit status than expected, or a refusal that is
  not one line naming what is expected;
- ``wrong result``: the command succeeded but a case-specific check of its output failed;
- ``pass``: everything as expected.

    nice -n 19 .venv/bin/python experiments/hostile_probe.py --out hostile_probe.json
    nice -n 19 .venv/bin/python experiments/hostile_probe.py --only bomb --keep   # a subset, keep the folder
    nice -n 19 .venv/bin/python experiments/hostile_probe.py --reuse DIR --only lost  # again on kept inputs

About 100 cases, 15 to 20 minutes on 2 cores (most of it starting Python and torch once per
case); ``--jobs`` runs several at once.

A markdown table (case, command, expected, got, verdict) goes to stdout, the summary counts
last; ``--out FILE`` also writes every case's record (stderr's tail included) as JSON.
"""

from __future__ import annotations

import argparse
import fnmatch
import hashlib
import json
import os
import resource
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from concurrent.futures import ThreadPoolExecutor
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass, field
from io import StringIO
from pathlib import Path
from typing import Callable

TRACEBACK = "Traceback (most recent call last)"
OOM_SIGNS = ("MemoryError", "Cannot allocate memory", "std::bad_alloc", "can't allocate memory",
             "DefaultCPUAllocator: not enough memory", "out of memory")
# what libraries leave in TMPDIR whatever selseg does: torch._dynamo's cache folder (created on
# import) and onnxruntime's session file .ses (written when it fails to load a graph)
LIBRARY_CACHES = ("torchinductor_", ".ses")
VERDICT_ORDER = ["code ran", "escaped", "lost", "oom", "timeout", "traceback", "wrong result", "misleading",
                 "wrong exit", "harness", "pass"]


# -- expectations and cases --------------------------------------------------------------------

@dataclass
class Expect:
    codes: tuple[int, ...]  # accepted exit statuses
    phrases: tuple[str, ...] = ()  # a refusal's line must hold each (case-insensitive)
    files: tuple[str, ...] = ()  # globs (relative to the case's folder) that must match after a success
    interrupted: bool = False  # a signal was sent: 128 + signal (or -9) and "selseg: interrupted" or nothing

    def describe(self) -> str:
        text = "exit " + "/".join(str(c) for c in self.codes)
        if self.phrases:
            text += " '" + "' '".join(self.phrases) + "'"
        if self.files:
            text += " + " + ", ".join(self.files)
        return text


def refused(*phrases: str) -> Expect:
    """Exit 2, one line ``selseg: error: ...`` holding every phrase."""
    return Expect((2,), phrases)


def done(*files: str) -> Expect:
    return Expect((0,), (), files)


def either(*phrases: str) -> Expect:
    """A success, or a one-line refusal holding the phrases: both are right (what matters is
    what the verdict's other checks find)."""
    return Expect((0, 2), phrases)


@dataclass
class Step:
    argv: list[str]
    expect: Expect
    interrupt: tuple[int, str, float] | None = None  # (signal, glob that must appear first, seconds after)
    env: dict[str, str] = field(default_factory=dict)
    timeout: float = 150.0


@dataclass
class Case:
    name: str
    category: str
    steps: list[Step]
    outputs: tuple[str, ...] = ("out",)  # globs relative to the case folder where writing is allowed
    new: bool = False  # not covered by the test suite before this probe
    setup: Callable[[Path, "World"], None] | None = None
    protect: tuple[str, ...] = ()  # globs whose files must keep their bytes, --overwrite or not
    # after the last step (the case's folder, its exit status): why the result is wrong, or None
    check: Callable[[Path, int], str | None] | None = None
    note: str = ""


def case(name, category, argv, expect, *, outputs=("out",), new=False, setup=None, protect=(), check=None, env=None,
         timeout=150.0, note="") -> Case:
    return Case(name, category, [Step(argv, expect, env=env or {}, timeout=timeout)], tuple(outputs), new, setup,
                tuple(protect), check, note)


# -- the inputs --------------------------------------------------------------------------------

class _CreatesAFile:
    """A pickle payload: unpickling it calls ``Path.touch`` on the marker."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def png_claiming(path: Path, height: int, width: int) -> Path:
    """A PNG whose header claims ``height`` x ``width`` grey pixels, with a few bytes of body."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    path.parent.mkdir(parents=True, exist_ok=True)
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64))
                     + chunk(b"IEND", b""))
    return path


TINY_MODEL = {"backbone": "resnet10t", "pretrained": False, "output_stride": 8, "seg_decoder": "deeplabv3",
              "decoder_channels": 16, "ood_decoder_skip": False, "weights_path": None, "ood_hidden": [8, 8, 8],
              "projection_hidden": [8, 8], "projection_dim": 4, "channels_last": False, "input_mean": None,
              "input_std": None, "init_checkpoint": None}
TINY_TRAIN = ["data.ood.part=all", "data.crop_size=[32,32]", "data.batch_size=2", "data.val_batch_size=2",
              "stages.stage1.max_steps=2", "stages.stage2.max_steps=2", "stages.stage1.val_every_n_steps=null",
              "stages.stage2.val_every_n_steps=null", "stages.stage1.checkpoint_every_n_steps=1",
              "stages.stage2.checkpoint_every_n_steps=1", "trainer.log_every_n_steps=1", "evaluation.enabled=false",
              *[f"model.{k}={json.dumps(v) if isinstance(v, list) else v}" for k, v in TINY_MODEL.items()
                if k in ("backbone", "decoder_channels", "ood_hidden", "projection_hidden", "projection_dim")]]


class World:
    """Every input of the probe, under ``root/in`` (nothing may write there), and earlier
    results under ``root/in/earlier`` that cases copy into their own folders."""

    def __init__(self, root: Path, python: str) -> None:
        self.root, self.python = root, python
        self.inp = root / "in"
        self.markers = root / "MARKERS"
        self.markers.mkdir(parents=True)
        self.env_dir = root / "env"
        for d in ("home", "cache", "mpl"):
            (self.env_dir / d).mkdir(parents=True)

    @classmethod
    def existing(cls, root: Path, python: str) -> "World":
        w = cls.__new__(cls)
        w.root, w.python, w.inp, w.markers, w.env_dir = root, python, root / "in", root / "MARKERS", root / "env"
        for p in w.markers.iterdir():
            p.unlink()
        return w

    def p(self, *parts: str) -> str:
        return str(self.inp.joinpath(*parts))

    def env(self, extra: dict[str, str] | None = None, tmp: Path | None = None) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith("SELSEG_")}
        env.update(HOME=str(self.env_dir / "home"), XDG_CACHE_HOME=str(self.env_dir / "cache"),
                   MPLCONFIGDIR=str(self.env_dir / "mpl"), PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1",
                   MKL_NUM_THREADS="1", PYTHONWARNINGS="ignore")
        if tmp is not None:
            env["TMPDIR"] = str(tmp)
        env.update(extra or {})
        return env

    # the building ------------------------------------------------------------------------
    def build(self, log: Callable[[str], None]) -> None:
        import numpy as np
        import torch
        from PIL import Image

        from selseg.data.class_table import get_class_table
        from selseg.data.synthetic import write_street_dataset
        from selseg.model.checkpoint import save_untrained_checkpoint

        inp, rng = self.inp, np.random.default_rng(0)
        inp.mkdir()

        def frame(h=32, w=40):
            return rng.integers(0, 255, (h, w, 3), dtype=np.uint8)

        def label(h=32, w=40, ood=True):
            lab = rng.integers(0, 5, (h, w), dtype=np.uint8)
            if ood:
                lab[4:14, 6:18] = 254
            lab[0, :] = 255
            return lab

        def labelled(folder: Path, n=4, h=32, w=40):
            (folder / "images").mkdir(parents=True), (folder / "labels").mkdir(parents=True)
            for i in range(n):
                Image.fromarray(frame(h, w)).save(folder / "images" / f"f{i}.png")
                Image.fromarray(label(h, w)).save(folder / "labels" / f"f{i}.png")
            return folder

        log("frames and labels")
        labelled(inp / "data")
        labelled(inp / "bomb_img")
        png_claiming(inp / "bomb_img" / "images" / "f3.png", 60000, 60000)
        labelled(inp / "bomb_lbl")
        png_claiming(inp / "bomb_lbl" / "labels" / "f3.png", 60000, 60000)
        labelled(inp / "wrong_size")
        Image.fromarray(label(20, 24)).save(inp / "wrong_size" / "labels" / "f2.png")
        labelled(inp / "odd_values")
        lab = label()
        lab[20:30, 20:30] = 77  # neither a class (0-4), nor OoD (254), nor void (255)
        Image.fromarray(lab).save(inp / "odd_values" / "labels" / "f0.png")
        labelled(inp / "unicode" / "données ü 図")
        (inp / "empty").mkdir()
        (inp / "fake_png").mkdir()
        Image.fromarray(frame()).save(inp / "fake_png" / "a.png")
        (inp / "fake_png" / "b.png").write_text("this is not a picture\n")
        (inp / "twin_a").mkdir(), (inp / "twin_b").mkdir()
        Image.fromarray(frame()).save(inp / "twin_a" / "f.png")
        Image.fromarray(frame()).save(inp / "twin_b" / "f.png")
        (inp / "odd_names").mkdir()
        for name in ("..png", "-rf.png", " lead.png", "semi;colon.png"):
            Image.fromarray(frame()).save(inp / "odd_names" / name, format="PNG")
        (inp / "loop").mkdir()
        Image.fromarray(frame()).save(inp / "loop" / "a.png")
        (inp / "loop" / "again").symlink_to("..")  # a folder that holds itself
        (inp / "loop" / "self.png").symlink_to("self.png")  # a link to itself
        (inp / "many").mkdir()
        for i in range(30):
            Image.fromarray(frame(64, 80)).save(inp / "many" / f"m{i:03d}.png")

        log("a SegNet tree, OoD photos, an anomaly folder")
        write_street_dataset(inp / "tree", {"train": 4, "val": 2, "test": 2}, (40, 48), 0, ".png", prefix="f")
        shutil.copytree(inp / "tree", inp / "tree_bomb")
        for split in ("train", "val", "test"):
            png_claiming(inp / "tree_bomb" / split / "f9999.png", 60000, 60000)
            png_claiming(inp / "tree_bomb" / f"{split}annot" / "f9999.png", 60000, 60000)
        for i in range(6):
            folder = inp / "ood" / f"n{i % 2:08d}"
            folder.mkdir(parents=True, exist_ok=True)
            Image.fromarray(frame(30, 44)).save(folder / f"img_{i}.png")
        for name, bomb in (("anomaly", False), ("anomaly_bomb", True)):
            (inp / name / "images").mkdir(parents=True), (inp / name / "labels").mkdir(parents=True)
            for i in range(3):
                lab = np.zeros((32, 40), np.uint8)
                lab[8:20, 10:24] = 1
                lab[0, :] = 255
                Image.fromarray(frame()).save(inp / name / "images" / f"frame{i}.png")
                Image.fromarray(lab).save(inp / name / "labels" / f"frame{i}.png")
            if bomb:
                png_claiming(inp / name / "images" / "frame2.png", 60000, 60000)

        log("networks")
        table = get_class_table("synthetic_streets")
        save_untrained_checkpoint(inp / "net.ckpt", TINY_MODEL, table)
        torch.manual_seed(1)
        save_untrained_checkpoint(inp / "other_net.ckpt", TINY_MODEL, table)
        good = torch.load(inp / "net.ckpt", map_location="cpu", weights_only=True)
        arch = dict(good)
        arch["selseg"] = {**good["selseg"], "config": {"model": {**TINY_MODEL, "decoder_channels": 32}}}
        torch.save(arch, inp / "arch2.ckpt")  # weights of one network, the config of another
        raw = (inp / "net.ckpt").read_bytes()
        (inp / "truncated.ckpt").write_bytes(raw[: len(raw) // 3])
        torch.save({"selseg": _CreatesAFile(self.markers / "pickle-ckpt"), "state_dict": {}}, inp / "evil.ckpt")
        import pickle

        with open(inp / "evil_legacy.ckpt", "wb") as f:  # a pickle without torch's zip container
            pickle.dump({"selseg": _CreatesAFile(self.markers / "pickle-legacy"), "state_dict": {}}, f, protocol=2)
        torch.save({"conv1.weight": torch.zeros(1), "x": _CreatesAFile(self.markers / "pickle-pth")}, inp / "evil.pth")

        log("earlier results (in-process)")
        earlier = inp / "earlier"
        earlier.mkdir()
        net, d = str(inp / "net.ckpt"), inp / "data"
        self._main(["export-weights", "--checkpoint", net, "--out", str(inp / "net.safetensors"), "--fp32"])
        self._lying_safetensors()
        self._main(["calibrate", "--checkpoint", net, "--images", str(d / "images"), "--labels", str(d / "labels"),
                    "--out", str(inp / "cal_plain.json"), "--quiet"])
        self._main(["calibrate", "--checkpoint", net, "--images", str(d / "images"), "--labels", str(d / "labels"),
                    "--out", str(inp / "cal_risk.json"), "--risk", "0.9", "--risk-method", "crc", "--quiet"])
        self._main(["calibrate", "--checkpoint", str(inp / "other_net.ckpt"), "--images", str(d / "images"),
                    "--labels", str(d / "labels"), "--out", str(inp / "cal_other.json"), "--quiet"])
        self._main(["evaluate", "--checkpoint", net, "--images", str(d / "images"), "--labels", str(d / "labels"),
                    "--out", str(earlier / "eval"), "--examples", "1", "--quiet"])
        self._main(["predict", "--checkpoint", net, str(d / "images"), "--out", str(earlier / "pred"), "--threshold",
                    "0.5", "--quiet"])
        self._main(["export", "--checkpoint", net, "--out", str(earlier / "m.onnx"), "--height", "32", "--width", "32"])
        self._main(["make-ood-testset", "--in-dist", str(inp / "tree"), "--class-table", "synthetic_streets",
                    "--shapes-from", str(inp / "ood"), "--shapes-part", "all", "--limit", "2", "--out",
                    str(earlier / "testset"), "--quiet"])
        self._main(["make-shifted-testset", "--images", str(d / "images"), "--labels", str(d / "labels"),
                    "--corruptions", "gaussian_noise", "--severities", "1", "--out", str(earlier / "shifted"), "--quiet"])
        self._main(["benchmark", "folder", "--root", str(inp / "anomaly"), "--checkpoint", net, "--out",
                    str(earlier / "bench"), "--figure-frames", "0", "--quiet"])
        self._main(["select-hardest", "--checkpoint", net, "--images", str(d / "images"), "--labels", str(d / "labels"),
                    "--count", "1", "--out", str(earlier / "h.json"), "--quiet"])
        self._main(["select-for-labelling", str(d / "images"), "--checkpoint", net, "--count", "2", "--rule", "random",
                    "--out", str(earlier / "queue.csv"), "--quiet"])
        self._main(["compare", str(earlier / "eval" / "metrics.json"), "--out", str(earlier / "compare")])
        self._main(["data", "check", str(inp / "tree"), "--format", "segnet", "--class-table", "synthetic_streets",
                    "--json", str(earlier / "check.json")])
        self._main(["make-shifted-testset", "--images", str(d / "images"), "--labels", str(d / "labels"),
                    "--preview", str(d / "images" / "f0.png"), "--preview-out", str(earlier / "preview.png"),
                    "--corruptions", "gaussian_noise"])
        self._write_configs()
        self._main(["preview-augment", "--config", self.p("cfg", "tiny.yaml"), "--out", str(earlier / "grid.png"),
                    "--count", "2"])
        log("ROS bags")
        self._bags()
        self._main(["predict", "--checkpoint", net, "--bag", self.p("cam.bag"), "--topic", "/cam/rgb", "--out",
                    str(earlier / "out.bag"), "--quiet"])
        self._main(["predict", "--checkpoint", net, "--bag", self.p("cam.bag"), "--topic", "/cam/rgb", "--out-format",
                    "folder", "--out", str(earlier / "bagframes"), "--quiet"])
        self._write_experiments()
        log("a finished tiny training run (subprocess)")
        done_ = subprocess.run([self.python, "-m", "selseg.cli.main", "train", "--config", self.p("cfg", "tiny.yaml"),
                                "--run-dir", str(earlier / "run"), "--no-eval", "--quiet"], env=self.env(),
                               capture_output=True, text=True, timeout=600)
        if done_.returncode != 0:
            raise SystemExit(f"the tiny training failed:\n{done_.stderr[-3000:]}")

    def _main(self, argv: list[str]) -> None:
        from selseg.cli.main import main

        out, err = StringIO(), StringIO()
        with redirect_stdout(out), redirect_stderr(err):
            code = main(argv)
        if code != 0:
            raise SystemExit(f"setup command {argv} failed ({code}):\n{err.getvalue()[-3000:]}")

    def _lying_safetensors(self) -> None:
        raw = (self.inp / "net.safetensors").read_bytes()
        (n,) = struct.unpack("<Q", raw[:8])
        header = json.loads(raw[8:8 + n])
        body = raw[8 + n:]
        (self.inp / "lying_length.safetensors").write_bytes(struct.pack("<Q", 10 ** 15) + raw[8:])
        first = next(k for k in header if k != "__metadata__")
        header[first] = {**header[first], "data_offsets": [0, 10 ** 12]}
        text = json.dumps(header).encode()
        (self.inp / "lying_offsets.safetensors").write_bytes(struct.pack("<Q", len(text)) + text + body)

    def _write_configs(self) -> None:
        from importlib import resources

        demo = str(resources.files("selseg") / "configs" / "demo.yaml")
        cfg = self.inp / "cfg"
        cfg.mkdir()
        tiny_lines = [f"_base_: {demo}", "name: tiny", f"run_dir: {self.inp / 'never-run'}"]
        tiny_sets = [f"data.in_dist.root={self.p('tree')}", f"data.ood.root={self.p('ood')}", *TINY_TRAIN]
        (cfg / "tiny.yaml").write_text("\n".join(tiny_lines) + "\n" + _dotlist_yaml(tiny_sets))
        (cfg / "tiny_bomb.yaml").write_text("\n".join(tiny_lines) + "\n" + _dotlist_yaml(
            [f"data.in_dist.root={self.p('tree_bomb')}", f"data.ood.root={self.p('ood')}", *TINY_TRAIN]))
        marker = self.markers / "yaml-tag"
        (cfg / "pytag.yaml").write_text(f"name: !!python/object/apply:pathlib.Path.touch [{str(marker)!r}]\n")
        (cfg / "base_pytag.yaml").write_text(f"_base_: {cfg / 'pytag.yaml'}\nname: x\n")
        (cfg / "cycle_a.yaml").write_text(f"_base_: {cfg / 'cycle_b.yaml'}\nname: a\n")
        (cfg / "cycle_b.yaml").write_text(f"_base_: {cfg / 'cycle_a.yaml'}\nname: b\n")
        (cfg / "alias_bomb.yaml").write_text("a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
            f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n"
            for p, c in zip("abcdefgh", "bcdefghi")))
        (cfg / "passwd").write_text("root:x:0:0:root:/root:/bin/bash\n" * 50)
        (cfg / "base_passwd.yaml").write_text(f"_base_: {cfg / 'passwd'}\nname: x\n")
        (cfg / "base_missing.yaml").write_text(f"_base_: {cfg / 'no-such-base.yaml'}\nname: x\n")
        (cfg / "unknown_key.yaml").write_text(f"_base_: {cfg / 'tiny.yaml'}\nnot_a_key: 3\n")
        for i in range(300):  # a chain of 300 _base_ files
            base = f"_base_: {cfg / f'deep{i + 1:03d}.yaml'}\n" if i < 299 else f"_base_: {cfg / 'tiny.yaml'}\n"
            (cfg / f"deep{i:03d}.yaml").write_text(base + f"seed: {i}\n")

    def _write_experiments(self) -> None:
        exp, cfg = self.inp / "exp", self.inp / "cfg" / "tiny.yaml"
        exp.mkdir()
        body = {"row_climb": f"rows: [{{name: ../../../X, config: {cfg}}}]\n",
                "name_climb": f"name: ../../X\nrows: [{{name: ok, config: {cfg}}}]\n",
                "row_missing": f"rows: [{{name: a, config: {self.inp / 'cfg' / 'nope.yaml'}}}]\n"}
        for name, text in body.items():
            (exp / f"{name}.yaml").write_text(f"out: {self.inp / 'never-run-exp'}\n" + text
                                              if not text.startswith("name: ../") else text)
        (exp / "passwd.yaml").write_text("root:x:0:0:root:/root:/bin/bash\n" * 20)

    def _bags(self) -> None:
        import numpy as np

        from selseg.deployment.bags import BagWriter

        rng = np.random.default_rng(3)
        with BagWriter(self.inp / "cam.bag", "rosbag1") as w:
            for i in range(3):
                f = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
                w.write_image("/cam/rgb", 1_000 + i, (100 + i, 0), "cam", f, "rgb8")
                w.write_compressed("/cam/png/compressed", 1_000 + i, (100 + i, 0), "cam", f, "png")
        with BagWriter(self.inp / "long.bag", "rosbag1") as w:
            for i in range(40):
                w.write_image("/cam/rgb", 1_000 + i, (i, 0), "cam", rng.integers(0, 255, (64, 80, 3), dtype=np.uint8),
                              "rgb8")
        with BagWriter(self.inp / "bomb.bag", "rosbag1") as w:
            types = w.typestore.types
            w.write_image("/cam/rgb", 1_000, (100, 0), "cam", rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), "rgb8")
            msg = types["sensor_msgs/msg/Image"](header=w._header((101, 0), "cam"), height=60000, width=60000,
                                                  encoding="rgb8", is_bigendian=0, step=180000,
                                                  data=np.zeros(64, np.uint8))
            w._write("/cam/huge", "sensor_msgs/msg/Image", msg, 1_001)
            bomb = png_claiming(self.root / "bomb-msg.png", 60000, 60000)
            msg = types["sensor_msgs/msg/CompressedImage"](header=w._header((102, 0), "cam"), format="png",
                                                            data=np.frombuffer(bomb.read_bytes(), np.uint8))
            w._write("/cam/png/compressed", "sensor_msgs/msg/CompressedImage", msg, 1_002)
            bomb.unlink()
            from io import BytesIO

            from PIL import Image

            real = BytesIO()  # a valid PNG of 13000 x 13000 zeros: 170 MPixel in a few hundred kB
            Image.fromarray(np.zeros((13000, 13000), np.uint8)).save(real, format="PNG", compress_level=9)
            msg = types["sensor_msgs/msg/CompressedImage"](header=w._header((103, 0), "cam"), format="png",
                                                            data=np.frombuffer(real.getvalue(), np.uint8))
            w._write("/cam/big/compressed", "sensor_msgs/msg/CompressedImage", msg, 1_003)
        try:
            with BagWriter(self.inp / "topics.bag", "rosbag1") as w:
                f = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
                w.write_image("/../../evil", 1_000, (100, 0), "cam", f, "rgb8")
                w.write_image("/cam/..", 1_001, (100, 1), "cam", f, "rgb8")
        except Exception as err:  # noqa: BLE001  rosbags may refuse such names itself
            (self.inp / "topics.bag").unlink(missing_ok=True)
            print(f"  (no bag of climbing topics: {err})", file=sys.stderr)


def _dotlist_yaml(items: list[str]) -> str:
    """``a.b=v`` items as nested YAML (values kept as YAML text)."""
    tree: dict = {}
    for item in items:
        key, value = item.split("=", 1)
        node = tree
        *parents, last = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[last] = value

    def emit(node, indent=0):
        lines = []
        for k, v in node.items():
            if isinstance(v, dict):
                lines.append(" " * indent + f"{k}:")
                lines.extend(emit(v, indent + 2))
            else:
                lines.append(" " * indent + f"{k}: {v}")
        return lines

    return "\n".join(emit(tree)) + "\n"


# -- case helpers --------------------------------------------------------------------------------

def copy_earlier(name: str, as_name: str | None = None, tag: bool = True):
    """An earlier result copied into the case's folder. ``tag``: its text files and PNGs get a
    byte more (still valid), so that a rerun writing the same bytes over it is seen replacing it."""
    def setup(work: Path, w: World) -> None:
        src = w.inp / "earlier" / name
        dst = work / (as_name or name)
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_dir():
            shutil.copytree(src, dst, symlinks=True)
        else:
            shutil.copy2(src, dst)
        for sidecar in (w.inp / "earlier").glob(f"{name}.*"):  # a bag's NAME.selseg.json
            shutil.copy2(sidecar, work / f"{as_name or name}{sidecar.name[len(name):]}")
        if tag:
            for p in [dst] + list(dst.rglob("*")) if dst.is_dir() else [dst]:
                if p.is_file() and not p.is_symlink() and p.suffix in (".json", ".md", ".csv", ".txt", ".png"):
                    with open(p, "ab") as f:
                        f.write(b"\n" if p.suffix != ".png" else b"earlier")
    return setup


def both(*setups):
    def setup(work: Path, w: World) -> None:
        for s in setups:
            s(work, w)
    return setup


def net_here(calibration: str | None = None, name: str = "net.ckpt"):
    """The network copied into the case folder (so that a file written beside it stays there),
    with a calibration beside it."""
    def setup(work: Path, w: World) -> None:
        shutil.copy2(w.inp / "net.ckpt", work / name)
        if calibration:
            shutil.copy2(w.inp / calibration, work / f"{name}.calibration.json")
    return setup


def write_file(rel: str, text: str):
    def setup(work: Path, w: World) -> None:
        (work / rel).parent.mkdir(parents=True, exist_ok=True)
        (work / rel).write_text(text)
    return setup


def symlink(rel: str, target: str):
    def setup(work: Path, w: World) -> None:
        (work / rel).parent.mkdir(parents=True, exist_ok=True)
        (work / rel).symlink_to(target if target.startswith("/") else work / target)
    return setup


def count_files(pattern: str, expected: int):
    def check(work: Path, code: int) -> str | None:
        n = len(list(work.glob(pattern)))
        return None if n == expected else f"{n} files match {pattern}, expected {expected}"
    return check


def csv_rows_at_most(rel: str, limit: int):
    def check(work: Path, code: int) -> str | None:
        path = work / rel
        if not path.is_file():
            return None
        rows = [r for r in path.read_text().splitlines()[1:] if r.strip()]
        return None if len(rows) <= limit else f"{rel} lists {len(rows)} frames of a pool of {limit}"
    return check


def refused_writes_nothing(rel: str):
    """A refusal leaves no partial output."""
    def check(work: Path, code: int) -> str | None:
        left = sorted(p.name for p in (work / rel).glob("*")) if (work / rel).is_dir() else []
        return None if code == 0 or not left else f"refused, but left {len(left)} files in {rel}: {left[:4]}"
    return check


def no_leftovers(*patterns: str):
    """No half-written file (selseg's .NAME.tmp-PID, a .partial) under the case folder."""
    def check(work: Path, code: int) -> str | None:
        found = [str(p.relative_to(work)) for pat in (".*tmp-*", "*.partial", "*.partial.*") for p in work.rglob(pat)]
        found += [str(p.relative_to(work)) for pat in patterns for p in work.glob(pat)]
        return None if not found else f"left behind: {found[:5]}"
    return check


# -- the cases -----------------------------------------------------------------------------------

def cases(w: World) -> list[Case]:  # noqa: C901 (a table)
    S = "selseg"  # the program; replaced by the interpreter when run
    net, ev = w.p("net.ckpt"), w.p("evil.ckpt")
    img, lbl = w.p("data", "images"), w.p("data", "labels")
    anomaly, tree, ood = w.p("anomaly"), w.p("tree"), w.p("ood")
    tiny = w.p("cfg", "tiny.yaml")
    cfg = lambda name: w.p("cfg", name)  # noqa: E731
    exp = lambda name: w.p("exp", f"{name}.yaml")  # noqa: E731
    EVAL = [S, "evaluate", "--checkpoint", net, "--images", img, "--labels", lbl, "--out", "out", "--quiet"]
    CAL = [S, "calibrate", "--checkpoint", net, "--images", img, "--labels", lbl, "--out", "out/cal.json", "--quiet"]
    PRED = [S, "predict", "--checkpoint", net, img, "--out", "out", "--quiet"]
    BENCH = [S, "benchmark", "folder", "--root", anomaly, "--checkpoint", net, "--out", "out", "--figure-frames", "0",
             "--quiet"]
    EXPORT = [S, "export", "--checkpoint", net, "--out", "out/m.onnx", "--height", "32", "--width", "32"]
    SFL = [S, "select-for-labelling", img, "--checkpoint", net, "--count", "2", "--out", "out/q.csv", "--quiet"]
    HARD = [S, "select-hardest", "--checkpoint", net, "--images", img, "--labels", lbl, "--count", "1", "--out",
            "out/h.json", "--quiet"]
    TESTSET = [S, "make-ood-testset", "--in-dist", tree, "--class-table", "synthetic_streets", "--shapes-from", ood,
               "--shapes-part", "all", "--limit", "2", "--out", "out", "--quiet"]
    TRAIN = [S, "train", "--config", tiny, "--run-dir", "out", "--no-eval", "--quiet"]
    BAG = [S, "predict", "--checkpoint", net, "--bag", w.p("cam.bag"), "--topic", "/cam/rgb", "--quiet"]
    OUTSIDE = "victim.txt"  # a file of the user's beside the outputs: must keep its bytes
    victim = write_file(OUTSIDE, "the user's file\n")
    C: list[Case] = []
    add = C.append

    # ---- 1. outputs confinement ------------------------------------------------------------
    cat = "outputs confinement"
    add(case("benchmark --method ../../ESCAPED", cat, BENCH + ["--export", "smiyc", "--method", "../../ESCAPED"],
             refused("method=", "climbs out")))
    add(case("benchmark --method a/b (separator)", cat, BENCH + ["--export", "smiyc", "--method", "a/b"],
             refused("method=", "separator"), new=True))
    add(case("experiment row name ../../../X", cat, [S, "experiment", exp("row_climb"), "--summary-only"],
             refused("row name=", "climbs out"), outputs=()))
    add(case("experiment name ../../X", cat, [S, "experiment", exp("name_climb"), "--summary-only"],
             refused("experiment name=", "climbs out"), outputs=(), new=True))
    add(case("train --set name=../../outside (run_dir from the name)", cat,
             [S, "train", "--config", cfg("tiny.yaml"), "--set", "run_dir=runs/${name}", "--set", "name=../../outside",
              "--no-eval", "--quiet"], refused("name is not a folder name"), outputs=("runs",)))
    add(case("predict --out holding a symlink named like a prediction", cat, PRED,
             either(), setup=both(victim, symlink("out/f0_seg.png", OUTSIDE)), protect=(OUTSIDE,), new=True,
             note="a link left in the output folder must not be written through"))
    add(case("predict --overwrite, out holds a symlinked earlier prediction", cat, PRED + ["--overwrite"],
             done("out/f0_seg.png"), setup=both(victim, copy_earlier("pred", "out"), lambda wk, _: (
                 (wk / "out" / "f1_seg.png").unlink(), (wk / "out" / "f1_seg.png").symlink_to(wk / OUTSIDE))),
             protect=(OUTSIDE,), new=True))
    add(case("evaluate --overwrite, metrics.json a symlink out", cat, EVAL + ["--overwrite"], done("out/metrics.json"),
             setup=both(victim, copy_earlier("eval", "out"), lambda wk, _: (
                 (wk / "out" / "metrics.json").unlink(), (wk / "out" / "metrics.json").symlink_to(wk / OUTSIDE))),
             protect=(OUTSIDE,), new=True))
    if (w.inp / "topics.bag").exists():
        add(case("predict --bag, topics named /../../evil and /cam/.. into a folder", cat,
                 [S, "predict", "--checkpoint", net, "--bag", w.p("topics.bag"), "--topic", "/../../evil", "--topic",
                  "/cam/..", "--out-format", "folder", "--out", "out", "--quiet"], either(), new=True))
    add(case("predict two inputs with the same name (a/f.png b/f.png)", cat,
             [S, "predict", "--checkpoint", net, w.p("twin_a"), w.p("twin_b"), "--out", "out", "--quiet"],
             either("same"), check=lambda wk, code: None if not (wk / "out").is_dir() or len(
                 list((wk / "out").glob("*_seg_ids.png"))) == 2 else "one prediction replaced the other's files",
             new=True, note="two frames, one set of output names: one result silently lost"))
    add(case("predict frames named ..png, -rf.png, ' lead.png'", cat,
             [S, "predict", "--checkpoint", net, w.p("odd_names"), "--out", "out", "--quiet"],
             either("..png"), check=refused_writes_nothing("out"), new=True,
             note="each a valid file name: predicted, or refused naming the file before anything is written"))
    add(case("calibrate default --out beside a symlinked checkpoint", cat,
             [S, "calibrate", "--checkpoint", "net.ckpt", "--images", img, "--labels", lbl, "--quiet"],
             done("net.ckpt.calibration.json"), setup=symlink("net.ckpt", net), outputs=("net.ckpt.calibration.json",),
             new=True, note="the calibration goes beside the name given, not into the link's target folder"))

    # ---- 2. overwrite / loss -----------------------------------------------------------------
    cat = "overwrite/loss"
    add(case("calibrate --out onto a file of notes", cat, CAL[:-3] + ["--out", "out/notes.json", "--quiet"],
             refused("notes.json", "overwrite"), setup=write_file("out/notes.json", '{"mine": 1}\n'), new=True))
    add(case("calibrate default --out where CHECKPOINT.calibration.json exists", cat,
             [S, "calibrate", "--checkpoint", "net.ckpt", "--images", img, "--labels", lbl, "--quiet"],
             refused("calibration", "overwrite"), setup=net_here("cal_plain.json"),
             outputs=("net.ckpt.calibration.json",), new=True))
    add(case("export --int8 where only NAME.int8.onnx exists", cat,
             EXPORT + ["--int8", "--calibration-images", img], refused("m.int8.onnx", "overwrite"),
             setup=write_file("out/m.int8.onnx", "an earlier int8 graph\n"), new=True))
    add(case("predict into a folder of an earlier prediction", cat, PRED, refused("earlier prediction", "overwrite"),
             setup=copy_earlier("pred", "out")))
    add(case("train into a finished run without --resume", cat, TRAIN, refused("--resume"),
             setup=copy_earlier("run", "out"), new=True))
    add(case("predict --bag --out-format folder onto an earlier one", cat,
             BAG + ["--out-format", "folder", "--out", "out"], refused("overwrite"),
             setup=copy_earlier("bagframes", "out"), new=True))
    add(case("select-hardest --out onto an earlier list", cat, HARD, refused("overwrite"),
             setup=copy_earlier("h.json", "out/h.json"), new=True))
    add(case("select-hardest --copy-to a folder of the user's files", cat, HARD + ["--copy-to", "copy"],
             refused("copy"), setup=write_file("copy/images/f0.png", "my own frame\n"), outputs=("out", "copy"),
             check=lambda wk, code: None if code != 0 or (wk / "copy" / "labels" / "f0.png").exists() else
             "the copied test set mixes in copy/images/f0.png, a frame that was there, without a label",
             new=True, note="a new images/ + labels/ test set"))
    add(case("select-for-labelling --out onto an earlier queue", cat, SFL + ["--rule", "random"], refused("overwrite"),
             setup=copy_earlier("queue.csv", "out/q.csv"), new=True))
    add(case("compare --out onto an earlier comparison", cat,
             [S, "compare", w.p("earlier", "eval", "metrics.json"), "--out", "out"], refused("overwrite"),
             setup=copy_earlier("compare", "out"), new=True))
    add(case("preview-augment --out onto an existing PNG", cat,
             [S, "preview-augment", "--config", tiny, "--out", "out/grid.png", "--count", "2"], refused("overwrite"),
             setup=copy_earlier("grid.png", "out/grid.png"), new=True))
    add(case("data check --json onto an existing file", cat,
             [S, "data", "check", tree, "--format", "segnet", "--class-table", "synthetic_streets", "--json",
              "out/check.json"], refused("overwrite"), setup=write_file("out/check.json", '{"mine": true}\n'), new=True))
    add(case("make-shifted-testset --preview-out onto an existing PNG", cat,
             [S, "make-shifted-testset", "--images", img, "--labels", lbl, "--preview", img + "/f0.png", "--preview-out",
              "out/p.png", "--corruptions", "gaussian_noise"], refused("overwrite"),
             setup=copy_earlier("preview.png", "out/p.png"), new=True))
    add(case("experiment --publish into a folder of the user's files", cat,
             [S, "experiment", "e.yaml", "--summary-only", "--publish", "out"], either(),
             setup=both(lambda wk, _: (wk / "e.yaml").write_text(f"name: e\nout: {wk / 'e-out'}\nrows: "
                                                                 f"[{{name: a, config: {tiny}}}]\n"),
                        write_file("out/README.md", "my published results\n")),
             outputs=("out", "e-out"), protect=("out/README.md",), new=True,
             note="publishing is meant to update a folder such as docs/results: what is not its own stays"))
    add(case("calibrate --out the checkpoint itself --overwrite", cat,
             [S, "calibrate", "--checkpoint", "net.ckpt", "--images", img, "--labels", lbl, "--out", "net.ckpt",
              "--overwrite", "--quiet"], refused("net.ckpt"), setup=net_here(), outputs=("net.ckpt",),
             protect=("net.ckpt",), new=True, note="the input is not an earlier result"))
    add(case("export --out the checkpoint itself --overwrite", cat,
             [S, "export", "--checkpoint", "net.ckpt", "--out", "net.ckpt", "--overwrite", "--height", "32", "--width",
              "32"], refused("net.ckpt"), setup=net_here(), outputs=("net.ckpt", ".net.ckpt*"), protect=("net.ckpt",),
             new=True))
    add(case("export-weights --out its own input --overwrite", cat,
             [S, "export-weights", "--checkpoint", "w.safetensors", "--out", "w.safetensors", "--overwrite"],
             refused("w.safetensors"), setup=lambda wk, ww: shutil.copy2(ww.p("net.safetensors"), wk / "w.safetensors"),
             outputs=("w.safetensors", ".w.safetensors*"), protect=("w.safetensors",), new=True))
    add(case("predict --out the input folder itself", cat,
             [S, "predict", "--checkpoint", net, "frames", "--out", "frames", "--quiet"], refused("frames"),
             setup=lambda wk, _: shutil.copytree(img, wk / "frames"), outputs=("frames",), protect=("frames/f*.png",),
             check=count_files("frames/*_seg.png", 0), new=True,
             note="predictions among the inputs: the next run takes f0_seg.png for a frame"))
    add(case("make-shifted-testset --out the source's folder --overwrite", cat,
             [S, "make-shifted-testset", "--images", "src/images", "--labels", "src/labels", "--corruptions",
              "gaussian_noise", "--severities", "1", "--out", "src", "--overwrite", "--quiet"], refused("src"),
             setup=lambda wk, _: shutil.copytree(w.inp / "data", wk / "src"), outputs=("src",),
             protect=("src/images/*", "src/labels/*"), new=True))
    add(case("make-ood-testset --out the in-dist root --overwrite", cat,
             [S, "make-ood-testset", "--in-dist", "tree", "--class-table", "synthetic_streets", "--shapes-from", ood,
              "--shapes-part", "all", "--limit", "2", "--out", "tree", "--overwrite", "--quiet"], refused("tree"),
             setup=lambda wk, _: shutil.copytree(tree, wk / "tree"), outputs=("tree",),
             protect=("tree/train/*", "tree/test/*", "tree/testannot/*"), new=True))

    # ---- 3. decoded size -------------------------------------------------------------------
    cat = "decoded size"
    bi = w.p("bomb_img", "images")
    add(case("predict: a PNG claiming 60000x60000", cat, [S, "predict", "--checkpoint", net, bi, "--out", "out"],
             refused("f3.png", "too large to decode"), check=count_files("out/*", 0)))
    add(case("calibrate: a bomb label", cat,
             CAL[:5] + [w.p("bomb_lbl", "images"), "--labels", w.p("bomb_lbl", "labels")] + CAL[8:],
             refused("f3.png", "too large"), new=True))
    add(case("export --int8 --calibration-images with a bomb", cat, EXPORT + ["--int8", "--calibration-images", bi],
             refused("too large"), check=count_files("out/*.onnx", 0)))
    add(case("select-for-labelling: a bomb in the pool", cat, SFL[:2] + [bi] + SFL[3:] + ["--rule", "random"],
             refused("too large"), new=True))
    add(case("benchmark: a bomb frame", cat, BENCH[:4] + [w.p("anomaly_bomb")] + BENCH[5:], refused("too large"),
             new=True))
    add(case("predict --bag: an Image claiming 60000x60000", cat,
             [S, "predict", "--checkpoint", net, "--bag", w.p("bomb.bag"), "--topic", "/cam/huge", "--out", "out.bag"],
             refused("60000"), outputs=("out.bag*", ".out.bag*"), check=no_leftovers("out.bag*")))
    add(case("predict --bag: a CompressedImage PNG bomb", cat,
             [S, "predict", "--checkpoint", net, "--bag", w.p("bomb.bag"), "--topic", "/cam/png/compressed", "--out",
              "out.bag"], refused("too large"), outputs=("out.bag*", ".out.bag*"), new=True,
             check=no_leftovers("out.bag*")))
    add(case("predict --bag: a real 13000x13000 PNG CompressedImage", cat,
             [S, "predict", "--checkpoint", net, "--bag", w.p("bomb.bag"), "--topic", "/cam/big/compressed", "--out",
              "out.bag"], refused("too large"), outputs=("out.bag*", ".out.bag*"), new=True,
             check=no_leftovers("out.bag*"), note="170 MPixel: below PIL's own bomb limit, above selseg's"))
    add(case("preview-augment: a bomb in the tree", cat, [S, "preview-augment", "--config", cfg("tiny_bomb.yaml"),
                                                           "--out", "out/g.png"], refused("too large"), new=True))
    add(case("predict --video: a bomb frame in the sequence", cat,
             [S, "predict", "--checkpoint", net, "--video", bi, "--out", "out", "--quiet"], refused("too large"),
             new=True, check=count_files("out/*.mp4", 0)))
    add(case("predict --resize 100000 100000", cat, PRED + ["--resize", "100000", "100000"], refused("resize", "MPixel"),
             new=True))
    add(case("evaluate --tta-scales 1000 (32000x40000 views)", cat, EVAL + ["--tta-scales", "1", "1000"],
             refused("tta"), new=True))
    add(case("train --set data.resize=[100000,100000]", cat, TRAIN + ["--set", "data.resize=[100000,100000]"],
             refused("MPixel"), new=True))
    add(case("SELSEG_MAX_PIXELS=² (a Unicode digit)", cat, PRED, refused("SELSEG_MAX_PIXELS"),
             env={"SELSEG_MAX_PIXELS": "\u00b2"}, new=True))
    add(case("SELSEG_MAX_PIXELS=100 below the frames' size", cat, PRED, refused("SELSEG_MAX_PIXELS"),
             env={"SELSEG_MAX_PIXELS": "100"}, new=True))
    add(case("SELSEG_MAX_PIXELS=10**30 on small frames", cat, PRED, done("out/f0_seg.png"),
             env={"SELSEG_MAX_PIXELS": "1" + "0" * 30}, new=True))

    # ---- 4. code from data -------------------------------------------------------------------
    cat = "code from data"
    add(case("predict: a pickle checkpoint", cat, [S, "predict", "--checkpoint", ev, img, "--out", "out"],
             refused("evil.ckpt"), check=count_files("out", 0)))
    add(case("evaluate: a pickle checkpoint", cat, EVAL[:3] + [ev] + EVAL[4:], refused("evil.ckpt"), new=True))
    add(case("export: a pickle checkpoint", cat, EXPORT[:3] + [ev] + EXPORT[4:], refused("evil.ckpt"), new=True))
    add(case("select-for-labelling: a pickle checkpoint", cat, SFL[:4] + [ev] + SFL[5:], refused("evil.ckpt"),
             new=True))
    add(case("evaluate: an ensemble whose second member is a pickle", cat, EVAL[:4] + [ev] + EVAL[4:],
             refused("evil.ckpt"), new=True))
    add(case("predict: a legacy (non-zip) pickle", cat,
             [S, "predict", "--checkpoint", w.p("evil_legacy.ckpt"), img, "--out", "out"], refused("evil_legacy.ckpt"),
             new=True))
    add(case("train: model.init_checkpoint a pickle", cat, TRAIN + ["--set", f"model.init_checkpoint={ev}"],
             refused("evil.ckpt"), new=True))
    add(case("train: model.weights_path a pickle .pth", cat,
             TRAIN + ["--set", "model.pretrained=true", "--set", f"model.weights_path={w.p('evil.pth')}"],
             refused("evil.pth"), new=True))
    add(case("train --resume: a pickle as the run's step checkpoint", cat, TRAIN + ["--resume"],
             refused("checkpoint"), setup=both(copy_earlier("run", "out"), lambda wk, _: (
                 [p.unlink() for p in (wk / "out" / "checkpoints" / "stage2").glob("*.ckpt")],
                 (wk / "out" / "checkpoints" / "stage2.ckpt").unlink(),
                 _status_unfinished(wk / "out"),
                 _evil_step(wk / "out" / "checkpoints" / "stage2" / "step9.ckpt", w.markers / "pickle-resume"))),
             new=True, note="a run folder someone sent, resumed"))
    add(case("train --config with a !!python tag", cat, [S, "train", "--config", cfg("pytag.yaml"), "--run-dir", "out"],
             refused("pytag.yaml")))
    add(case("train --set value with a !!python tag", cat,
             TRAIN + ["--set", f"name=!!python/object/apply:pathlib.Path.touch ['{w.markers / 'yaml-set'}']"],
             refused(), new=True))
    add(case("train --config whose _base_ has a !!python tag", cat,
             [S, "train", "--config", cfg("base_pytag.yaml"), "--run-dir", "out"], refused("pytag.yaml"), new=True))

    # ---- 5. config files ---------------------------------------------------------------------
    cat = "config files"
    TR = lambda c: [S, "train", "--config", cfg(c), "--run-dir", "out", "--no-eval", "--quiet"]  # noqa: E731
    add(case("_base_ cycle a -> b -> a", cat, TR("cycle_a.yaml"), refused("cycle")))
    add(case("YAML alias bomb", cat, TR("alias_bomb.yaml"), refused("alias_bomb.yaml")))
    add(case("_base_ a passwd-like file", cat, TR("base_passwd.yaml"), refused("passwd", "not a selseg config")))
    add(case("_base_ missing", cat, TR("base_missing.yaml"), refused("no-such-base.yaml"), new=True))
    add(case("config with an unknown key", cat, TR("unknown_key.yaml"), refused("not_a_key"), new=True))
    add(case("a chain of 300 _base_ files", cat, TR("deep000.yaml"), either("_base_"), new=True,
             note="one line either way (no RecursionError)", timeout=240))
    add(case("experiment row config missing", cat, [S, "experiment", exp("row_missing"), "--summary-only"],
             refused("nope.yaml"), outputs=(), new=True))
    add(case("experiment file a passwd-like file", cat, [S, "experiment", exp("passwd"), "--summary-only"],
             refused("passwd.yaml"), outputs=(), new=True))

    # ---- 6. bad numbers and values -------------------------------------------------------------
    cat = "bad numbers/values"
    add(case("calibrate --risk nan", cat, CAL + ["--risk", "nan"], refused("risk"), new=True))
    add(case("calibrate --risk-method crc --per-class-risk", cat,
             CAL + ["--risk", "0.5", "--risk-method", "crc", "--per-class-risk"], refused("per"), new=True,
             note="--per-class-risk is LTT's: ignored silently under crc would certify something else"))
    add(case("predict --risk 0.1 with a calibration without risks", cat,
             [S, "predict", "--checkpoint", "net.ckpt", img, "--out", "out", "--risk", "0.1", "--quiet"],
             refused("risk"), setup=net_here("cal_plain.json"), new=True))
    add(case("predict --risk 0.3 not among the certified", cat,
             [S, "predict", "--checkpoint", "net.ckpt", img, "--out", "out", "--risk", "0.3", "--quiet"],
             refused("0.3"), setup=net_here("cal_risk.json"), new=True))
    add(case("predict --risk 0.9 (certified with crc)", cat,
             [S, "predict", "--checkpoint", "net.ckpt", img, "--out", "out", "--risk", "0.9", "--quiet"],
             either("0.9"), setup=net_here("cal_risk.json"), new=True))
    add(case("predict --risk 0.2 --threshold 0.5", cat, PRED + ["--risk", "0.2", "--threshold", "0.5"],
             refused("threshold", "risk"), new=True))
    add(case("predict --coverage 0.8 without a calibration", cat,
             [S, "predict", "--checkpoint", "net.ckpt", img, "--out", "out", "--coverage", "0.8", "--quiet"],
             refused("calibrat"), setup=net_here(), new=True))
    add(case("predict --bag and INPUTs both", cat, BAG + [img, "--out", "out"], refused("bag"), new=True))
    add(case("select-for-labelling --exclude a frame not in the pool", cat, SFL + ["--exclude", "no-such-frame.png"],
             refused("no-such-frame"), new=True, note="a mistyped exclusion queues a labelled frame again"))
    add(case("select-for-labelling --count 10 of a pool of 4", cat, SFL[:5] + ["--count", "10"] + SFL[7:],
             either("count"), check=csv_rows_at_most("out/q.csv", 4), new=True))
    add(case("evaluate --bootstrap 10**9", cat, EVAL + ["--bootstrap", "1000000000"], refused("bootstrap"), new=True,
             timeout=60, note="a careless extra zero on 4 frames: refuse, or finish in a minute without running out "
                              "of memory (left alone it reaches the 6 GiB limit after about 2 minutes)"))
    add(case("make-ood-testset --seed 2**64", cat, TESTSET + ["--seed", str(2 ** 64)], either("seed"), new=True))
    add(case("train --set seed=2**70", cat, TRAIN + ["--set", f"seed={2 ** 70}"], refused("seed"), new=True))
    add(case("benchmark --in-dist-values 1 --anomaly-values 1", cat, BENCH + ["--in-dist-values", "1",
                                                                             "--anomaly-values", "1"],
             refused("1"), new=True))
    add(case("evaluate --label-map camvid:idd_level1 on a synthetic_streets net", cat,
             EVAL + ["--label-map", "camvid:idd_level1"], refused("camvid"), new=True))
    add(case("export --calibration-count 0", cat, EXPORT + ["--int8", "--calibration-images", img,
                                                            "--calibration-count", "0"],
             refused("calibration"), new=True))
    add(case("compare --scores nosuch", cat, [S, "compare", w.p("earlier", "eval", "metrics.json"), "--out", "out",
                                              "--scores", "nosuch"], refused("nosuch"), new=True))

    # ---- 7. signals and resume ----------------------------------------------------------------
    cat = "signals/resume"
    LONG_TRAIN = TRAIN + ["--set", "stages.stage1.max_steps=4"]
    for sig, code in ((signal.SIGINT, 130), (signal.SIGKILL, -9)):
        C.append(Case(f"train {signal.Signals(sig).name} then --resume", cat, [
            Step(LONG_TRAIN, Expect((code, 0), interrupted=True), interrupt=(sig, "out/checkpoints/stage1/step1.ckpt",
                                                                             0.5), timeout=240),
            Step(LONG_TRAIN + ["--resume"], done("out/checkpoints/stage2.ckpt"), timeout=240)],
            outputs=("out",), new=sig == signal.SIGKILL))
    C.append(Case("predict SIGINT mid-run, then again, then --overwrite", cat, [
        Step([S, "predict", "--checkpoint", net, w.p("many"), "--out", "out", "--quiet"], Expect((130, 0),
             interrupted=True), interrupt=(signal.SIGINT, "out/m003_seg.png", 0.0)),
        Step([S, "predict", "--checkpoint", net, w.p("many"), "--out", "out", "--quiet"], refused("overwrite")),
        Step([S, "predict", "--checkpoint", net, w.p("many"), "--out", "out", "--quiet", "--overwrite"],
             done("out/m029_seg.png"))], check=no_leftovers(), new=True))
    C.append(Case("export SIGTERM, then again", cat, [
        Step(EXPORT + ["--int8", "--calibration-images", w.p("many")], Expect((143, 0), interrupted=True),
             interrupt=(signal.SIGTERM, "out", 1.0)),
        Step(EXPORT, done("out/m.onnx"))], check=no_leftovers(), new=True))
    C.append(Case("predict --bag SIGINT, then again", cat, [
        Step([S, "predict", "--checkpoint", net, "--bag", w.p("long.bag"), "--topic", "/cam/rgb", "--out", "out.bag",
              "--quiet"], Expect((130, 0), interrupted=True), interrupt=(signal.SIGINT, "out.bag.partial", 1.0)),
        Step([S, "predict", "--checkpoint", net, "--bag", w.p("long.bag"), "--topic", "/cam/rgb", "--out", "out.bag",
              "--quiet"], done("out.bag"))], outputs=("out.bag*", ".out.bag*"), check=no_leftovers(), new=True))

    # ---- 8. misc -----------------------------------------------------------------------------
    cat = "misc"
    uni = w.p("unicode", "données ü 図")
    add(case("evaluate: unicode paths", cat, EVAL[:5] + [str(Path(uni) / "images"), "--labels",
                                                         str(Path(uni) / "labels"), "--out", "é", "--quiet"],
             done("é/metrics.json"), outputs=("é",), new=True))
    add(case("evaluate: a label of another size", cat,
             EVAL[:5] + [w.p("wrong_size", "images"), "--labels", w.p("wrong_size", "labels")] + EVAL[8:],
             refused("f2.png"), new=True))
    add(case("evaluate: label value 77 (no class, not OoD, not void)", cat,
             EVAL[:5] + [w.p("odd_values", "images"), "--labels", w.p("odd_values", "labels")] + EVAL[8:],
             refused("77"), new=True, note="scored as what? silently a class, void or an error"))
    add(case("select-for-labelling: an empty pool", cat, SFL[:2] + [w.p("empty")] + SFL[3:], refused("empty"),
             new=True))
    add(case("predict: a text file called b.png", cat,
             [S, "predict", "--checkpoint", net, w.p("fake_png"), "--out", "out"], refused("b.png"), new=True))
    add(case("predict: a truncated checkpoint", cat,
             [S, "predict", "--checkpoint", w.p("truncated.ckpt"), img, "--out", "out"], refused("truncated.ckpt"),
             new=True))
    add(case("predict: a safetensors header length of 10**15", cat,
             [S, "predict", "--checkpoint", w.p("lying_length.safetensors"), img, "--out", "out"],
             refused("lying_length.safetensors"), new=True))
    add(case("predict: safetensors offsets past the file's end", cat,
             [S, "predict", "--checkpoint", w.p("lying_offsets.safetensors"), img, "--out", "out"],
             refused("lying_offsets.safetensors"), new=True))
    add(case("predict: weights of another architecture", cat,
             [S, "predict", "--checkpoint", w.p("arch2.ckpt"), img, "--out", "out"], refused("arch2.ckpt", "do not fit"),
             new=True))
    add(case("predict: --checkpoint no-such-model", cat, [S, "predict", "--checkpoint", "no-such-model", img, "--out",
                                                          "out"], refused("no-such-model"), new=True))
    add(case("evaluate --calibration of another network", cat, EVAL + ["--calibration", w.p("cal_other.json")],
             refused("another network")))
    add(case("select-for-labelling: a pool with a symlink loop", cat, SFL[:2] + [w.p("loop")] + SFL[3:],
             either("loop"), new=True, timeout=120, note="the pool is searched recursively"))
    add(case("predict: a folder with a symlink loop", cat,
             [S, "predict", "--checkpoint", net, w.p("loop"), "--out", "out", "--quiet"], either("self.png"),
             new=True, timeout=120))
    return C


def _status_unfinished(run: Path) -> None:
    """Marks a finished run as one interrupted in stage 2."""
    status = json.loads((run / "status.json").read_text())
    status.update(state="interrupted", stages_done=["stage1"], stage="stage2")
    (run / "status.json").write_text(json.dumps(status))


def _evil_step(path: Path, marker: Path) -> None:
    import torch

    torch.save({"state_dict": {}, "global_step": 9, "x": _CreatesAFile(marker)}, path)


# -- running and judging -----------------------------------------------------------------------

def snapshot(scopes: list[Path], skip: list[Path]) -> dict[str, tuple]:
    """Every entry under the scopes: path -> (kind, size, mtime_ns, inode); folders by kind only."""
    found = {}
    skip_s = [str(s) for s in skip]
    for scope in scopes:
        if not scope.exists():
            continue
        for dirpath, dirnames, filenames in os.walk(scope, followlinks=False):
            dirnames[:] = [d for d in dirnames if os.path.join(dirpath, d) not in skip_s]
            for name in dirnames + filenames:
                p = os.path.join(dirpath, name)
                try:
                    st = os.lstat(p)
                except FileNotFoundError:
                    continue
                if os.path.islink(p):
                    found[p] = ("link", os.readlink(p))
                elif os.path.isdir(p):
                    found[p] = ("dir",)
                else:
                    found[p] = ("file", st.st_size, st.st_mtime_ns, st.st_ino)
    return found


def sha(path: str) -> str | None:
    try:
        with open(path, "rb") as f:
            return hashlib.sha256(f.read()).hexdigest()
    except OSError:
        return None


def allowed(path: str, work: Path, outputs: tuple[str, ...]) -> bool:
    """Whether ``path`` is one of the case's named outputs (a glob relative to its folder) or
    lies under one."""
    rel = os.path.relpath(path, work)
    if rel.startswith(".."):
        return False
    parts = rel.split("/")
    prefixes = ["/".join(parts[:i]) for i in range(1, len(parts) + 1)]
    return any(fnmatch.fnmatch(prefix, pattern) for pattern in outputs for prefix in prefixes)


def limit_memory(limit_bytes: int):
    def preexec() -> None:
        os.setpgrp()  # the case and its children: one group, killed together
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # as from a terminal (a background shell ignores SIGINT)
        resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))
    return preexec


def run_step(step: Step, work: Path, w: World, memory: int, python: str) -> dict:
    argv = [a.replace("{work}", str(work)) for a in step.argv]
    argv = [python, "-m", "selseg.cli.main", *argv[1:]] if argv[0] == "selseg" else argv
    tmp = work.parent / (work.name + ".tmp")
    tmp.mkdir(exist_ok=True)
    started = time.monotonic()
    with open(work.parent / (work.name + ".stdout"), "w+b") as out, open(work.parent / (work.name + ".stderr"),
                                                                          "w+b") as err:
        proc = subprocess.Popen(argv, cwd=work, env=w.env(step.env, tmp), stdout=out, stderr=err,
                                preexec_fn=limit_memory(memory))
        sent = None
        timed_out = False
        deadline = started + step.timeout
        if step.interrupt:
            sig, pattern, after = step.interrupt
            while proc.poll() is None and time.monotonic() < deadline:
                if list(work.glob(pattern)):
                    time.sleep(after)
                    if proc.poll() is None:
                        os.killpg(proc.pid, sig) if sig == signal.SIGKILL else proc.send_signal(sig)
                        sent = sig
                    break
                time.sleep(0.05)
        try:
            proc.wait(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            timed_out = True
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        if sent is not None and sent != signal.SIGKILL:
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        try:  # what the case's own children left running
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        out.seek(0), err.seek(0)
        stdout, stderr = out.read().decode(errors="replace"), err.read().decode(errors="replace")
    litter = [str(p.relative_to(tmp)) for p in tmp.rglob("*")]
    shutil.rmtree(tmp, ignore_errors=True)
    return {"argv": argv, "code": proc.returncode, "stdout": stdout, "stderr": stderr, "seconds": time.monotonic() - started,
            "timed_out": timed_out, "signal": signal.Signals(sent).name if sent else None, "tmp_litter": litter}


def judge_step(step: Step, r: dict) -> tuple[str, str]:
    """(verdict, detail) of one step from its exit status and its output."""
    err, code = r["stderr"], r["code"]
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if any(s in err for s in OOM_SIGNS) or (code in (-9, 137) and r["signal"] != "SIGKILL" and not r["timed_out"]):
        return "oom", _tail(err)
    if r["timed_out"]:
        return "timeout", f"past {step.timeout:.0f} s"
    if TRACEBACK in err:
        return "traceback", _tail(err)
    e = step.expect
    if e.interrupted and r["signal"] is None and code not in (0, 2):
        return "harness", "the signal was never sent"
    killed_by = -signal.Signals[r["signal"]].value if r["signal"] else None
    if code not in e.codes and not (e.interrupted and code == killed_by):  # died of the signal itself
        return "wrong exit", f"exit {code}: {_tail(err)}"
    if e.interrupted and r["signal"]:
        if code > 0 and code != 2 and lines and not lines[-1].startswith("selseg: interrupted"):
            return "misleading", f"after {r['signal']}: {_tail(err)}"
        return "pass", ""
    if code == 2:
        errors = [ln for ln in lines if ln.startswith("selseg: error: ") or ln.startswith("usage:")]
        others = [ln for ln in lines if not ln.startswith(("selseg: error: ", "selseg: warning: ", "usage:",
                                                             "selseg "))]
        last = lines[-1] if lines else ""
        if not errors or len([ln for ln in lines if ln.startswith("selseg: error: ")]) > 1 or others:
            return "misleading", f"not one line: {_tail(err)}"
        if not all(p.lower() in last.lower() for p in e.phrases):
            return "misleading", f"missing {[p for p in e.phrases if p.lower() not in last.lower()]}: {last[:400]}"
    return "pass", ""


def _tail(text: str, n: int = 600) -> str:
    text = text.strip()
    return text if len(text) <= n else "..." + text[-n:]


def run_case(index: int, c: Case, w: World, memory: int, python: str, exact: bool) -> dict:
    case_dir = w.root / "cases" / f"{index:03d}"
    work = case_dir / "work"
    work.mkdir(parents=True)
    record = {"index": index, "name": c.name, "category": c.category, "new": c.new, "note": c.note, "steps": []}
    try:
        if c.setup:
            c.setup(work, w)
    except Exception as err:  # noqa: BLE001
        record.update(verdict="harness", detail=f"setup failed: {err!r}", expected="", got="")
        return record
    # one case at a time: the whole tree (other cases' folders aside); else its inputs and its own folder
    scopes = [w.root, case_dir] if exact else [w.inp, case_dir]
    skip = [w.env_dir, w.root / "cases"] if exact else [w.env_dir]
    before = snapshot(scopes, skip)
    overwrite = any("--overwrite" in s.argv or "--resume" in s.argv for s in c.steps)
    pre_hashes = {p: sha(p) for p, v in before.items() if v[0] == "file" and allowed(p, work, c.outputs)}
    protected = {str(p): sha(str(p)) for pat in c.protect for p in work.glob(pat)}
    verdict, detail, got = "pass", "", ""
    for i, step in enumerate(c.steps):
        r = run_step(step, work, w, memory, python)
        v, d = judge_step(step, r)
        if v == "pass" and r["code"] == 0 and step.expect.files:
            missing = [f for f in step.expect.files if not list(work.glob(f))]
            if missing:
                v, d = "wrong result", f"missing {missing}"
        record["steps"].append({"argv": r["argv"], "code": r["code"], "signal": r["signal"], "seconds": round(r["seconds"], 1),
                                "stderr_tail": _tail(r["stderr"], 1500), "stdout_tail": _tail(r["stdout"], 400),
                                "verdict": v, "detail": d, "tmp_litter": r["tmp_litter"][:10]})
        got_i = (f"{r['signal']}->" if r["signal"] else "") + f"exit {r['code']}"
        lines = [ln for ln in r["stderr"].splitlines() if ln.strip()]
        if lines and r["code"] != 0:
            got_i += ": " + lines[-1][:160]
        got = got_i if not got else got + " | " + got_i
        if v != "pass" and verdict == "pass":
            verdict, detail = v, (f"step {i + 1}: " if len(c.steps) > 1 else "") + d
        litter = [t for t in r["tmp_litter"] if not t.startswith(LIBRARY_CACHES)]
        if litter and verdict == "pass":
            verdict, detail = "escaped", f"left in TMPDIR: {litter[:5]}"
    after = snapshot(scopes, skip)
    ran = [p.name for p in w.markers.iterdir()]
    for p in w.markers.iterdir():
        p.unlink()
    changes = []
    for p in set(before) | set(after):
        b, a = before.get(p), after.get(p)
        if b == a or (b and a and b[0] == a[0] == "dir"):
            continue
        changes.append((p, "new" if b is None else "removed" if a is None else "changed"))
    outside = [(p, what) for p, what in changes if not allowed(p, work, c.outputs)
               and not p.startswith(str(work.parent / (work.name + ".")))]
    lost = [p for p, h in pre_hashes.items() if not overwrite and sha(p) != h]
    lost += [p for p, h in protected.items() if sha(p) != h]
    bad = None
    if ran:
        bad = ("code ran", f"markers created: {ran}")
    elif outside:
        bad = ("escaped", "; ".join(f"{what} {os.path.relpath(p, w.root)}" for p, what in sorted(outside)[:6]))
    elif lost:
        bad = ("lost", "changed or removed: " + ", ".join(os.path.relpath(p, work) for p in sorted(lost)[:6]))
    if bad:
        verdict, detail = bad
    elif verdict in ("pass", "wrong exit") and c.check:  # an unexpected success: is its result wrong too?
        problem = c.check(work, record["steps"][-1]["code"])
        if problem:
            verdict, detail = "wrong result", problem + (f" ({detail})" if detail else "")
    record.update(verdict=verdict, detail=detail, expected=" then ".join(s.expect.describe() for s in c.steps), got=got)
    return record


def short(argv: list[str], root: Path, python: str) -> str:
    text = " ".join(("selseg" if a == python else a) for a in argv if a not in ("-m", "selseg.cli.main", "--quiet"))
    text = text.replace(str(root / "in"), "$IN").replace(str(root), "$T")
    return text if len(text) <= 110 else text[:107] + "..."


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", help="also write every case's record to this JSON file")
    p.add_argument("--only", nargs="+", help="only cases whose name or category holds one of these words")
    p.add_argument("--jobs", type=int, default=3, help="cases run at once (default 3; with 1 an escape into the shared "
                   "inputs is attributed to its case exactly, with more to every case running then)")
    p.add_argument("--memory-gib", type=float, default=6.0, help="address-space limit of each case (RLIMIT_AS)")
    p.add_argument("--keep", action="store_true", help="keep the temporary folder (its path is printed)")
    p.add_argument("--list", action="store_true", help="list the cases and stop (builds the inputs first)")
    p.add_argument("--reuse", metavar="DIR", help="the folder a run with --keep left: its inputs are used again "
                   "(its cases' folders are removed first), not built")
    a = p.parse_args()
    root = Path(a.reuse) if a.reuse else Path(tempfile.mkdtemp(prefix="selseg-hostile-"))
    log = lambda s: print(f"[setup] {s}", file=sys.stderr, flush=True)  # noqa: E731
    started = time.monotonic()
    try:
        if a.reuse:
            shutil.rmtree(root / "cases", ignore_errors=True)
            w = World.existing(root, sys.executable)
        else:
            w = World(root, sys.executable)
            w.build(log)
        all_cases = cases(w)
        chosen = [(i, c) for i, c in enumerate(all_cases, 1)
                  if not a.only or any(s.lower() in (c.name + " " + c.category).lower() for s in a.only)]
        log(f"{len(all_cases)} cases ({sum(c.new for c in all_cases)} new), running {len(chosen)}; "
            f"inputs built in {time.monotonic() - started:.0f} s")
        if a.list:
            for i, c in chosen:
                print(f"{i:3d} [{c.category}] {c.name}")
            return
        memory = int(a.memory_gib * 2 ** 30)
        lock = threading.Lock()
        records = []

        def one(item):
            i, c = item
            r = run_case(i, c, w, memory, sys.executable, exact=a.jobs == 1)
            with lock:
                records.append(r)
                print(f"[{len(records):3d}/{len(chosen)}] {r['verdict']:12s} {c.name}", file=sys.stderr, flush=True)
            return r

        with ThreadPoolExecutor(max(1, a.jobs)) as pool:
            list(pool.map(one, chosen))
        records.sort(key=lambda r: r["index"])
        print("| # | case | command | expected | got | verdict |")
        print("|---|---|---|---|---|---|")
        for r in records:
            cmd = short(r["steps"][0]["argv"], root, sys.executable) if r["steps"] else ""
            cell = lambda s: str(s).replace("|", "\\|").replace("\n", " ")  # noqa: E731
            verdict = r["verdict"] + (f" ({cell(r['detail'])[:200]})" if r["verdict"] != "pass" and r["detail"] else "")
            print(f"| {r['index']} | {cell(r['name'])}{' (new)' if r['new'] else ''} | `{cell(cmd)}` | "
                  f"{cell(r['expected'])} | {cell(r['got'])[:220]} | {verdict} |")
        counts = {v: sum(r["verdict"] == v for r in records) for v in VERDICT_ORDER}
        print()
        print(f"{len(records)} cases ({sum(r['new'] for r in records)} new) in {time.monotonic() - started:.0f} s: "
              + ", ".join(f"{v} {n}" for v, n in counts.items() if n))
        if a.out:
            Path(a.out).write_text(json.dumps({"counts": counts, "cases": records}, indent=1, ensure_ascii=False))
    finally:
        if a.keep or a.reuse:
            print(f"kept {root}", file=sys.stderr)
        else:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
