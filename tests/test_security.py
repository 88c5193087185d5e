"""Every line of docs/security.md, proved: files other people made run no code, names taken from
inputs write nowhere but under the output folder, a frame's size is checked before it is
decoded, and an earlier result is replaced only when asked."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from selseg.errors import ArgumentError, CheckpointError
from tests.fakedata import png_claiming

LEGACY = Path(__file__).parent / "fixtures" / "legacy_v1" / "stage2.ckpt"


class _CreatesAFile:
    """A pickle payload: unpickling it calls ``Path.touch`` on the marker."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


# -- checkpoints and weights: no code from data ------------------------------------------------

def test_a_checkpoint_whose_loading_would_create_a_file_is_refused_and_creates_none(tmp_path):
    from selseg.model.checkpoint import load_checkpoint

    marker = tmp_path / "created-by-the-pickle"
    path = tmp_path / "evil.ckpt"
    torch.save({"selseg": _CreatesAFile(marker), "state_dict": {}}, path)
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(path)
    assert not marker.exists()
    assert str(err.value).startswith(f"{path}: ") and "weights_only=False" not in str(err.value)


def test_a_malicious_checkpoint_given_to_a_command_runs_nothing(tmp_path, capsys):
    from selseg.cli.main import main

    marker = tmp_path / "created-by-the-pickle"
    path = tmp_path / "evil.ckpt"
    torch.save({"selseg": _CreatesAFile(marker), "state_dict": {}}, path)
    frames = tmp_path / "frames"
    frames.mkdir()
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(frames / "a.png")
    assert main(["predict", "--checkpoint", str(path), str(frames), "--out", str(tmp_path / "out")]) == 2
    assert not marker.exists() and not (tmp_path / "out").exists()
    assert "weights_only=False" not in capsys.readouterr().err


def test_a_pretrained_weights_file_with_code_is_refused_without_torchs_advice(tmp_path):
    from selseg.model.pretrained_weights import PretrainedWeightsUnavailable, _read

    marker = tmp_path / "created-by-the-pickle"
    path = tmp_path / "weights.pth"
    torch.save({"conv.weight": torch.zeros(1), "x": _CreatesAFile(marker)}, path)
    with pytest.raises(PretrainedWeightsUnavailable) as err:
        _read(path)
    assert not marker.exists()
    assert "holds Python objects" in str(err.value) and "weights_only=False" not in str(err.value)


def test_a_shipped_weights_file_holds_no_pickle(tmp_path):
    """safetensors: a header of JSON and raw tensors; reading it runs no code."""
    from selseg.api.zoo import export_weights
    from selseg.model.checkpoint import read_weights_file

    out, _ = export_weights(LEGACY, tmp_path / "net.safetensors")
    raw = out.read_bytes()
    assert b"\x80\x02" not in raw[:64] and b"\x80\x04" not in raw[:64]  # no pickle protocol opcodes in front
    (header_len,) = struct.unpack("<Q", raw[:8])
    import json

    assert isinstance(json.loads(raw[8:8 + header_len]), dict)
    checkpoint = read_weights_file(out)
    assert checkpoint["state_dict"] and "class_table" in checkpoint["selseg"]


# -- configs: safe YAML ------------------------------------------------------------------------

@pytest.mark.parametrize("tag", ["!!python/object/apply:pathlib.Path.touch", "!!python/name:os.system"])
def test_yaml_python_tags_are_refused_in_configs_and_experiment_files(tmp_path, tag):
    from selseg.config import ConfigError, load_config
    from selseg.experiment.spec import load_experiment

    marker = tmp_path / "created-by-the-yaml"
    for name, loader in (("config.yaml", load_config), ("experiment.yaml", load_experiment)):
        path = tmp_path / name
        path.write_text(f"name: {tag} [{str(marker)!r}]\n")
        with pytest.raises(ConfigError) as err:
            loader(path)
        assert str(path) in str(err.value)
    assert not marker.exists()


# -- names that become output paths ------------------------------------------------------------

CLIMBING = ["../ESCAPED", "../../ESCAPED", "/tmp/ESCAPED", "a/../../b", "..", ".", "", "a\0b", "C:\\x"]


@pytest.mark.parametrize("name", CLIMBING)
def test_a_name_that_climbs_out_is_refused_naming_the_option(name):
    from selseg.output_names import check_name, check_relative

    with pytest.raises(ArgumentError, match=r"^method="):
        check_name(name, "method")
    if name not in ("a\0b",) and "/" not in name and "\\" not in name and name not in ("..", ".", ""):
        return
    with pytest.raises(ArgumentError, match=r"^frame name="):
        check_relative(name, "frame name")


def test_names_that_stay_inside_are_kept(tmp_path):
    from selseg.output_names import check_name, confined_path

    assert check_name("selseg-v2_final.1", "method") == "selseg-v2_final.1"
    assert confined_path(tmp_path, "city/frame_0001.hdf5", "frame name") == tmp_path / "city" / "frame_0001.hdf5"


def test_a_symlink_inside_the_output_folder_that_leads_out_is_refused(tmp_path):
    from selseg.evaluation.submission_files import write_smiyc

    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    out.mkdir(), elsewhere.mkdir()
    (out / "anomaly_p").symlink_to(elsewhere)
    with pytest.raises(ArgumentError, match="leads out of"):
        write_smiyc(out, "selseg", "ObstacleTrack-all", "frame", np.zeros((4, 4), np.float32))
    assert not any(elsewhere.rglob("*"))


def test_benchmark_method_that_climbs_out_is_refused_before_any_work(tmp_path):
    from selseg.api.benchmark import run_benchmark

    out = tmp_path / "out" / "bm1"
    for method in ("../../ESCAPED", str(tmp_path / "ESCAPED")):
        with pytest.raises(ArgumentError, match="^method="):
            run_benchmark("folder", tmp_path / "no-such-root", LEGACY, out=out, export="smiyc", method=method)
    assert not (tmp_path / "out").exists() and not (tmp_path / "ESCAPED").exists()


def test_experiment_row_test_set_and_task_names_that_climb_out_are_refused(tmp_path):
    from selseg.config import ConfigError
    from selseg.experiment.spec import load_experiment

    config = Path(__file__).parents[1] / "configs" / "camvid" / "oodcon_cutmix.yaml"
    for body in (f"rows: [{{name: ../../../X, config: {config}}}]\n",
                 f"rows: [{{name: ok, config: {config}}}]\ntest_sets: {{'../up': {{images: a, labels: b}}}}\n",
                 f"rows: [{{name: ok, config: {config}}}]\ntasks: {{'/abs': {{kind: ood, test: t, calibrate: t}}}}\n"):
        path = tmp_path / "experiment.yaml"
        path.write_text(body)
        with pytest.raises(ConfigError, match="name=.* (climbs out|is an absolute path)"):
            load_experiment(path)


def test_an_experiment_task_missing_a_mandatory_key_is_one_line(tmp_path):
    from selseg.config import ConfigError
    from selseg.experiment.spec import load_experiment

    config = Path(__file__).parents[1] / "configs" / "camvid" / "oodcon_cutmix.yaml"
    path = tmp_path / "experiment.yaml"
    path.write_text(f"rows: [{{name: ok, config: {config}}}]\ntasks: {{t: {{kind: ood, test: t}}}}\n")
    with pytest.raises(ConfigError, match=r"tasks.t.calibrate is missing or invalid"):
        load_experiment(path)


def test_a_run_name_that_climbs_out_of_runs_is_refused():
    from selseg.config import ConfigError, load_config

    config = Path(__file__).parents[1] / "configs" / "camvid" / "oodcon_cutmix.yaml"
    with pytest.raises(ConfigError, match="name is not a folder name"):
        load_config(config, ["name=../../outside"])


# -- decoded size ------------------------------------------------------------------------------

def test_a_decompression_bomb_is_refused_from_its_header_naming_the_file(tmp_path):
    from selseg.data.errors import DatasetError
    from selseg.data.image_io import image_size, read_label, read_rgb

    bomb = png_claiming(tmp_path / "bomb.png", 60000, 60000)
    for read in (read_rgb, read_label, image_size):
        with pytest.raises(DatasetError, match=rf"^{bomb}: too large to decode"):
            read(bomb)


def test_a_frame_above_the_limit_is_refused_before_decoding_and_the_limit_can_be_raised(tmp_path, monkeypatch):
    from selseg.data.errors import DatasetError
    from selseg.data.image_io import read_rgb

    frame = tmp_path / "big.png"
    Image.fromarray(np.zeros((120, 100, 3), np.uint8)).save(frame)
    monkeypatch.setenv("SELSEG_MAX_PIXELS", str(120 * 100 - 1))
    with pytest.raises(DatasetError, match=r"120x100 is 0.0 MPixel, above .* SELSEG_MAX_PIXELS"):
        read_rgb(frame)
    monkeypatch.setenv("SELSEG_MAX_PIXELS", str(120 * 100))
    assert read_rgb(frame).shape == (120, 100, 3)


def test_predict_refuses_a_bomb_before_writing_anything(tmp_path):
    from selseg.api import predict
    from selseg.data.errors import DatasetError

    frames = tmp_path / "frames"
    frames.mkdir()
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(frames / "a.png")
    png_claiming(frames / "b.png", 13000, 13000)
    with pytest.raises(DatasetError, match="b.png: too large to decode: 13000x13000"):
        predict(LEGACY, [frames], out=tmp_path / "out")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


# -- nothing replaced without being asked --------------------------------------------------------

def test_an_export_onto_an_existing_file_is_refused_without_overwrite(tmp_path):
    from selseg.api.export import export_onnx

    notes = tmp_path / "notes.onnx"
    notes.write_text("my notes")
    with pytest.raises(ArgumentError, match="notes.onnx exists; pass overwrite"):
        export_onnx(LEGACY, out=notes, height=32, width=32)
    assert notes.read_text() == "my notes"


def test_a_calibration_onto_an_existing_file_is_refused_without_overwrite(tmp_path):
    from selseg.api import calibrate

    earlier = tmp_path / "cal.json"
    earlier.write_text("{}")
    with pytest.raises(ArgumentError, match="holds an earlier calibration; pass overwrite"):
        calibrate(LEGACY, images=tmp_path, labels=tmp_path, out=earlier)
    assert earlier.read_text() == "{}"


def test_training_into_a_folder_of_other_files_is_refused(tmp_path):
    from selseg.api import train
    from selseg.training.run_folder import RunFolderError

    folder = tmp_path / "predictions"
    folder.mkdir()
    (folder / "frame_seg.png").write_bytes(b"x")
    config = Path(__file__).parents[1] / "configs" / "camvid" / "oodcon_cutmix.yaml"
    with pytest.raises(RunFolderError, match="holds 1 entries .* and no selseg run"):
        train(config, run_dir=folder)
    assert sorted(p.name for p in folder.iterdir()) == ["frame_seg.png"]


def test_an_output_that_is_the_input_checkpoint_is_refused_even_with_overwrite(tmp_path):
    import shutil

    from selseg.api.evaluation import calibrate
    from selseg.api.export import export_onnx
    from selseg.api.zoo import export_weights
    from tests.fakedata import write_segnet_tree

    net = tmp_path / "net.ckpt"
    shutil.copyfile(LEGACY, net)
    frames = write_segnet_tree(tmp_path / "frames", {"train": 1, "val": 2, "test": 1})
    before = net.read_bytes()
    with pytest.raises(ArgumentError, match="is the input .*destroy the input"):
        calibrate(net, test_set=f"segnet:{frames}:val", out=net, overwrite=True)
    with pytest.raises(ArgumentError, match="is the input .*destroy the input"):
        export_onnx(net, out=net, height=32, width=32, overwrite=True)
    assert net.read_bytes() == before
    weights, _ = export_weights(net, out=tmp_path / "net.safetensors")
    written = weights.read_bytes()
    with pytest.raises(ArgumentError, match="is the input .*destroy the input"):
        export_weights(weights, out=weights, overwrite=True)
    assert weights.read_bytes() == written
