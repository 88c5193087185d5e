"""experiments/object_recall.py: per-object recall of pasted OoD objects, binned by height."""

import json
import sys

import numpy as np
import pytest
from PIL import Image

from tests.experiment.scripts import CHECKPOINT, load_script

OOD = 254


def load():
    return load_script("object_recall")


def obj(top, left, height, width, in_distribution=False):
    return {"object": "x", "in_distribution": in_distribution, "top": top, "left": left, "height": height,
            "width": width, "pixels": height * width}


def test_an_objects_recall_counts_its_ood_pixels_in_its_box_at_the_threshold():
    rng = np.random.default_rng(0)
    score = rng.random((20, 30)).astype(np.float32)
    label = np.zeros((20, 30), np.uint8)
    label[2:8, 3:7] = OOD
    label[4, 4] = 255  # an ignored pixel inside the box is not the object's
    label[10:16, 10:20] = 3  # an in-distribution paste: no recall line
    objects = [obj(2, 3, 6, 4), obj(10, 10, 6, 10, in_distribution=True)]
    (height, pixels, hit), = load().object_recalls(score, label, objects, 0.4, OOD)
    expected = [score[y, x] >= 0.4 for y in range(2, 8) for x in range(3, 7) if (y, x) != (4, 4)]
    assert (height, pixels, hit) == (6, 23, sum(expected))


def test_bins_weigh_pixels_and_objects_as_documented():
    recalls = [(30, 100, 50), (40, 300, 300), (70, 200, 20), (200, 10, 10), (50, 0, 0)]  # the last: no pixels
    rows = load().bin_rows(recalls, [64, 128])
    assert [r["bin"] for r in rows] == ["0-63", "64-127", ">= 128"]  # an empty bin has no row
    small = rows[0]
    assert small["objects"] == 2 and small["median_height"] == 35
    assert small["pixel_recall"] == pytest.approx(350 / 400)
    assert small["mean_recall"] == pytest.approx((0.5 + 1.0) / 2)
    assert small["found"] == 1.0  # 0.5 counts as found
    assert rows[1]["found"] == 0.0 and rows[1]["pixel_recall"] == pytest.approx(0.1)


def test_the_script_reads_a_test_set_folder_and_scores_it_with_the_checkpoint(tmp_path, monkeypatch, capsys):
    from selseg.deployment.predictor import Predictor

    folder = tmp_path / "test-set"
    (folder / "images").mkdir(parents=True)
    (folder / "labels").mkdir()
    rng = np.random.default_rng(1)
    frames = {}
    for stem in ("a", "b"):
        image = rng.integers(0, 256, (32, 48, 3), dtype=np.uint8)
        label = np.zeros((32, 48), np.uint8)
        label[4:20, 6:30] = OOD
        Image.fromarray(image).save(folder / "images" / f"{stem}.png")
        Image.fromarray(label).save(folder / "labels" / f"{stem}.png")
        frames[stem] = [obj(4, 6, 16, 24)]
    (folder / "manifest.json").write_text(json.dumps({"ood_id": OOD, "frames": frames}))
    predictor = Predictor(CHECKPOINT, score="ood_decoder")
    scores = [predictor(np.asarray(Image.open(folder / "images" / f"{s}.png").convert("RGB"))).score[4:20, 6:30]
              for s in ("a", "b")]
    threshold = float(np.median(np.concatenate([s.ravel() for s in scores])))
    monkeypatch.setattr(sys, "argv", ["object_recall.py", str(CHECKPOINT), str(folder), "--threshold",
                                      str(threshold), "--bins", "64"])
    load().main()
    row = next(l for l in capsys.readouterr().out.splitlines() if l.startswith("| test-set |")).split(" | ")
    hits = sum(int((s >= threshold).sum()) for s in scores)
    assert row[1:4] == ["0-63", "2", "16"]
    assert float(row[4]) == pytest.approx(hits / (2 * 16 * 24), abs=5e-4)
    monkeypatch.setattr(sys, "argv", ["object_recall.py", str(CHECKPOINT), str(folder)])
    with pytest.raises(SystemExit, match="one of --calibration and --threshold"):
        load().run()


def test_the_script_refuses_other_manifests_bad_bins_and_frames_of_another_size(tmp_path, monkeypatch):
    folder = tmp_path / "shifted"
    (folder / "images").mkdir(parents=True)
    (folder / "labels").mkdir()
    run = lambda *extra: (monkeypatch.setattr(sys, "argv", ["object_recall.py", str(CHECKPOINT), str(folder), *extra]),
                          load().run())
    # a shifted set's manifest: frames -> corruption records, not pasted objects
    (folder / "manifest.json").write_text(json.dumps({"frames": {"a": {"source": "x", "corruption": "fog"}}}))
    with pytest.raises(SystemExit, match="not a pasted-object test set"):
        run("--threshold", "0.5")
    for bins in (["128", "64"], ["0", "64"]):
        with pytest.raises(SystemExit, match="strictly increasing"):
            run("--threshold", "0.5", "--bins", *bins)
    # frames at another size than the calibration's threshold was chosen at
    Image.fromarray(np.zeros((32, 48, 3), np.uint8)).save(folder / "images" / "a.png")
    Image.fromarray(np.zeros((32, 48), np.uint8)).save(folder / "labels" / "a.png")
    (folder / "manifest.json").write_text(json.dumps({"frames": {"a": [obj(0, 0, 4, 4)]}}))
    from selseg.deployment.predictor import Predictor
    from selseg.evaluation.calibration import Calibration

    table = Predictor(CHECKPOINT).class_table.name
    cal = tmp_path / "calibration.json"
    calibration = lambda **kw: Calibration(**{"checkpoint": str(CHECKPOINT), "class_table": table,
                                               "validation_images": "val", "validation_labels": "val",
                                               "image_count": 1, "tpr": 0.95, "resize": [16, 24],
                                               "scorers": {"ood_decoder": {"iou_threshold": 0.5}}, **kw}).write(cal)
    calibration()
    with pytest.raises(SystemExit, match="chosen at 16x24"):
        run("--calibration", str(cal))
    calibration(class_table="another")  # the class table is checked against the checkpoint's
    with pytest.raises(SystemExit, match="calibrated for class table 'another'"):
        run("--calibration", str(cal))
    calibration(scorers={"max_softmax": {"iou_threshold": 0.5}})
    with pytest.raises(SystemExit, match="no iou_threshold of 'ood_decoder'.*max_softmax"):
        run("--calibration", str(cal))
    cal.write_text("{}")
    with pytest.raises(SystemExit, match="not a selseg calibration file"):
        run("--calibration", str(cal))
    (folder / "labels" / "a.png").unlink()
    with pytest.raises(SystemExit, match="missing"):
        run("--threshold", "0.5")
