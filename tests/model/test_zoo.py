"""Shipped networks by name: safetensors weights files, the registry and its sha256 check,
names in every loader (load_checkpoint, predict, evaluate's checkpoint list, init_checkpoint),
``selseg models`` and ``selseg export-weights``."""

import json

import numpy as np
import pytest
import torch
from PIL import Image

import selseg.model.zoo as zoo
from selseg.api.arguments import ArgumentError
from selseg.api.network import checkpoint_list
from selseg.cli.main import main
from selseg.model.checkpoint import CheckpointError, load_checkpoint, read_checkpoint, read_weights_file, write_weights_file
from selseg.model.zoo import ZooError, file_sha256
from tests.fakedata import SMALL_CPU, tiny_camvid_checkpoint, write_untrained_checkpoint


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    return tiny_camvid_checkpoint(tmp_path_factory.mktemp("zoo"))[0]


@pytest.fixture
def installed(tmp_path, monkeypatch, trained):
    """A zoo folder holding one shipped network, ``tiny-camvid``, written from ``trained``."""
    folder = tmp_path / "zoo"
    folder.mkdir()
    weights = write_weights_file(trained, folder / "tiny-camvid.safetensors")
    (folder / "registry.yaml").write_text(
        f"tiny-camvid: {{file: tiny-camvid.safetensors, sha256: {file_sha256(weights)}, summary: a test network, "
        "config: configs/demo.yaml, card: docs/zoo/tiny.md, figures: {camvid_miou: 0.1}}\n")
    monkeypatch.setattr(zoo, "ZOO_DIR", folder)
    monkeypatch.setattr(zoo, "REGISTRY", folder / "registry.yaml")
    return weights


def _outputs(model, x):
    with torch.no_grad():
        return model(x)


def test_a_weights_file_holds_the_network_and_its_metadata_without_pickle(tmp_path, trained):
    fp32 = write_weights_file(trained, tmp_path / "n32.safetensors", half=False)
    fp16 = write_weights_file(trained, tmp_path / "n16.safetensors", half=True)
    # safetensors: an 8-byte header length, then a JSON header; no pickle opcode anywhere at the start
    header_len = int.from_bytes(fp32.read_bytes()[:8], "little")
    header = json.loads(fp32.read_bytes()[8:8 + header_len])
    assert json.loads(header["__metadata__"]["selseg"])["class_table"]["name"] == "camvid"
    reference, meta = load_checkpoint(trained)
    x = torch.rand(1, 3, 40, 48)
    for path, tolerance in ((fp32, 0.0), (fp16, 5e-2)):
        model, m = load_checkpoint(path)
        assert m.class_names == meta.class_names and m.config["model"] == json.loads(json.dumps(meta.config["model"]))
        for key, value in _outputs(reference, x).items():
            assert torch.allclose(_outputs(model, x)[key], value, atol=tolerance, rtol=0), (path, key)
    # fp16 holds half the bytes of the floating tensors; read back as fp32
    assert fp16.stat().st_size < 0.6 * fp32.stat().st_size
    assert all(v.dtype != torch.float16 for v in read_weights_file(fp16)["state_dict"].values())
    # weights only: no optimizer state, no loops
    assert set(read_weights_file(fp32)) == {"state_dict", "selseg"} and "optimizer_states" in read_checkpoint(trained)


def test_a_shipped_name_loads_everywhere_and_a_changed_file_is_refused(installed, tmp_path, capsys):
    model, meta = load_checkpoint("tiny-camvid")
    assert meta.path == installed and meta.class_table.name == "camvid"
    assert checkpoint_list("tiny-camvid") == [installed]
    assert main(["models", "--names"]) == 0 and capsys.readouterr().out == "tiny-camvid\n"
    assert main(["models"]) == 0
    listed = capsys.readouterr().out
    assert "| tiny-camvid | a test network | 0.1 | docs/zoo/tiny.md |" in listed
    # predict by name on a real image folder gives the same ids as predict by the file's path
    frames = tmp_path / "frames"
    frames.mkdir()
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (40, 48, 3), dtype=np.uint8)).save(frames / "a.png")
    assert main(["predict", "--checkpoint", "tiny-camvid", "--out", str(tmp_path / "by_name"), str(frames)]) == 0
    assert main(["predict", "--checkpoint", str(installed), "--out", str(tmp_path / "by_path"), str(frames)]) == 0
    by_name = sorted(p.name for p in (tmp_path / "by_name").rglob("*.png"))
    assert by_name and by_name == sorted(p.name for p in (tmp_path / "by_path").rglob("*.png"))
    for name in by_name:
        a = np.asarray(Image.open(next((tmp_path / "by_name").rglob(name))))
        b = np.asarray(Image.open(next((tmp_path / "by_path").rglob(name))))
        assert np.array_equal(a, b)
    capsys.readouterr()
    # an unknown name: the shipped names in the message
    with pytest.raises(FileNotFoundError, match=r"nor the name of a shipped network: tiny-camvid"):
        load_checkpoint("tiny-camvdi")
    with pytest.raises(ArgumentError, match=r"checkpoint=tiny-camvdi does not exist \(nor the name of a shipped"):
        checkpoint_list("tiny-camvdi")
    # one byte changed: the sha256 check refuses the name
    data = bytearray(installed.read_bytes())
    data[-1] ^= 0xFF
    installed.write_bytes(bytes(data))
    with pytest.raises(ZooError, match=r"has sha256 .* the registry says"):
        load_checkpoint("tiny-camvid")
    assert main(["predict", "--checkpoint", "tiny-camvid", "--out", str(tmp_path / "x"), str(frames)]) == 2
    assert "was changed or damaged" in capsys.readouterr().err


def test_init_checkpoint_takes_a_shipped_name(installed, tmp_path):
    from importlib import resources

    from selseg.config import load_config
    from selseg.training.runner import load_initial_weights
    from selseg.model.checkpoint import model_from_config
    from selseg.data.class_table import get_class_table

    cfg = load_config(resources.files("selseg") / "configs" / "demo.yaml",
                      ["data.in_dist.root=/x", "data.ood.root=/y", *SMALL_CPU])
    model = model_from_config(cfg.model, 11)
    load_initial_weights(model, "tiny-camvid", get_class_table("camvid"))
    reference, _ = load_checkpoint(installed)
    assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), reference.state_dict().values()))


def test_export_weights_writes_refuses_to_replace_and_reports_the_hash(tmp_path, trained, capsys):
    out = tmp_path / "w.safetensors"
    assert main(["export-weights", "--checkpoint", str(trained), "--out", str(out)]) == 0
    assert file_sha256(out) in capsys.readouterr().out
    assert main(["export-weights", "--checkpoint", str(trained), "--out", str(out)]) == 2
    assert "exists; give overwrite (--overwrite)" in capsys.readouterr().err
    assert main(["export-weights", "--checkpoint", str(trained), "--out", str(tmp_path / "w.pth")]) == 2
    not_selseg = tmp_path / "foreign.safetensors"
    from safetensors.torch import save_file

    save_file({"x": torch.zeros(2)}, str(not_selseg))
    with pytest.raises(CheckpointError, match=r"without selseg's metadata"):
        read_checkpoint(not_selseg)
    (tmp_path / "junk.safetensors").write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json")
    with pytest.raises(CheckpointError, match=r"junk.safetensors: not a readable safetensors file"):
        read_checkpoint(tmp_path / "junk.safetensors")


def test_an_untrained_checkpoint_round_trips_through_a_weights_file(tmp_path):
    from selseg.config import ModelConfig
    from selseg.data.class_table import get_class_table
    from omegaconf import OmegaConf

    model_cfg = OmegaConf.structured(ModelConfig(backbone="resnet18", pretrained=False))
    ckpt = write_untrained_checkpoint(tmp_path / "u.ckpt", model_cfg, get_class_table("camvid"))
    weights = write_weights_file(ckpt, tmp_path / "u.safetensors", half=False)
    a, _ = load_checkpoint(ckpt)
    b, _ = load_checkpoint(weights)
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))


def test_calibrating_a_shipped_network_needs_an_out_file(installed, tmp_path):
    from selseg.api.evaluation import calibrate

    with pytest.raises(ArgumentError, match=r"a shipped network's calibration ships with it, read-only; give out"):
        calibrate("tiny-camvid", images=tmp_path, labels=tmp_path)
    assert not list(installed.parent.glob("*.calibration.json"))
