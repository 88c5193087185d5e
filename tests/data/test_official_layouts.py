"""The readers of the official layouts, on fixtures written in those layouts."""

import numpy as np
import pytest
import torch
from cityscapesscripts.helpers.labels import id2label
from PIL import Image

from selseg.conventions import IGNORE_INDEX
from selseg.data.class_table import CITYSCAPES, CITYSCAPES_TRAIN_IDS, same_classes
from selseg.data.errors import DatasetError
from selseg.data.formats import LABELLED_FORMATS, format_class_table, labelled_dataset
from selseg.data.image_folder import UnlabelledImageFolder
from selseg.data.object_sources import CocoObjects
from tests.official_layouts import write_bdd100k, write_cityscapes, write_coco, write_imagenet, write_wilddash


def cityscapes_train_ids(raw: np.ndarray) -> np.ndarray:
    """The oracle: cityscapesscripts' id2label, pixel by pixel (ignored-in-eval -> 255)."""
    out = np.full(raw.shape, IGNORE_INDEX, np.uint8)
    for r in np.unique(raw):
        label = id2label[int(r)]
        if not label.ignoreInEval:
            out[raw == r] = label.trainId
    return out


def test_cityscapes_table_is_the_official_19_classes():
    assert CITYSCAPES.num_classes == 19
    assert CITYSCAPES.class_names[:3] == ("road", "sidewalk", "building") and CITYSCAPES.class_names[-1] == "bicycle"
    assert 0 in CITYSCAPES.void_ids and 1 in CITYSCAPES.void_ids  # unlabeled, ego vehicle
    assert same_classes(CITYSCAPES, CITYSCAPES_TRAIN_IDS) and CITYSCAPES_TRAIN_IDS.void_ids == (255,)
    lookup = CITYSCAPES.lookup()
    for raw in range(34):
        assert lookup[raw] == (IGNORE_INDEX if id2label[raw].ignoreInEval else id2label[raw].trainId)


# format -> (writer, split, the writer's key of an item name, the oracle raw -> train ids)
READERS = {
    "cityscapes": (write_cityscapes, "train", lambda n: "train/" + n.removesuffix("_leftImg8bit"), cityscapes_train_ids),
    "bdd100k": (write_bdd100k, "train", lambda n: f"train/{n}", lambda raw: raw),
    "wilddash": (write_wilddash, "val", lambda n: n.removesuffix("_100000"), cityscapes_train_ids),
}


@pytest.mark.parametrize("fmt", READERS)
def test_reader_gives_the_oracles_train_ids(tmp_path, fmt):
    writer, split, key, oracle = READERS[fmt]
    root, written = writer(tmp_path / fmt)
    ds = labelled_dataset(fmt, root, split)
    assert len(ds) == (sum(k.startswith("train/") for k in written) if split == "train" else len(written))
    assert [ds[i]["name"] for i in range(len(ds))] == sorted(ds[i]["name"] for i in range(len(ds)))
    for i in range(len(ds)):
        item = ds[i]
        raw = written[key(item["name"])]
        assert item["image"].shape == (3, *raw.shape) and item["image"].dtype == torch.uint8
        assert np.array_equal(item["seg"].numpy(), oracle(raw))


def test_cityscapes_train_ids_equal_its_label_train_ids_maps(tmp_path):
    root, _ = write_cityscapes(tmp_path / "cityscapes")
    ds = labelled_dataset("cityscapes", root, "train")
    assert ds.class_table.name == "cityscapes" and len(labelled_dataset("cityscapes", root, "val")) == 2
    for i in range(len(ds)):  # the maps cityscapesscripts' createTrainIdLabelImgs writes beside the label ids
        stem = ds[i]["name"].removesuffix("_leftImg8bit")
        train_ids = np.asarray(Image.open(ds.pairs[i].label.with_name(f"{stem}_gtFine_labelTrainIds.png")))
        assert np.array_equal(ds[i]["seg"].numpy(), train_ids)


def test_cityscapes_scan_counts_classes(tmp_path):
    root, written = write_cityscapes(tmp_path / "cityscapes")
    counts = labelled_dataset("cityscapes", root, "train").scan(num_workers=2)
    oracle = np.concatenate([cityscapes_train_ids(v).ravel() for k, v in written.items() if k.startswith("train/")])
    assert counts.tolist() == [int((oracle == c).sum()) for c in range(19)]


def test_cityscapes_errors_name_the_file(tmp_path):
    root, _ = write_cityscapes(tmp_path / "cs", {"train": {"aachen": 2}})
    with pytest.raises(DatasetError, match=r"leftImg8bit/val: folder not found; a Cityscapes root holds"):
        labelled_dataset("cityscapes", root, "val")
    label = root / "gtFine" / "train" / "aachen" / "aachen_000001_000020_gtFine_labelIds.png"
    label.unlink()
    with pytest.raises(DatasetError, match=r"images without labels: \['aachen/aachen_000001_000020'\]"):
        labelled_dataset("cityscapes", root, "train")
    stray = root / "leftImg8bit" / "train" / "aachen" / "aachen_000001_000020.png"
    (root / "leftImg8bit" / "train" / "aachen" / "aachen_000001_000020_leftImg8bit.png").rename(stray)
    with pytest.raises(DatasetError, match=r"aachen_000001_000020.png: not a Cityscapes frame name"):
        labelled_dataset("cityscapes", root, "train")
    stray.unlink()
    flat = root / "leftImg8bit" / "train" / "aachen_000000_000019_leftImg8bit.png"
    (root / "leftImg8bit" / "train" / "aachen" / flat.name).rename(flat)
    with pytest.raises(DatasetError, match=r"one city folder level"):
        labelled_dataset("cityscapes", root, "train")


def test_bdd100k_has_no_test_labels(tmp_path):
    root, written = write_bdd100k(tmp_path / "bdd100k")
    assert labelled_dataset("bdd100k", root, "train").class_table.name == "cityscapes_train_ids"
    assert IGNORE_INDEX in np.concatenate([v.ravel() for v in written.values()])
    with pytest.raises(DatasetError, match=r"labels/sem_seg/masks/test: folder not found; a BDD100K root"):
        labelled_dataset("bdd100k", root, "test")


@pytest.mark.parametrize("fmt, bad", [("cityscapes", 40), ("bdd100k", 19)])
def test_an_id_outside_the_table_names_the_file(tmp_path, fmt, bad):
    root = (write_cityscapes(tmp_path / fmt, {"train": {"aachen": 1}}) if fmt == "cityscapes"
            else write_bdd100k(tmp_path / fmt, {"train": 1, "val": 1}))[0]
    path = labelled_dataset(fmt, root, "train").pairs[0].label
    label = np.asarray(Image.open(path)).copy()
    label[0, 0] = bad
    Image.fromarray(label).save(path)
    with pytest.raises(DatasetError, match=rf"{path.name}: label ids \[{bad}\]"):
        labelled_dataset(fmt, root, "train").scan()
    with pytest.raises(DatasetError, match=rf"^{root}\S*{path.name}: label ids \[{bad}\]"):  # not buried in a worker traceback
        labelled_dataset(fmt, root, "train").scan(num_workers=2)


def test_two_files_of_one_frame_are_named(tmp_path):
    root, _ = write_bdd100k(tmp_path / "bdd100k", {"train": 1, "val": 1})
    jpg = next((root / "images" / "10k" / "train").iterdir())
    Image.open(jpg).save(jpg.with_suffix(".png"))
    with pytest.raises(DatasetError, match=rf"{jpg.stem}.png: two files for one frame"):
        labelled_dataset("bdd100k", root, "train")


def test_wilddash_v1_errors(tmp_path):
    root, _ = write_wilddash(tmp_path / "wilddash")
    (root / "wd_val_01" / "de0001_100000_labelIds.png").unlink()
    with pytest.raises(DatasetError, match=r"images without labels: \['de0001'\]"):
        labelled_dataset("wilddash", root, "val")
    with pytest.raises(DatasetError, match=r"wd_test_01: folder not found"):
        labelled_dataset("wilddash", root, "test")


def test_unknown_format_and_default_tables():
    with pytest.raises(DatasetError, match=r"unknown dataset format 'kitti'"):
        format_class_table("kitti")
    assert {f: format_class_table(f).name for f in LABELLED_FORMATS} == {
        "segnet": "camvid", "cityscapes": "cityscapes", "bdd100k": "cityscapes_train_ids", "wilddash": "cityscapes",
        "idd_lite": "idd_level1", "idd": "idd_level3"}


def test_imagenet_tree_is_an_ood_folder(tmp_path):
    root = write_imagenet(tmp_path / "imagenet")
    train = UnlabelledImageFolder(root / "train")
    assert len(train) == 6 and all(f.suffix == ".JPEG" for f in train.files)
    images = [train[i] for i in range(len(train))]  # CMYK and greyscale JPEGs come out RGB
    assert all(im.shape == (3, 30, 40) and im.dtype == torch.uint8 for im in images)
    assert len(UnlabelledImageFolder(root / "val")) == 1


def test_coco_layout_excludes_driving_classes_and_crowds(tmp_path):
    annotations, images = write_coco(tmp_path / "coco")
    objects = CocoObjects(annotations, images)
    assert len(objects) == 1 and objects.category(0) == "kite"
    assert len(CocoObjects(annotations, images, exclude=())) == 2  # person kept, the crowd still left out


def test_a_dataset_exported_as_a_test_folder_without_pastes(tmp_path):
    from selseg.cli.main import main

    root, written = write_wilddash(tmp_path / "wilddash")
    out = tmp_path / "wd_test"
    assert main(["make-ood-testset", "--in-dist", str(root), "--format", "wilddash", "--split", "val",
                 "--objects", "0", "0", "--out", str(out)]) == 0
    for stem, raw in written.items():
        assert np.array_equal(np.asarray(Image.open(out / "labels" / f"{stem}_100000.png")), cityscapes_train_ids(raw))
    assert main(["make-ood-testset", "--in-dist", str(root), "--format", "wilddash", "--split", "val",
                 "--out", str(tmp_path / "x")]) == 2
