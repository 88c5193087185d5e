"""What a careless or hostile user broke before (issue 50), each now one line in our words or the
right result: results replaced only whole, copied run folders that resume, calibrations bound to
their network, configs that are not configs, labels without images."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from selseg.errors import ArgumentError
from tests.fakedata import png_claiming

LEGACY = Path(__file__).parent / "fixtures" / "legacy_v1" / "stage2.ckpt"


def _labelled_folder(root: Path, n: int = 2, size=(40, 48)) -> tuple[Path, Path]:
    rng = np.random.default_rng(0)
    images, labels = root / "images", root / "labels"
    images.mkdir(parents=True), labels.mkdir(parents=True)
    for i in range(n):
        Image.fromarray(rng.integers(0, 255, (*size, 3), dtype=np.uint8)).save(images / f"f{i}.png")
        label = rng.integers(0, 5, size, dtype=np.uint8)
        label[5:15, 5:15] = 254  # OoD
        Image.fromarray(label).save(labels / f"f{i}.png")
    return images, labels


def test_an_evaluation_is_replaced_whole_only_with_overwrite(tmp_path):
    from selseg.api import evaluate_checkpoint

    images, labels = _labelled_folder(tmp_path / "data")
    out = tmp_path / "eval"
    evaluate_checkpoint(LEGACY, images=images, labels=labels, out=out, examples=1)
    assert (out / "examples_worst.png").is_file()
    before = (out / "metrics.json").read_text()
    with pytest.raises(ArgumentError, match="metrics.json and 2 more of its files hold an earlier evaluation"):
        evaluate_checkpoint(LEGACY, images=images, labels=labels, out=out)
    assert (out / "metrics.json").read_text() == before
    evaluate_checkpoint(LEGACY, images=images, labels=labels, out=out, overwrite=True)  # no examples this time
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]  # the old figures went with the old result


def test_a_prediction_into_a_used_folder_is_refused_and_replaced_whole_with_overwrite(tmp_path):
    from selseg.api import predict

    images, _ = _labelled_folder(tmp_path / "data", n=2)
    out = tmp_path / "pred"
    predict(LEGACY, [images], out=out)
    (images / "f1.png").unlink()
    with pytest.raises(ArgumentError, match="hold an earlier prediction; pass overwrite"):
        predict(LEGACY, [images], out=out)
    (out / "my_notes.txt").write_text("mine")
    predict(LEGACY, [images], out=out, overwrite=True)
    record = json.loads((out / "predict.json").read_text())
    assert [o["name"] for o in record["outputs"]] == ["f0"]
    assert sorted(p.name for p in out.iterdir() if p.name.startswith("f1")) == []  # no old frame mixed in
    assert (out / "my_notes.txt").read_text() == "mine"  # what is not a prediction stays


def test_a_calibration_made_for_another_network_is_refused(tmp_path):
    import torch

    from selseg.api import calibrate, evaluate_checkpoint
    from selseg.model.checkpoint import read_checkpoint

    images, labels = _labelled_folder(tmp_path / "data")
    cal = calibrate(LEGACY, images=images, labels=labels, out=tmp_path / "cal.json")
    assert len(cal.network_sha256) == 64
    other = read_checkpoint(LEGACY)
    key = next(k for k, v in other["state_dict"].items() if v.is_floating_point() and v.numel() > 1)
    other["state_dict"][key] = other["state_dict"][key] + 0.01
    torch.save(other, tmp_path / "other.ckpt")
    with pytest.raises(ArgumentError, match="it was made for another network"):
        evaluate_checkpoint(tmp_path / "other.ckpt", images=images, labels=labels, calibration=cal.path)
    result = evaluate_checkpoint(LEGACY, images=images, labels=labels, calibration=cal.path)  # its own network
    assert result.manifest["calibration"] == str(cal.path)


def test_the_fp32_weights_file_of_a_checkpoint_keeps_its_calibration(tmp_path):
    from selseg.api import calibrate, evaluate_checkpoint
    from selseg.api.zoo import export_weights

    images, labels = _labelled_folder(tmp_path / "data")
    cal = calibrate(LEGACY, images=images, labels=labels, out=tmp_path / "cal.json")
    weights, _ = export_weights(LEGACY, tmp_path / "net.safetensors", half=False)
    evaluate_checkpoint(weights, images=images, labels=labels, calibration=cal.path)  # same weights: accepted


def test_a_copied_run_folder_resumes_where_it_lies(tmp_path):
    from selseg.config import load_config
    from selseg.training.run_folder import RunFolder

    config = Path(__file__).parents[1] / "configs" / "camvid" / "oodcon_cutmix.yaml"
    first = RunFolder(tmp_path / "first")
    first.start(load_config(config, [f"run_dir={first.path}"]), resume=False)
    shutil.copytree(first.path, tmp_path / "copy")
    copy = RunFolder(tmp_path / "copy")
    copy.start(load_config(config, [f"run_dir={copy.path}"]), resume=True)  # was: "config differs at run_dir"
    assert load_config(copy.config_path).run_dir == str(copy.path)
    with pytest.raises(Exception, match="config differs .* at \\['seed'\\]"):
        copy.start(load_config(config, [f"run_dir={copy.path}", "seed=5"]), resume=True)


def test_a_base_that_is_not_a_config_is_named_without_printing_it(tmp_path):
    from selseg.config import ConfigError, load_config

    foreign = tmp_path / "passwd"
    foreign.write_text("root:x:0:0:root:/root:/bin/bash\n" * 50)
    config = tmp_path / "c.yaml"
    config.write_text(f"_base_: {foreign}\nname: x\n")
    with pytest.raises(ConfigError) as err:
        load_config(config)
    message = str(err.value)
    assert message.startswith(f"{foreign}: not a selseg config") and f"named by the _base_ of {config}" in message
    assert len(message) < 400 and message.count("root:x") <= 2  # 40 characters of it at most, once


def test_a_large_yaml_without_aliases_is_called_large_not_an_alias_bomb(tmp_path):
    from selseg.config import ConfigError, load_config

    big = tmp_path / "big.yaml"
    big.write_text("name: x\n" + "".join(f"k{i}: {i}\n" for i in range(30000)))
    with pytest.raises(ConfigError, match="too large for a config file") as err:
        load_config(big)
    assert "alias" not in str(err.value)
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
        f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n" for p, c in zip("abcd", "bcde")))
    with pytest.raises(ConfigError, match="not valid YAML .*expansion"):
        load_config(bomb)


def test_a_benchmark_label_without_its_image_is_named(tmp_path):
    from selseg.data.anomaly_benchmarks import suite_named
    from selseg.data.errors import DatasetError

    images, labels = _labelled_folder(tmp_path / "bm")
    Image.fromarray(np.zeros((40, 48), np.uint8)).save(labels / "lonely.png")
    with pytest.raises(DatasetError, match=r"lonely.png: a label without its image"):
        suite_named("folder").find_frames(tmp_path / "bm")


def test_a_benchmark_whose_labels_are_all_void_is_one_line_not_a_traceback(tmp_path):
    from selseg.api.benchmark import run_benchmark

    images, labels = _labelled_folder(tmp_path / "bm")
    for p in labels.iterdir():
        Image.fromarray(np.full((40, 48), 255, np.uint8)).save(p)
    with pytest.raises(ArgumentError, match="none of its 2 labelled frames has a scored pixel"):
        run_benchmark("folder", tmp_path / "bm", LEGACY)


def test_a_failed_int8_export_leaves_no_graph(tmp_path):
    from selseg.api.export import export_onnx
    from selseg.data.errors import DatasetError

    frames = tmp_path / "frames"
    frames.mkdir()
    png_claiming(frames / "bomb.png", 60000, 60000)
    with pytest.raises(DatasetError, match="too large to decode"):
        export_onnx(LEGACY, out=tmp_path / "net.onnx", height=32, width=32, int8=True, calibration_images=frames)
    assert not any(tmp_path.glob("net*.onnx"))


def test_a_benchmark_script_given_a_file_that_is_not_a_graph_says_so_in_one_line(tmp_path):
    import subprocess
    import sys

    notes = tmp_path / "notes.onnx"
    notes.write_text("my notes")
    script = Path(__file__).parents[1] / "benchmarks" / "deployed_paths.py"
    done = subprocess.run([sys.executable, str(script), "--paths", f"x={notes}", "--sizes", "40x48", "--threads", "1",
                           "--repeats", "1"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert f"deployed_paths.py: error: {notes}: not a readable ONNX graph" in done.stderr


def test_a_benchmark_into_a_used_folder_is_refused_and_replaced_whole_with_overwrite(tmp_path):
    from selseg.api.benchmark import run_benchmark

    root = tmp_path / "bm"
    images, labels = _labelled_folder(root)
    for p in labels.iterdir():  # the folder suite's values: 0 in-distribution, 1 anomaly
        label = np.zeros((40, 48), np.uint8)
        label[5:15, 5:15] = 1
        Image.fromarray(label).save(p)
    out = tmp_path / "out"
    run_benchmark("folder", root, LEGACY, out=out, export="smiyc", figure_frames=0)
    assert (out / "anomaly_p" / "selseg").is_dir()
    with pytest.raises(ArgumentError, match="benchmark.json and .* hold an earlier benchmark; pass overwrite"):
        run_benchmark("folder", root, LEGACY, out=out, figure_frames=0)
    run_benchmark("folder", root, LEGACY, out=out, figure_frames=0, overwrite=True)  # no export this time
    assert not (out / "anomaly_p").exists() and (out / "benchmark.json").is_file()


def test_a_test_set_written_over_its_own_source_is_refused_even_with_overwrite(tmp_path):
    from selseg.api.testsets import make_ood_testset, make_shifted_testset
    from selseg.data.object_sources import ShapeSource
    from tests.fakedata import write_segnet_tree

    tree = write_segnet_tree(tmp_path / "tree", {"train": 1, "val": 1, "test": 2})
    before = sorted(p.relative_to(tree) for p in tree.rglob("*"))
    with pytest.raises(ArgumentError, match="holds the input .*delete the input"):
        make_shifted_testset(in_dist=tree, format="segnet", class_table="synthetic_streets", split="test", out=tree,
                             overwrite=True, copies=1)
    with pytest.raises(ArgumentError, match="holds the input .*delete the input"):
        make_shifted_testset(images=tree / "test", labels=tree / "testannot", out=tree, overwrite=True, copies=1)
    with pytest.raises(ArgumentError, match="holds the input .*delete the input"):
        make_ood_testset(tree, out=tree, class_table="synthetic_streets", shapes=ShapeSource(), overwrite=True)
    assert sorted(p.relative_to(tree) for p in tree.rglob("*")) == before


def test_a_pixel_limit_of_other_digits_is_one_line(monkeypatch):
    from selseg.limits import LIMIT_VARIABLE, max_pixels

    monkeypatch.setenv(LIMIT_VARIABLE, "\u00b2")  # a superscript two: str.isdigit() says yes, int() says no
    with pytest.raises(ArgumentError, match="whole number of pixels"):
        max_pixels()


def test_a_config_frame_size_above_the_pixel_limit_is_one_line_naming_the_key():
    from selseg.config import ConfigError, load_config

    config = Path(__file__).parents[1] / "configs" / "camvid" / "oodcon_cutmix.yaml"
    with pytest.raises(ConfigError, match=r"data.resize \[100000, 100000\] is 10000000000 pixels, above the limit"):
        load_config(config, ["data.resize=[100000,100000]"])
    load_config(config, ["data.resize=[360,480]"])  # a real size still loads
