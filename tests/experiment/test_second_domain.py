"""Experiment tasks on a second domain (a dataset labelled in another class table, divided into
a validation and a test part, scored through a class map), on tiny fake data."""

import json

import numpy as np
import pytest
import yaml
from PIL import Image

from selseg.config import ConfigError
from selseg.experiment.run import row_runs, run_experiment
from selseg.experiment.spec import load_experiment
from tests.experiment.scripts import load_script
from tests.experiment.test_experiment import DEMO, _assert_refused
from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree
from tests.official_layouts import write_idd


@pytest.fixture
def experiment(tmp_path):
    # the synthetic streets read as CamVid ids (0-4 and 5 are CamVid classes): a "CamVid" network
    id_root = write_segnet_tree(tmp_path / "id", {"train": 6, "val": 2, "test": 2})
    ood_root = write_ood_folder(tmp_path / "ood", count=6)
    idd, written = write_idd(tmp_path / "idd", {str(s): ["frame0001", "frame0002"] for s in range(10)}, size=(30, 40))
    common = tiny_overrides(tmp_path, id_root, ood_root, (2, 2)) + [
        "data.resize=null", "data.num_workers=0", "data.in_dist.class_table=camvid"]
    (tmp_path / "seg_only.yaml").write_text(yaml.safe_dump({
        "_base_": DEMO, "data": {"ood": {"part": "none"}, "void_is_ood": False}, "augmentation": {"name": "none"},
        "stages": {"stage1": {"trainable": ["encoder", "seg_decoder"], "losses": {"ce": 1.0}, "max_steps": 2}}}))
    dataset = {"format": "idd_lite", "root": str(idd)}
    spec = {
        "name": "domain", "out": str(tmp_path / "exp"), "in_dist": {"root": str(id_root), "class_table": "camvid"},
        "bootstrap": 10,
        "test_sets": {
            "val-idd": {"split": "train", "dataset": dataset, "part": "val", "objects": [0, 0]},
            "test-idd": {"split": "train", "dataset": dataset, "part": "test", "objects": [0, 0]},
            "test-idd-hardest": {"source": "test-idd", "hardest": {"row": "seg-only", "count": 3,
                                                                   "label_map": "camvid:idd_level1"}}},
        "tasks": {"coverage-idd": {"test": "test-idd", "calibrate": "val-idd", "kind": "coverage",
                                   "label_map": "camvid:idd_level1"},
                  "coverage-idd-hardest": {"test": "test-idd-hardest", "calibrate": "val-idd", "kind": "coverage",
                                           "label_map": "camvid:idd_level1"}},
        "rows": [{"name": "seg-only", "config": str(tmp_path / "seg_only.yaml"), "score": "max_softmax",
                  "set": [o for o in common if not o.startswith("stages.stage2")]}]}
    path = tmp_path / "exp.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path, written


def test_a_second_domain_is_divided_scored_through_the_map_and_summarised(experiment, tmp_path):
    path, written = experiment
    spec = load_experiment(path)
    run_experiment(spec)
    sets = tmp_path / "exp" / "test_sets"
    names = {p: {f.stem for f in (sets / p / "labels").iterdir()} for p in ("val-idd", "test-idd")}
    assert not names["val-idd"] & names["test-idd"] and names["val-idd"] | names["test-idd"] == set(written)
    for part, frames in names.items():
        for name in frames:  # the labels are IDD's level-1 ids as published
            assert np.array_equal(np.asarray(Image.open(sets / part / "labels" / f"{name}.png")), written[name])
    manifest = json.loads((sets / "test-idd" / "manifest.json").read_text())
    assert manifest["class_table"]["name"] == "idd_level1"
    run = row_runs(spec, spec.rows[0])[0]
    metrics = json.loads((run.path / "eval" / "coverage-idd" / "metrics.json").read_text())
    assert metrics["manifest"]["class_table"] == "idd_level1"
    assert metrics["manifest"]["label_map"]["name"] == "camvid:idd_level1"
    assert set(metrics["seg"]["per_class_iou"]) == {"drivable", "non_drivable", "living_things", "vehicles",
                                                    "roadside_objects", "far_objects", "sky"}
    assert {"max_softmax_native", "entropy_native", "energy"} <= set(metrics["scorers"])
    calibration = json.loads((run.path / "eval" / "coverage-idd" / "calibration.json").read_text())
    assert calibration["class_table"] == "idd_level1"
    selection = json.loads((sets / "test-idd-hardest" / "selection.json").read_text())
    assert selection["count"] == 3 and selection["of"] == len(names["test-idd"])
    summary = json.loads((tmp_path / "exp" / "summary.json").read_text())
    assert summary["coverage-idd"]["seg-only"]["numbers"]["miou"] == pytest.approx(metrics["seg"]["miou"])
    # built once, then reused
    stamp = (sets / "test-idd" / "manifest.json").stat().st_mtime_ns
    run_experiment(spec, train=False)
    assert (sets / "test-idd" / "manifest.json").stat().st_mtime_ns == stamp
    # the figure of experiments/real_shift_figure.py: frames spaced over the test part, each
    # predicted through the map at the run's IDD-validation threshold
    import sys

    figure = load_script("real_shift_figure")
    out = tmp_path / "idd.png"
    argv = ["real_shift_figure", "--run", f"{run.path}:max_softmax", "--test-set", str(sets / "test-idd"),
            "--frames", "2", "--resize", "30", "40", "--out", str(out)]
    old_argv, sys.argv = sys.argv, argv
    try:
        figure.main()
    finally:
        sys.argv = old_argv
    image = np.asarray(Image.open(out))
    assert image.ndim == 3 and image.shape[1] > 2 * image.shape[0]  # one row a frame, five columns


def test_second_domain_mistakes_are_refused(experiment):
    path, _ = experiment
    _assert_refused(path, (
        (lambda r: r["tasks"]["coverage-idd"].pop("label_map"), r"labelled in \['idd_level1'\].*give a label_map"),
        (lambda r: r["tasks"]["coverage-idd"].update(label_map="cityscapes:idd_level1"),
         "maps from 'cityscapes', the networks segment 'camvid'"),
        (lambda r: r["tasks"]["coverage-idd"].update(label_map="camvid:kitti"), "unknown class map 'camvid:kitti'"),
        (lambda r: r["test_sets"]["test-idd-hardest"]["hardest"].pop("label_map"), "test set 'test-idd-hardest'"),
        (lambda r: r["test_sets"]["val-idd"].update(part="train"), "part 'train' must be one of"),
        (lambda r: r["test_sets"]["test-idd-hardest"].update(part="val"), "dataset and part go with split"),
        (lambda r: r["test_sets"]["val-idd"].update(objects=[1, 2]), "split \\+ one of coco / shapes"),
        (lambda r: r["test_sets"]["val-idd"]["dataset"].update(format="kitti"), "unknown dataset format 'kitti'")))
