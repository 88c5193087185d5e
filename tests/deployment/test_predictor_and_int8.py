"""The deployed paths (PyTorch checkpoint, fp32 ONNX, int8 ONNX) through one Predictor: the
same rejected mask on a frame within stated tolerances, and frames checked at the door."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import selseg
from selseg.api import ArgumentError
from selseg.deployment.predictor import Predictor
from tests.fakedata import write_segnet_tree

CHECKPOINT = Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt"


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("export")
    frames = write_segnet_tree(tmp / "frames", {"train": 12}, size=(64, 80))
    result = selseg.export_onnx(CHECKPOINT, out=tmp / "model.onnx", height=64, width=80, int8=True,
                                calibration_images=frames / "train", calibration_count=8)
    frame = np.asarray(Image.open(sorted((frames / "train").iterdir())[0]).convert("RGB"))
    return result, frame


def test_fp32_and_int8_graphs_reject_what_pytorch_rejects(exported):
    result, frame = exported
    assert result.int8_path == result.path.with_name("model.int8.onnx") and result.int8_path.is_file()
    assert result.int8_path.stat().st_size < 0.5 * result.path.stat().st_size  # int8 weights
    reference = Predictor(CHECKPOINT, score="ood_decoder")(frame)
    threshold = float(np.quantile(reference.score, 0.6))  # reject 40%: many pixels near the threshold
    torch_mask = Predictor(CHECKPOINT, score="ood_decoder", threshold=threshold)(frame).rejected
    assert 0.3 < torch_mask.mean() < 0.5
    fp32 = Predictor(result.path, score="ood_decoder", threshold=threshold)(frame)
    int8 = Predictor(result.int8_path, score="ood_decoder", threshold=threshold, threads=1)(frame)
    # stated tolerances: fp32 ONNX agrees on >= 99.9% of pixels, int8 on >= 90% (92.0% measured on these
    # synthetic frames with this small fixture network; 98.0% on a CamVid test frame)
    assert (fp32.rejected == torch_mask).mean() >= 0.999
    assert (int8.rejected == torch_mask).mean() >= 0.90
    assert np.abs(fp32.score - reference.score).max() < 1e-5
    assert (fp32.seg_ids == reference.seg_ids).mean() >= 0.999 and (int8.seg_ids == reference.seg_ids).mean() >= 0.95
    assert not np.array_equal(int8.score, fp32.score)  # it is a different (quantised) graph
    assert fp32.ood_probability.dtype == np.float32 and fp32.seg_ids.dtype == np.uint8


def test_the_ids_are_the_networks_argmax_of_the_frame(exported):
    """The ids (taken by numpy, for speed) against torch's argmax of the network's own logits."""
    import torch

    from selseg.model.checkpoint import load_checkpoint

    _, frame = exported
    network, _ = load_checkpoint(CHECKPOINT)
    images = torch.from_numpy(frame.astype(np.float32) / 255.0).permute(2, 0, 1)[None]
    with torch.no_grad():
        expected = network(images, return_embeddings=False)["seg_logits"].argmax(1)[0].numpy()
    assert len(np.unique(expected)) > 1  # a frame with several classes: the order of the axes matters
    assert np.array_equal(Predictor(CHECKPOINT)(frame).seg_ids, expected)


def test_the_int8_graph_runs_at_other_sizes_than_its_calibration(exported):
    """Its shape arithmetic (the fixture's ResNet-D average-pool shortcuts pad by ceil of the
    size) stays in float: quantised at the calibration scale, the padded branch came out one
    pixel short at any other size and onnxruntime refused the residual Add."""
    result, frame = exported
    big = np.asarray(Image.fromarray(frame).resize((123, 97)))
    for size in ((97, 123), (128, 160)):
        fp32 = Predictor(result.path, score="ood_decoder", size=size)(big)
        int8 = Predictor(result.int8_path, score="ood_decoder", size=size)(big)
        assert (int8.seg_ids == fp32.seg_ids).mean() >= 0.99 and np.abs(int8.score - fp32.score).max() < 0.05


def test_the_predictor_resizes_and_checks_frames(exported):
    result, frame = exported
    big = np.asarray(Image.fromarray(frame).resize((160, 128)))
    out = Predictor(result.path, score="max_softmax", threshold=0.5, size=(64, 80))(big)
    assert out.seg_ids.shape == out.score.shape == out.rejected.shape == (128, 160)
    from selseg.data.image_io import resized

    small = Predictor(result.path, score="max_softmax", threshold=0.5)(resized(big, (64, 80)))  # at the network's size
    cheap = Predictor(result.path, score="max_softmax", threshold=0.5, size=(64, 80), upsample="outputs")(big)
    assert np.array_equal(cheap.seg_ids, np.asarray(Image.fromarray(small.seg_ids).resize((160, 128), Image.NEAREST)))
    assert np.abs(cheap.score - np.asarray(Image.fromarray(small.score).resize((160, 128), Image.BILINEAR))).max() < 1e-6
    assert (cheap.seg_ids == out.seg_ids).mean() > 0.9  # the two ways agree but at class borders
    with pytest.raises(ValueError, match="upsample 'nope'"):
        Predictor(result.path, upsample="nope")
    with pytest.raises(ValueError, match="uint8 RGB"):
        Predictor(result.path)(big.astype(np.float32))
    with pytest.raises(ValueError, match="score 'nope'"):
        Predictor(result.path, score="nope")


def test_int8_needs_calibration_frames(tmp_path):
    with pytest.raises(ArgumentError, match="int8 needs calibration_images"):
        selseg.export_onnx(CHECKPOINT, out=tmp_path / "m.onnx", height=64, width=80, int8=True)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ArgumentError, match="holds no images"):
        selseg.export_onnx(CHECKPOINT, out=tmp_path / "m.onnx", height=64, width=80, int8=True,
                           calibration_images=tmp_path / "empty")


def test_parity_measures_each_graph_against_pytorch(exported, tmp_path):
    from selseg.deployment.parity import parity

    result, _ = exported
    frames = write_segnet_tree(tmp_path / "camvid", {"test": 3}, size=(64, 80))
    report = parity(CHECKPOINT, {"fp32": result.path, "int8": result.int8_path}, images=frames / "test",
                    labels=frames / "testannot", ignore_id=5, score="ood_decoder", out=tmp_path / "parity.json")
    rows = report["paths"]
    assert rows["pytorch"]["rejected_agreement"] == 1.0
    assert abs(rows["fp32"]["delta_miou"]) < 1e-6 and rows["fp32"]["rejected_agreement"] >= 0.999
    assert rows["int8"]["rejected_agreement"] >= 0.9 and abs(rows["int8"]["delta_miou"]) < 0.1
    direct = selseg.evaluate_checkpoint(CHECKPOINT, images=frames / "test", labels=frames / "testannot", ignore_id=5)
    assert rows["pytorch"]["miou"] == pytest.approx(direct.miou)  # the same evaluation code as evaluate
    assert (tmp_path / "parity.json").is_file()


def test_export_refuses_bad_parity_options_before_it_exports(tmp_path, capsys):
    from selseg.cli.main import main

    frames = write_segnet_tree(tmp_path / "camvid", {"test": 2}, size=(64, 80))
    base = ["export", "--checkpoint", str(CHECKPOINT), "--out", str(tmp_path / "m.onnx"), "--height", "64", "--width", "80"]
    for extra, message in ((["--parity-images", str(frames / "test")], "parity needs images and labels"),
                           (["--parity-images", str(frames / "test"), "--parity-labels", str(frames / "testannot"),
                             "--parity-score", "nope"], "score='nope' is not a scorer"),
                           (["--parity-images", str(tmp_path / "nowhere"), "--parity-labels", str(frames / "testannot")],
                            "is not a folder")):
        assert main(base + extra) == 2
        assert message in capsys.readouterr().err
        assert not (tmp_path / "m.onnx").exists()


def test_the_exported_graph_has_its_batchnorms_folded_into_the_convolutions(exported):
    import onnx
    import torch

    from selseg.model.checkpoint import load_checkpoint

    result, _ = exported
    network, _ = load_checkpoint(CHECKPOINT)
    assert sum(isinstance(m, torch.nn.BatchNorm2d) for m in network.modules()) > 10
    ops = [n.op_type for n in onnx.load(str(result.path)).graph.node]
    assert "BatchNormalization" not in ops and ops.count("Conv") > 10  # folded by the eval-mode export
