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


def test_an_ensemble_and_its_flip_views_export_as_one_graph(checkpoint, tmp_path, capsys):
    """Two members (the second's weights perturbed) and the mirrored view in one graph: its
    probabilities are the mean of the four (member, view) probabilities computed by hand."""
    import onnxruntime

    from selseg.model.checkpoint import load_checkpoint, read_checkpoint

    other = read_checkpoint(checkpoint)
    g = torch.Generator().manual_seed(0)
    other["state_dict"] = {k: v + 0.05 * torch.randn(v.shape, generator=g) if v.is_floating_point() else v
                           for k, v in other["state_dict"].items()}
    torch.save(other, tmp_path / "other.ckpt")
    out = tmp_path / "ensemble.onnx"
    assert main(["export", "--checkpoint", str(checkpoint), str(tmp_path / "other.ckpt"), "--tta-flip",
                 "--out", str(out), "--height", "48", "--width", "64"]) == 0
    assert not (tmp_path / "ensemble.onnx.calibration.json").exists()  # no one member's thresholds
    images = torch.rand(2, 3, 40, 56)
    seg, ood = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"]).run(
        None, {"images": images.numpy()})
    probs, ood_probs = [], []
    with torch.no_grad():
        for path in (checkpoint, tmp_path / "other.ckpt"):
            model, _ = load_checkpoint(path)
            for flip in (False, True):
                x = images.flip(-1) if flip else images
                o = model(x)
                p, q = torch.softmax(o["seg_logits"], 1), torch.sigmoid(o["ood_logits"])
                probs.append(p.flip(-1) if flip else p)
                ood_probs.append(q.flip(-1) if flip else q)
    np.testing.assert_allclose(np.exp(seg), torch.stack(probs).mean(0).numpy(), atol=2e-4)
    np.testing.assert_allclose(1 / (1 + np.exp(-ood)), torch.stack(ood_probs).mean(0).numpy(), atol=2e-4)
    assert main(["export", "--checkpoint", str(checkpoint), str(tmp_path / "other.ckpt"), "--out",
                 str(tmp_path / "m.onnx"), "--parity-images", str(tmp_path), "--parity-labels", str(tmp_path)]) == 2
    assert "is not measured" in capsys.readouterr().err
