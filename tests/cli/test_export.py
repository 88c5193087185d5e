from importlib import resources

import numpy as np
import pytest
import torch

from selseg.cli.main import main
from selseg.config import load_config
from selseg.training.runner import train
from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree

DEMO = resources.files("selseg") / "configs" / "demo.yaml"


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("export")
    trees = write_segnet_tree(tmp / "id"), write_ood_folder(tmp / "ood")
    return train(load_config(DEMO, tiny_overrides(tmp, *trees, (2, 2)))).run.stage_checkpoint("stage2")


def test_export_matches_pytorch_at_any_size(checkpoint, tmp_path, capsys):
    import onnxruntime

    from selseg.model.checkpoint import load_checkpoint
    from selseg.model.deployed import DeployedSegmenter

    out = tmp_path / "model.onnx"
    assert main(["export", "--checkpoint", str(checkpoint), "--out", str(out), "--height", "64", "--width", "96"]) == 0
    assert "max |onnxruntime - torch|" in capsys.readouterr().out
    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    model, meta = load_checkpoint(checkpoint)
    assert meta.class_table.name == "synthetic_streets"
    images = torch.rand(3, 3, 40, 56)
    seg, ood = session.run(None, {"images": images.numpy()})
    with torch.no_grad():
        ref_seg, ref_ood = DeployedSegmenter(model).eval()(images)
    assert seg.shape == (3, 5, 40, 56) and ood.shape == (3, 1, 40, 56)
    np.testing.assert_allclose(seg, ref_seg.numpy(), atol=1e-4, rtol=1e-4)
    np.testing.assert_allclose(ood, ref_ood.numpy(), atol=1e-4, rtol=1e-4)


def test_export_refuses_what_is_not_a_selseg_checkpoint(tmp_path, capsys):
    torch.save({"state_dict": {}}, tmp_path / "other.ckpt")
    assert main(["export", "--checkpoint", str(tmp_path / "other.ckpt"), "--out", str(tmp_path / "m.onnx")]) == 2
    assert "not a selseg checkpoint" in capsys.readouterr().err
    assert main(["export", "--checkpoint", str(tmp_path / "none.ckpt"), "--out", str(tmp_path / "m.onnx")]) == 2
    assert "none.ckpt does not exist" in capsys.readouterr().err
