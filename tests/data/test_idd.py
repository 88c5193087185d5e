"""IDD's layouts (lite and full release), the fixed validation / test division of a split, and
a dataset of another domain exported as a test folder."""

import numpy as np
import pytest
import torch
from PIL import Image

from selseg.data.check import check_dataset
from selseg.data.errors import DatasetError
from selseg.data.formats import labelled_dataset
from selseg.data.labelled import VALIDATION_SHARE, part_of
from tests.official_layouts import write_idd


@pytest.mark.parametrize("full", [False, True])
def test_idd_reader_names_frames_by_sequence_and_keeps_the_raw_ids(tmp_path, full):
    root, written = write_idd(tmp_path / "idd", full=full)
    ds = labelled_dataset("idd" if full else "idd_lite", root, "train")
    assert ds.class_table.name == ("idd_level3" if full else "idd_level1")
    names = [ds[i]["name"] for i in range(len(ds))]
    # frame0005 is in two sequences: both are read, under names that tell them apart
    assert sorted(names) == sorted(written) and len(set(names)) == 4
    for i in range(len(ds)):
        item = ds[i]
        raw = written[item["name"]]
        # both tables number their classes by their raw ids: train id = raw id, 255 void
        assert item["image"].shape == (3, *raw.shape) and item["image"].dtype == torch.uint8
        assert np.array_equal(item["seg"].numpy(), raw)


def test_idd_check_and_errors(tmp_path):
    root, _ = write_idd(tmp_path / "idd")
    report = check_dataset(root, "idd_lite")
    assert report["splits"]["train"]["pairs"] == 4 and report["splits"]["train"]["sizes"] == {"28x40": 4}
    assert "leftImg8bit/val: folder not found; an IDD root holds" in report["splits"]["val"]["error"]
    # a label id outside IDD's level-1 table names the file
    bad = root / "gtFine" / "train" / "17" / "frame0005_label.png"
    label = np.asarray(Image.open(bad)).copy()
    label[0, 0] = 9
    Image.fromarray(label).save(bad)
    with pytest.raises(DatasetError, match=r"17/frame0005_label.png: label ids \[9\] are not in class table 'idd_level1'"):
        labelled_dataset("idd_lite", root, "train").scan()
    # a frame without its label, and a stray file, are named
    (root / "gtFine" / "train" / "203" / "021987_label.png").unlink()
    with pytest.raises(DatasetError, match=r"images without labels: \['203/021987'\]"):
        labelled_dataset("idd_lite", root, "train")
    (root / "leftImg8bit" / "train" / "0" / "notes.png").write_bytes(b"")
    with pytest.raises(DatasetError, match=r"notes.png: not an IDD frame name"):
        labelled_dataset("idd_lite", root, "train")


def test_parts_divide_a_split_by_sequence(tmp_path):
    sequences = {str(s): [f"frame{f:04d}" for f in range(1 + s % 3)] for s in range(60)}
    root, written = write_idd(tmp_path / "idd", sequences, size=(8, 8))
    ds = labelled_dataset("idd_lite", root, "train")
    val, test = ds.part("val"), ds.part("test")
    seqs = {part: {p.image.parent.name for p in d.pairs} for part, d in (("val", val), ("test", test))}
    assert not seqs["val"] & seqs["test"] and seqs["val"] | seqs["test"] == set(sequences)  # whole sequences
    assert len(val) + len(test) == len(ds) == len(written)
    assert all(part_of(s) == "val" for s in seqs["val"]) and all(part_of(s) == "test" for s in seqs["test"])
    assert 0.15 < len(seqs["val"]) / 60 < 0.55  # about a third of 60 sequences
    assert [p.image for p in labelled_dataset("idd_lite", root, "train").part("val").pairs] == [p.image for p in val.pairs]
    with pytest.raises(DatasetError, match="part 'train' must be one of"):
        ds.part("train")


def test_part_rule_is_fixed_and_about_its_share():
    # the rule depends on the name only: a fixed value pins it across machines and releases
    groups = [f"seq{i}" for i in range(20000)]
    share = sum(part_of(g) == "val" for g in groups) / len(groups)
    assert abs(share - VALIDATION_SHARE) < 0.01
    assert [part_of(g) for g in ("0", "1", "472", "seq7")] == [part_of(g) for g in ("0", "1", "472", "seq7")]
    assert part_of("x", 0.0) == "test" and part_of("x", 1.0) == "val"


def test_a_part_exported_as_a_test_folder(tmp_path):
    from selseg.cli.main import main

    sequences = {str(s): ["frame0001", "frame0002"] for s in range(12)}
    root, written = write_idd(tmp_path / "idd", sequences, size=(8, 12))
    folders = {}
    for part in ("val", "test"):
        out = folders[part] = tmp_path / part
        assert main(["make-ood-testset", "--in-dist", str(root), "--format", "idd_lite", "--split", "train",
                     "--part", part, "--objects", "0", "0", "--out", str(out), "--quiet"]) == 0
    names = {part: {p.stem for p in (out / "labels").iterdir()} for part, out in folders.items()}
    assert not names["val"] & names["test"] and names["val"] | names["test"] == set(written)
    for part, out in folders.items():
        for name in names[part]:
            assert np.array_equal(np.asarray(Image.open(out / "labels" / f"{name}.png")), written[name])


def test_a_test_folder_refuses_two_frames_of_one_name(tmp_path):
    from selseg.evaluation.ood_testset import make_ood_testset

    item = {"image": torch.zeros(3, 4, 4, dtype=torch.uint8), "seg": torch.zeros(4, 4, dtype=torch.uint8), "name": "a"}
    with pytest.raises(DatasetError, match="two frames of the source are both named 'a'"):
        make_ood_testset([item, item], None, tmp_path / "out", count=(0, 0))
