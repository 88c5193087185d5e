import json
from importlib import resources

import numpy as np
import pytest
from PIL import Image

from selseg.cli.main import main
from selseg.config import load_config
from selseg.training.runner import train
from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("predict")
    trees = write_segnet_tree(tmp / "id"), write_ood_folder(tmp / "ood")
    ckpt = train(load_config(resources.files("selseg") / "configs" / "demo.yaml",
                             tiny_overrides(tmp, *trees, (2, 2)))).run.stage_checkpoint("stage2")
    return ckpt, trees[0]


def test_predict_writes_every_output(trained, tmp_path):
    ckpt, frames = trained
    assert main(["predict", "--checkpoint", str(ckpt), str(frames / "test"), "--out", str(tmp_path / "p"),
                 "--threshold", "0.5"]) == 0
    for stem in ("f0000", "f0001", "f0002"):
        ids = np.asarray(Image.open(tmp_path / "p" / f"{stem}_seg_ids.png"))
        score = np.load(tmp_path / "p" / f"{stem}_ood.npy")
        rejected = np.asarray(Image.open(tmp_path / "p" / f"{stem}_rejected.png")) > 0
        assert ids.shape == score.shape == rejected.shape == (40, 48) and ids.max() < 5
        assert np.array_equal(rejected, score >= 0.5)
        for suffix in ("_seg.png", "_ood.png", "_overlay.png"):
            assert (tmp_path / "p" / f"{stem}{suffix}").is_file()
    assert json.loads((tmp_path / "p" / "predict.json").read_text())["threshold"] == 0.5


def test_predict_coverage_needs_a_calibration(trained, tmp_path, capsys):
    ckpt, frames = trained
    assert main(["predict", "--checkpoint", str(ckpt), str(frames / "test"), "--out", str(tmp_path / "p"),
                 "--coverage", "0.8"]) == 2
    assert "run selseg calibrate" in capsys.readouterr().err
    assert main(["predict", "--checkpoint", str(ckpt), str(tmp_path / "nothing.png"), "--out", str(tmp_path / "p")]) == 2
    assert "not an image file or folder" in capsys.readouterr().err


def test_select_hardest_picks_the_lowest_miou(trained, tmp_path):
    from selseg.evaluation.per_image import per_image_scores
    from selseg.model.checkpoint import load_checkpoint
    from selseg.data.labelled_ood_folder import LabelledOoDFolder

    ckpt, frames = trained
    # the generic format: raw ids are the train ids here (void 5 -> ignore 255)
    (tmp_path / "labels").mkdir()
    for p in sorted((frames / "trainannot").iterdir()):
        raw = np.asarray(Image.open(p))
        Image.fromarray(np.where(raw == 5, 255, raw).astype(np.uint8)).save(tmp_path / "labels" / p.name)
    from selseg.data.class_table import SYNTHETIC_STREETS

    (frames / "manifest.json").write_text(json.dumps({"class_table": SYNTHETIC_STREETS.to_dict()}))
    args = ["select-hardest", "--checkpoint", str(ckpt), "--images", str(frames / "train"), "--labels",
            str(tmp_path / "labels"), "--count", "3", "--out", str(tmp_path / "hard.json"), "--copy-to", str(tmp_path / "hard")]
    assert main(args) == 0
    chosen = json.loads((tmp_path / "hard.json").read_text())["images"]
    model, _ = load_checkpoint(ckpt)
    every = per_image_scores(model, LabelledOoDFolder(frames / "train", tmp_path / "labels", 5), 5)
    worst = sorted(r["miou"] for r in every)[:3]
    assert [r["miou"] for r in chosen] == pytest.approx(worst)
    assert sorted(p.stem for p in (tmp_path / "hard" / "images").iterdir()) == sorted(r["name"] for r in chosen)
    assert json.loads((tmp_path / "hard" / "manifest.json").read_text())["class_table"]["name"] == "synthetic_streets"


def test_compare_reads_both_metrics_layouts(tmp_path):
    curve = [{"coverage": c, "miou": 0.5 + (1 - c) / 4} for c in (1.0, 0.8, 0.6)]
    ood = {"best_iou": 0.4, "auroc": 0.9, "ap": 0.6, "fpr95": 0.3, "roc": {"fpr": [0, 1], "tpr": [0, 1]},
           "pr": {"recall": [0, 1], "precision": [1, 0.2]}}
    cov = {"curve": curve, "miou_at": {"0.6": 0.6}, "aurc": 0.1}
    (tmp_path / "trainrun").mkdir()
    (tmp_path / "trainrun" / "metrics.json").write_text(json.dumps({"ood": {"ood_decoder": ood}, "coverage": {"ood_decoder": cov}}))
    (tmp_path / "ev").mkdir()
    (tmp_path / "ev" / "metrics.json").write_text(json.dumps({"scorers": {"max_softmax": {"ood": ood, "coverage": cov}}}))
    assert main(["compare", str(tmp_path / "trainrun"), str(tmp_path / "ev" / "metrics.json"), "--out", str(tmp_path / "cmp")]) == 0
    table = (tmp_path / "cmp" / "table.md").read_text()
    assert "| trainrun | ood_decoder | 0.400 | 0.900 | 0.600 | 0.300 | 0.500 | 0.600 | 0.100 |" in table
    assert "| ev | max_softmax |" in table
    assert (tmp_path / "cmp" / "coverage.png").stat().st_size > 1000 and (tmp_path / "cmp" / "roc_pr.png").is_file()
    assert main(["compare", str(tmp_path / "nothing"), "--out", str(tmp_path / "c2")]) == 2
