import numpy as np
import pytest
import torch
from PIL import Image

from selseg.conventions import IGNORE_INDEX
from selseg.data.class_table import SYNTHETIC_STREETS
from selseg.data.errors import DatasetError
from selseg.data.segnet_layout import SegNetLayoutDataset
from tests.fakedata import write_segnet_tree


@pytest.fixture
def tree(tmp_path):
    return write_segnet_tree(tmp_path / "ds", {"train": 4}, ext=".jpg")


def test_items_and_void_mapping(tree):
    ds = SegNetLayoutDataset(tree, "train", SYNTHETIC_STREETS)
    assert len(ds) == 4
    item = ds[0]
    raw = np.asarray(Image.open(tree / "trainannot" / "f0000.png"))
    assert item["image"].shape == (3, *raw.shape) and item["image"].dtype == torch.uint8
    expected = np.where(raw == 5, IGNORE_INDEX, raw)
    assert np.array_equal(item["seg"].numpy(), expected)
    assert item["name"] == "f0000"


def test_scan_counts_every_class(tree):
    ds = SegNetLayoutDataset(tree, "train", SYNTHETIC_STREETS)
    raw = np.concatenate([np.asarray(Image.open(p)).ravel() for p in sorted((tree / "trainannot").iterdir())])
    assert ds.scan().tolist() == [int((raw == c).sum()) for c in range(5)]


def test_missing_folder(tmp_path):
    with pytest.raises(DatasetError, match="folder not found"):
        SegNetLayoutDataset(tmp_path, "train", SYNTHETIC_STREETS)


def test_image_without_label_is_named(tree):
    (tree / "trainannot" / "f0002.png").unlink()
    with pytest.raises(DatasetError, match=r"images without labels: \['f0002'\]"):
        SegNetLayoutDataset(tree, "train", SYNTHETIC_STREETS)


def test_unknown_label_id_names_file_and_id(tree):
    label = np.asarray(Image.open(tree / "trainannot" / "f0001.png")).copy()
    label[0, 0] = 40
    Image.fromarray(label).save(tree / "trainannot" / "f0001.png")
    ds = SegNetLayoutDataset(tree, "train", SYNTHETIC_STREETS)
    with pytest.raises(DatasetError, match=r"f0001.png: label ids \[40\]"):
        ds.scan()
    with pytest.raises(DatasetError, match=r"label ids \[40\]"):
        ds[1]


def test_size_mismatch(tree):
    Image.fromarray(np.zeros((10, 10), np.uint8)).save(tree / "trainannot" / "f0003.png")
    with pytest.raises(DatasetError, match=r"f0003.jpg is \(40, 48\).*f0003.png is \(10, 10\)"):
        SegNetLayoutDataset(tree, "train", SYNTHETIC_STREETS).scan()


def test_unreadable_image(tree):
    (tree / "train" / "f0000.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(DatasetError, match="f0000.jpg: unreadable image"):
        SegNetLayoutDataset(tree, "train", SYNTHETIC_STREETS).scan()


def test_rgb_label_map_refused(tree):
    Image.fromarray(np.zeros((40, 48, 3), np.uint8)).save(tree / "trainannot" / "f0000.png")
    with pytest.raises(DatasetError, match="single-channel"):
        SegNetLayoutDataset(tree, "train", SYNTHETIC_STREETS).scan()


def test_truncated_image_is_caught_by_full_verification(tree):
    path = tree / "train" / "f0001.jpg"
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * 0.85)])  # header intact, end of the body cut
    ds = SegNetLayoutDataset(tree, "train", SYNTHETIC_STREETS)
    ds.scan("header")  # the header alone looks fine
    with pytest.raises(DatasetError, match="f0001.jpg: truncated or corrupt"):
        ds.scan("full")
