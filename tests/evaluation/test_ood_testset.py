import json

import numpy as np
import pytest
import torch
from PIL import Image

from selseg.cli.main import main
from selseg.data.errors import DatasetError
from selseg.data.labelled_ood_folder import LabelledOoDFolder
from selseg.data.image_folder import UnlabelledImageFolder
from selseg.data.object_sources import CocoObjects, RgbaCutouts, ShapeCutouts, random_shape_mask
from tests.fakedata import write_ood_folder, write_segnet_tree


def write_fake_coco(root):
    """A COCO-format tree: two images, a 'kite' polygon and a 'person' polygon (excluded)."""
    (root / "images").mkdir(parents=True)
    for i in (1, 2):
        Image.fromarray(np.full((60, 80, 3), 40 * i, np.uint8)).save(root / "images" / f"{i:012d}.jpg")
    square = [[10, 10, 50, 10, 50, 40, 10, 40]]
    ann = [{"id": 1, "image_id": 1, "category_id": 38, "segmentation": square, "area": 1200.0, "bbox": [10, 10, 40, 30],
            "iscrowd": 0},
           {"id": 2, "image_id": 2, "category_id": 1, "segmentation": square, "area": 1200.0, "bbox": [10, 10, 40, 30],
            "iscrowd": 0}]
    data = {"images": [{"id": i, "file_name": f"{i:012d}.jpg", "height": 60, "width": 80} for i in (1, 2)],
            "annotations": ann, "categories": [{"id": 1, "name": "person"}, {"id": 38, "name": "kite"}]}
    (root / "instances_val2017.json").write_text(json.dumps(data))
    return root / "instances_val2017.json", root / "images"


def test_coco_objects_exclude_driving_classes(tmp_path):
    ann, images = write_fake_coco(tmp_path / "coco")
    objects = CocoObjects(ann, images, min_area=100)
    assert len(objects) == 1 and objects.category(0) == "kite"
    rgb, mask = objects[0]
    assert mask.shape == rgb.shape[:2] and mask.all() and rgb.shape[:2] == (30, 40)  # pycocotools rasterisation
    with pytest.raises(DatasetError, match="no categories named"):
        CocoObjects(ann, images, exclude=("zebra crossing",))


def test_make_ood_testset_labels_follow_the_paste_and_are_reproducible(tmp_path):
    ann, images = write_fake_coco(tmp_path / "coco")
    frames = write_segnet_tree(tmp_path / "id", {"test": 3})
    args = ["make-ood-testset", "--in-dist", str(frames), "--class-table", "synthetic_streets", "--coco-annotations",
            str(ann), "--coco-images", str(images), "--objects", "1", "1", "--seed", "4"]
    assert main(args + ["--out", str(tmp_path / "a")]) == 0
    assert main(args + ["--out", str(tmp_path / "b")]) == 0
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    for name, placed in manifest["frames"].items():
        label = np.asarray(Image.open(tmp_path / "a" / "labels" / f"{name}.png"))
        image = np.asarray(Image.open(tmp_path / "a" / "images" / f"{name}.png"))
        orig = np.asarray(Image.open(frames / "test" / f"{name}.png"))
        raw = np.asarray(Image.open(frames / "testannot" / f"{name}.png"))
        p = placed[0]
        box = (slice(p["top"], p["top"] + p["height"]), slice(p["left"], p["left"] + p["width"]))
        ood = label == 254
        assert ood[box].all() and ood.sum() == p["pixels"] == ood[box].size  # a square mask: the whole box
        outside = ~ood
        assert np.array_equal(label[outside], np.where(raw == 5, 255, raw)[outside])
        assert np.array_equal(image[outside], orig[outside]) and np.all(image[ood] == 40)  # the kite's grey
        assert "kite" in p["object"]
        assert np.array_equal(label, np.asarray(Image.open(tmp_path / "b" / "labels" / f"{name}.png")))


def test_random_shape_mask_is_a_filled_polygon_spanning_its_box():
    for seed in range(20):
        mask = random_shape_mask(np.random.default_rng(seed), 40, 60)
        ys, xs = np.nonzero(mask)
        # radii vary by at most 35% and vertices are spread round the centre: the shape
        # spans at least half its box on each axis
        assert ys.max() - ys.min() >= 0.5 * 39 and xs.max() - xs.min() >= 0.5 * 59
        assert mask[20, 30]  # star-shaped around the centre
        assert 0.2 < mask.mean() < 1.0


def test_shape_cutouts_cut_image_pixels_and_repeat_by_seed(tmp_path):
    folder = UnlabelledImageFolder(write_ood_folder(tmp_path / "ood"))
    a, b = ShapeCutouts(folder, seed=3, size=20), ShapeCutouts(folder, seed=3, size=20)
    rgb, mask = a[1]
    assert rgb.shape[:2] == mask.shape and mask.any() and rgb.shape[0] <= 20
    assert np.array_equal(mask, b[1][1]) and np.array_equal(rgb, b[1][0])
    assert not np.array_equal(mask, ShapeCutouts(folder, seed=4, size=20)[1][1]) or rgb.shape != ShapeCutouts(folder, seed=4, size=20)[1][0].shape
    source = folder[1].permute(1, 2, 0).numpy()
    # the cut-out is a window of the source image
    h, w = rgb.shape[:2]
    windows = [(t, l) for t in range(source.shape[0] - h + 1) for l in range(source.shape[1] - w + 1)
               if np.array_equal(source[t:t + h, l:l + w], rgb)]
    assert windows


def test_make_ood_testset_from_shapes(tmp_path):
    frames = write_segnet_tree(tmp_path / "id", {"test": 2})
    ood = write_ood_folder(tmp_path / "ood")
    args = ["make-ood-testset", "--in-dist", str(frames), "--class-table", "synthetic_streets", "--shapes-from",
            str(ood), "--shapes-part", "all", "--out", str(tmp_path / "s")]
    assert main(args) == 0
    manifest = json.loads((tmp_path / "s" / "manifest.json").read_text())
    for name, placed in manifest["frames"].items():
        label = np.asarray(Image.open(tmp_path / "s" / "labels" / f"{name}.png"))
        assert (label == 254).sum() == sum(p["pixels"] for p in placed) > 0 or len(placed) > 1
        assert all("shape cut-out of" in p["object"] for p in placed)
    assert main(args[:-2] + ["--cutouts", str(ood), "--out", str(tmp_path / "t")]) == 2  # two sources: refused


def test_rgba_cutouts(tmp_path):
    rgba = np.zeros((20, 30, 4), np.uint8)
    rgba[5:15, 10:20] = [200, 10, 10, 255]
    Image.fromarray(rgba).save(tmp_path / "obj.png")
    rgb, mask = RgbaCutouts(tmp_path)[0]
    assert mask.shape == (10, 10) and mask.all() and (rgb == [200, 10, 10]).all()
    Image.fromarray(rgba[..., :3]).save(tmp_path / "flat.png")
    with pytest.raises(DatasetError, match="flat.png: a cut-out needs an alpha channel"):
        RgbaCutouts(tmp_path)[[f.name for f in RgbaCutouts(tmp_path).files].index("flat.png")]


def test_labelled_ood_folder(tmp_path):
    (tmp_path / "img").mkdir()
    (tmp_path / "lab").mkdir()
    Image.fromarray(np.zeros((6, 8, 3), np.uint8)).save(tmp_path / "img" / "a.jpg")
    label = np.array([[0, 1, 254, 255] * 2] * 6, np.uint8)
    Image.fromarray(label).save(tmp_path / "lab" / "a.png")
    item = LabelledOoDFolder(tmp_path / "img", tmp_path / "lab", num_classes=3)[0]
    assert item["seg"][0].tolist() == [0, 1, 255, 255] * 2
    assert item["ood_target"][0].tolist() == [0, 0, 1, 255] * 2
    with pytest.raises(DatasetError, match=r"a.png: label values \[1\] are neither 0"):
        LabelledOoDFolder(tmp_path / "img", tmp_path / "lab", num_classes=3, ood_only=True)[0]
    with pytest.raises(DatasetError, match=r"label values \[1\] are neither class ids 0-0"):
        LabelledOoDFolder(tmp_path / "img", tmp_path / "lab", num_classes=1)[0]


def test_evaluate_command_writes_documented_keys(tmp_path, capsys):
    from importlib import resources

    from selseg.config import load_config
    from selseg.training.runner import train
    from tests.fakedata import tiny_overrides, write_ood_folder

    trees = write_segnet_tree(tmp_path / "id"), write_ood_folder(tmp_path / "ood")
    ckpt = train(load_config(resources.files("selseg") / "configs" / "demo.yaml",
                             tiny_overrides(tmp_path, *trees, (2, 2)))).run.stage_checkpoint("stage2")
    rgba = np.zeros((20, 20, 4), np.uint8)
    rgba[..., 0], rgba[..., 3] = 250, 255
    (tmp_path / "cut").mkdir()
    Image.fromarray(rgba).save(tmp_path / "cut" / "red.png")
    assert main(["make-ood-testset", "--in-dist", str(trees[0]), "--class-table", "synthetic_streets", "--cutouts",
                 str(tmp_path / "cut"), "--out", str(tmp_path / "set")]) == 0
    assert main(["evaluate", "--checkpoint", str(ckpt), "--images", str(tmp_path / "set" / "images"), "--labels",
                 str(tmp_path / "set" / "labels"), "--out", str(tmp_path / "eval"), "--class-table", "synthetic_streets"]) == 0
    m = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    for key in ("best_iou", "best_threshold", "auroc", "ap", "fpr95"):
        assert 0 <= m["ood"][key] <= 1
    assert set(m["seg"]["per_class_iou"]) == {"sky", "building", "road", "vegetation", "car"}
    assert {"coverage", "miou"} <= set(m["coverage"]["curve"][0]) and set(m["coverage"]["miou_at"]) == {"0.9", "0.8", "0.6", "0.4"}
    assert m["manifest"]["image_count"] == 3 and len(m["manifest"]["listing_sha256"]) == 64
    # operating points chosen on a "validation" set (here the same folder), then applied
    assert main(["calibrate", "--checkpoint", str(ckpt), "--images", str(tmp_path / "set" / "images"), "--labels",
                 str(tmp_path / "set" / "labels"), "--out", str(tmp_path / "cal.json")]) == 0
    assert main(["evaluate", "--checkpoint", str(ckpt), "--images", str(tmp_path / "set" / "images"), "--labels",
                 str(tmp_path / "set" / "labels"), "--out", str(tmp_path / "e1"), "--calibration", str(tmp_path / "cal.json")]) == 0
    assert main(["evaluate", "--checkpoint", str(ckpt), "--images", str(tmp_path / "set" / "images"), "--labels",
                 str(tmp_path / "set" / "labels"), "--out", str(tmp_path / "e3"), "--examples", "2"]) == 0
    assert (tmp_path / "e3" / "examples_worst.png").is_file() and (tmp_path / "e3" / "examples_best.png").is_file()
    e1 = json.loads((tmp_path / "e1" / "metrics.json").read_text())
    cal = e1["calibrated"]
    assert cal["ood_at_tpr"]["tpr"] >= 0.95
    # calibrated on the test folder itself: the validation-best IoU threshold gives the best IoU
    assert cal["ood_at_val_best_iou"]["iou"] == pytest.approx(e1["ood"]["best_iou"])
    comp = e1["ood"]["components"]
    assert comp["threshold_from"] == "validation best F1 threshold"
    assert comp["threshold"] == json.loads((tmp_path / "cal.json").read_text())["scorers"]["ood_decoder"]["iou_threshold"]
    assert {"siou_gt", "ppv", "mean_f1", "gt_components", "pred_components"} <= set(comp)
    assert m["ood"]["components"]["threshold_from"].startswith("test best F1")  # uncalibrated: SMIYC's protocol
    assert m["ood"]["components"]["threshold"] == m["ood"]["best_threshold"]
    assert cal["coverage"]["0.6"]["coverage"] >= 0.6
    # the calibration keeps the scorer's numbers on its own (validation) set: here the test folder
    val = json.loads((tmp_path / "cal.json").read_text())["scorers"][m["score"]]["validation"]
    for key in ("best_iou", "auroc", "ap", "fpr95"):
        assert val[key] == pytest.approx(m["ood"][key])
    assert val["aurc"] == pytest.approx(m["coverage"]["aurc"]) and val["miou"] == pytest.approx(m["seg"]["miou"])
    assert main(["evaluate", "--checkpoint", str(ckpt), "--images", str(tmp_path / "set" / "images"), "--labels",
                 str(tmp_path / "set" / "labels"), "--out", str(tmp_path / "e2"), "--class-table", "camvid"]) == 2
    assert "trained on class table 'synthetic_streets', not 'camvid'" in capsys.readouterr().err
    # a test set records its frames' class table; a checkpoint of other classes is refused
    from tests.official_layouts import write_cityscapes

    cs, _ = write_cityscapes(tmp_path / "cityscapes", {"val": {"lindau": 2}})
    assert main(["make-ood-testset", "--in-dist", str(cs), "--format", "cityscapes", "--split", "val", "--cutouts",
                 str(tmp_path / "cut"), "--out", str(tmp_path / "cs_set")]) == 0
    assert json.loads((tmp_path / "cs_set" / "manifest.json").read_text())["class_table"]["name"] == "cityscapes"
    assert main(["evaluate", "--checkpoint", str(ckpt), "--images", str(tmp_path / "cs_set" / "images"), "--labels",
                 str(tmp_path / "cs_set" / "labels"), "--out", str(tmp_path / "e4")]) == 2
    assert "the test set is labelled with 'cityscapes'" in capsys.readouterr().err


def test_in_distribution_pastes_keep_their_labels(tmp_path):
    frames = write_segnet_tree(tmp_path / "id", {"test": 4}, size=(60, 80))
    ood = write_ood_folder(tmp_path / "ood")
    assert main(["make-ood-testset", "--in-dist", str(frames), "--class-table", "synthetic_streets", "--shapes-from",
                 str(ood), "--shapes-part", "all", "--objects", "3", "3", "--in-dist-pastes", "0.5", "--seed", "2",
                 "--out", str(tmp_path / "m")]) == 0
    manifest = json.loads((tmp_path / "m" / "manifest.json").read_text())
    kinds = [p["in_distribution"] for placed in manifest["frames"].values() for p in placed]
    assert any(kinds) and not all(kinds)
    for name, placed in manifest["frames"].items():
        label = np.asarray(Image.open(tmp_path / "m" / "labels" / f"{name}.png"))
        image = np.asarray(Image.open(tmp_path / "m" / "images" / f"{name}.png"))
        orig = np.asarray(Image.open(frames / "test" / f"{name}.png"))
        raw = np.asarray(Image.open(frames / "testannot" / f"{name}.png"))
        last = placed[-1]  # the last paste is on top: its box shows it unoccluded
        box = (slice(last["top"], last["top"] + last["height"]), slice(last["left"], last["left"] + last["width"]))
        changed = np.any(image[box] != orig[box], axis=-1)
        if last["in_distribution"]:
            assert "in-distribution shape cut-out of frame" in last["object"] and name not in last["object"]
            assert not np.any(label[box][changed] == 254)  # pasted, but in-distribution: class ids / void only
            assert set(np.unique(label[box][changed])) <= {0, 1, 2, 3, 4, 255}
        else:
            assert np.all(label[box][changed] == 254)
        untouched = label == np.where(raw == 5, 255, raw)
        assert untouched.mean() > 0.3


def test_object_source_takes_one_source_at_most():
    from selseg.data.object_sources import CocoSource, ShapeSource, object_source

    assert object_source() is None
    with pytest.raises(ValueError, match="one object source at most"):
        object_source(CocoSource("a.json", "imgs"), ShapeSource("pool"))


def _blurred_indicator(length: int, start: int, n: int, sigma: float) -> np.ndarray:
    """Over an axis of ``length`` pixels: ones on [start, start + n), zero elsewhere (also
    beyond the axis), blurred by scipy's Gaussian (truncated at 4 sigma, normalised) written
    out here with numpy."""
    radius = int(4 * sigma + 0.5)
    taps = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    line = np.zeros(length + 2 * radius)
    line[radius + start:radius + start + n] = 1
    return np.convolve(line, taps / taps.sum(), mode="same")[radius:radius + length]


def test_feathered_pastes_blend_by_the_blurred_mask_beyond_the_box_and_label_its_half_level(tmp_path):
    ann, images = write_fake_coco(tmp_path / "coco")
    frames = write_segnet_tree(tmp_path / "id", {"test": 3})
    args = ["make-ood-testset", "--in-dist", str(frames), "--class-table", "synthetic_streets", "--coco-annotations",
            str(ann), "--coco-images", str(images), "--objects", "1", "1", "--seed", "4"]
    assert main(args + ["--feather", "2.5", "--out", str(tmp_path / "soft")]) == 0
    manifest = json.loads((tmp_path / "soft" / "manifest.json").read_text())
    assert manifest["feather"] == 2.5
    for name, (p,) in manifest["frames"].items():
        label = np.asarray(Image.open(tmp_path / "soft" / "labels" / f"{name}.png"))
        image = np.asarray(Image.open(tmp_path / "soft" / "images" / f"{name}.png")).astype(float)
        orig = np.asarray(Image.open(frames / "test" / f"{name}.png")).astype(float)
        raw = np.asarray(Image.open(frames / "testannot" / f"{name}.png"))
        h, w = label.shape
        alpha = np.outer(_blurred_indicator(h, p["top"], p["height"], 2.5),  # the kite fills its box
                         _blurred_indicator(w, p["left"], p["width"], 2.5))
        expected = np.round(alpha[..., None] * 40 + (1 - alpha[..., None]) * orig)  # the kite is grey 40
        assert np.abs(image - expected).max() <= 1  # rounding of the float blur
        assert np.array_equal(label == 254, alpha >= 0.5) and (label == 254).sum() == p["pixels"]
        ring = (alpha > 0.01) & (alpha < 0.5)  # soft pixels, most of them outside the box
        box = np.zeros((h, w), bool)
        box[p["top"]:p["top"] + p["height"], p["left"]:p["left"] + p["width"]] = True
        assert (ring & ~box).sum() > (ring & box).sum() > 0 and alpha[box].min() < 0.5
        untouched = alpha == 0
        assert untouched.sum() > 0 and np.array_equal(image[untouched], orig[untouched])
        assert np.array_equal(label[label != 254], np.where(raw == 5, 255, raw)[label != 254])
    assert main(args + ["--feather", "-1", "--out", str(tmp_path / "bad")]) == 2
