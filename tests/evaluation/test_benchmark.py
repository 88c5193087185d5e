"""``selseg benchmark``: the leaderboard's numbers against an independent computation
(scikit-learn on the network's own score maps), the submission files read back, and the
refusals."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy import ndimage
from sklearn.metrics import average_precision_score, roc_auc_score, roc_curve

from selseg.api import ArgumentError, run_benchmark
from selseg.cli.main import main
from selseg.data.image_io import read_rgb
from selseg.evaluation.scores import ALL_SCORERS
from selseg.evaluation.submission_files import read_smiyc
from selseg.model.checkpoint import load_checkpoint
from tests.anomaly_layouts import write_anomaly_folder, write_fishyscapes_static, write_road_anomaly, write_smiyc_anomaly

CHECKPOINT = str(Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt")


def _scores(image_path, score="ood_decoder", size=None):
    model, _ = load_checkpoint(CHECKPOINT)
    pixels = read_rgb(image_path) if isinstance(image_path, Path) else image_path  # a file, or the frame itself
    image = torch.from_numpy(pixels.transpose(2, 0, 1).copy())[None]
    with torch.no_grad():
        if size is None:
            out = model.eval()(image)
        else:
            small = torch.nn.functional.interpolate(image.float(), size=size, mode="bilinear",
                                                    align_corners=False).round().clamp(0, 255).to(torch.uint8)
            out = {k: torch.nn.functional.interpolate(v.float(), size=image.shape[-2:], mode="bilinear",
                                                      align_corners=False)
                   for k, v in model.eval()(small).items() if k in ("seg_logits", "ood_logits")}
    return ALL_SCORERS[score](out)[0].numpy()


def _fpr95(y, s):
    fpr, tpr, _ = roc_curve(y, s)
    return fpr[np.searchsorted(tpr, 0.95 - 1e-12)]


def test_pixel_metrics_match_sklearn_on_the_native_pixels(tmp_path):
    root, labels = write_smiyc_anomaly(tmp_path / "smiyc")
    result = run_benchmark("smiyc-anomaly", root, CHECKPOINT, out=tmp_path / "out", figure_frames=1)
    ys, ss = [], []
    for name, label in sorted(labels.items()):
        s = _scores(root / "dataset_AnomalyTrack" / "images" / f"{name}.jpg")
        valid = label != 255
        y, v = (label[valid] == 1).astype(int), s[valid]
        row = next(r for r in result.frames if r["name"] == name)
        assert row["valid_pixels"] == valid.sum() and row["anomaly_pixels"] == y.sum()
        assert row["scorers"]["ood_decoder"]["ap"] == pytest.approx(average_precision_score(y, v), abs=1e-9)
        assert row["scorers"]["ood_decoder"]["fpr95"] == pytest.approx(_fpr95(y, v), abs=1e-9)
        ys.append(y)
        ss.append(v)
    y, s = np.concatenate(ys), np.concatenate(ss)
    pooled = result.scorers["ood_decoder"]
    # pooled in 2^20 bins: equal to the exact values up to ties closer than 1e-6
    assert pooled["ap"] == pytest.approx(average_precision_score(y, s), abs=2e-3)
    assert pooled["auroc"] == pytest.approx(roc_auc_score(y, s), abs=1e-4)
    assert len(result.frames) == 3 and result.manifest["frames"] == 5 and result.manifest["labelled_frames"] == 3
    # component metrics at the pooled best threshold, with AnomalyTrack's filters
    comp = pooled["components"]
    assert comp["threshold"] == pooled["best_threshold"] and (comp["min_pred_size"], comp["min_gt_size"]) == (500, 100)
    big = sum(int((np.bincount(ndimage.label(l == 1, np.ones((3, 3)))[0].ravel())[1:] >= 100).sum())
              for l in labels.values())
    assert comp["gt_components"] == big
    written = json.loads((tmp_path / "out" / "benchmark.json").read_text())
    assert written["scorers"]["ood_decoder"]["ap"] == pooled["ap"] and written["suite"] == "smiyc-anomaly"
    rows = list(csv.DictReader(open(tmp_path / "out" / "frames.csv")))
    assert [r["frame"] for r in rows] == [r["name"] for r in result.frames]
    assert float(rows[0]["ood_decoder_ap"]) == pytest.approx(result.frames[0]["scorers"]["ood_decoder"]["ap"], abs=1e-6)
    assert (tmp_path / "out" / "frames.png").is_file()
    assert "| ood_decoder |" in (tmp_path / "out" / "summary.md").read_text()


def test_smiyc_export_writes_every_frame_as_the_toolkit_reads_it(tmp_path):
    root, _ = write_smiyc_anomaly(tmp_path / "smiyc")
    result = run_benchmark("smiyc-anomaly", root, CHECKPOINT, out=tmp_path / "out", export="smiyc", method="mine",
                           score="max_softmax", figure_frames=0)
    files = sorted(Path(p).relative_to(tmp_path / "out").as_posix() for p in result.exported)
    assert files == [f"anomaly_p/mine/AnomalyTrack-all/{n}.hdf5" for n in
                     ("test0000", "test0001", "validation0000", "validation0001", "validation0002")]
    import h5py

    path = tmp_path / "out" / "anomaly_p" / "mine" / "AnomalyTrack-all" / "test0001.hdf5"
    with h5py.File(path) as f:
        assert list(f) == ["value"] and f["value"].dtype == np.float16 and f["value"].compression == "gzip"
    expected = _scores(root / "dataset_AnomalyTrack" / "images" / "test0001.jpg", "max_softmax")
    assert np.array_equal(read_smiyc(path), expected.astype(np.float16))
    assert not (tmp_path / "out" / "frames.png").exists()


def test_fishyscapes_export_and_a_resized_network(tmp_path):
    root, labels = write_road_anomaly(tmp_path / "ra")
    result = run_benchmark("road-anomaly", root, CHECKPOINT, out=tmp_path / "out", export="fishyscapes",
                           resize=(16, 20), figure_frames=0)
    name = "tractor02"
    score = np.load(tmp_path / "out" / "fishyscapes" / f"{name}_anomaly.npy")
    classes = np.load(tmp_path / "out" / "fishyscapes" / f"{name}_segmentation.npy")
    assert score.shape == classes.shape == labels[name].shape  # the native frame, not the network's 16x20
    assert np.allclose(score, _scores(root / "frames" / f"{name}.jpg", size=(16, 20)), atol=1e-5)
    assert classes.dtype == np.int64 and classes.min() >= 0
    assert "components" not in result.scorers["ood_decoder"]  # not on RoadAnomaly's leaderboard
    row = next(r for r in result.frames if r["name"] == name)
    assert row["valid_pixels"] == labels[name].size  # RoadAnomaly has no void


def test_fishyscapes_static_scores_the_overlaid_frames(tmp_path):
    root, labels, images = write_fishyscapes_static(tmp_path / "fs", tmp_path / "cs")
    result = run_benchmark("fishyscapes-static", root, CHECKPOINT, images_root=tmp_path / "cs", out=tmp_path / "out",
                           export="fishyscapes", figure_frames=0)
    for name, image in images.items():
        exported = np.load(tmp_path / "out" / "fishyscapes" / f"{name}_anomaly.npy")
        assert np.allclose(exported, _scores(image), atol=1e-5)  # the network saw Cityscapes + overlay
        row = next(r for r in result.frames if r["name"] == name)
        valid = labels[name] != 255
        assert row["scorers"]["ood_decoder"]["ap"] == pytest.approx(
            average_precision_score(labels[name][valid] == 1, _scores(image)[valid]), abs=1e-9)


def test_the_command_prints_the_leaderboard_numbers(tmp_path, capsys):
    root, _ = write_anomaly_folder(tmp_path / "f", values={"in": 3, "anomaly": 4, "void": 255})
    code = main(["benchmark", "folder", "--root", str(root), "--checkpoint", CHECKPOINT, "--in-dist-values", "3",
                 "--anomaly-values", "4", "--component-sizes", "5", "2", "--out", str(tmp_path / "out"), "--quiet"])
    assert code == 0
    said = capsys.readouterr().out
    result = json.loads((tmp_path / "out" / "benchmark.json").read_text())
    ap = result["scorers"]["ood_decoder"]["ap"]
    from selseg.evaluation.result import format_number

    assert f"folder, 3 labelled frames: ood_decoder AuPRC {format_number(100 * ap)}, FPR95 " in said
    assert result["manifest"]["component_sizes"] == [5, 2] and result["manifest"]["label_values"]["anomaly"] == [4]


def test_refusals_name_what_is_wrong(tmp_path):
    root, _ = write_road_anomaly(tmp_path / "ra")
    with pytest.raises(ArgumentError, match="export='csv'"):
        run_benchmark("road-anomaly", root, CHECKPOINT, out=tmp_path / "o", export="csv")
    with pytest.raises(ArgumentError, match="export needs out"):
        run_benchmark("road-anomaly", root, CHECKPOINT, export="smiyc")
    with pytest.raises(ArgumentError, match="fishyscapes-laf needs images_root"):
        run_benchmark("fishyscapes-laf", root, CHECKPOINT)
    with pytest.raises(ArgumentError, match="images_root is for fishyscapes-laf"):
        run_benchmark("road-anomaly", root, CHECKPOINT, images_root=root)
    with pytest.raises(ArgumentError, match="figure_frames"):
        run_benchmark("road-anomaly", root, CHECKPOINT, figure_frames=-1)
    with pytest.raises(ArgumentError, match="no benchmark suite 'nope'"):
        run_benchmark("nope", root, CHECKPOINT)
    smiyc, _ = write_smiyc_anomaly(tmp_path / "s", validation=0, test=2)
    with pytest.raises(ArgumentError, match="has labels: nothing to score"):
        run_benchmark("smiyc-anomaly", smiyc, CHECKPOINT)
    assert not (tmp_path / "o").exists()
