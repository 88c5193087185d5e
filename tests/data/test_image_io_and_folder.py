import numpy as np
import pytest
from PIL import Image

from selseg.data.errors import DatasetError
from selseg.data.image_folder import UnlabelledImageFolder
from selseg.data.image_io import read_rgb
from tests.fakedata import write_ood_folder


def test_grey_and_rgba_become_rgb(tmp_path):
    Image.fromarray(np.full((4, 5), 77, np.uint8)).save(tmp_path / "g.png")
    rgba = np.zeros((4, 5, 4), np.uint8)
    rgba[..., 0], rgba[..., 3] = 200, 10
    Image.fromarray(rgba).save(tmp_path / "a.png")
    assert read_rgb(tmp_path / "g.png").shape == (4, 5, 3) and read_rgb(tmp_path / "g.png").max() == 77
    assert read_rgb(tmp_path / "a.png")[0, 0].tolist() == [200, 0, 0]


def test_16_bit_refused(tmp_path):
    Image.fromarray(np.full((4, 5), 4000, np.uint16)).save(tmp_path / "d.png")
    with pytest.raises(DatasetError, match="d.png: image mode .* is not 8-bit"):
        read_rgb(tmp_path / "d.png")


def test_folder_is_recursive_and_split_is_disjoint(tmp_path):
    root = write_ood_folder(tmp_path / "ood", count=40)
    (root / "notes.txt").write_text("not an image")
    every = UnlabelledImageFolder(root)
    train = UnlabelledImageFolder(root, "train", 0.3)
    held = UnlabelledImageFolder(root, "holdout", 0.3)
    assert len(every) == 40
    assert set(train.files).isdisjoint(held.files) and set(train.files) | set(held.files) == set(every.files)
    assert 4 <= len(held) <= 20  # about 30% of 40
    assert UnlabelledImageFolder(root, "holdout", 0.3).files == held.files
    assert every[0].shape[0] == 3


def test_empty_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="empty: no jpg/jpeg/png/webp images"):
        UnlabelledImageFolder(tmp_path / "empty")


def test_verify_finds_broken_file(tmp_path):
    root = write_ood_folder(tmp_path / "ood", count=3)
    (root / "n00000000" / "broken.jpg").write_bytes(b"\x00" * 10)
    with pytest.raises(DatasetError, match="broken.jpg: unreadable"):
        UnlabelledImageFolder(root).verify()
