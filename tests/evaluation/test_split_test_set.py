"""A dataset split as published used as a test set (``FORMAT:ROOT:SPLIT[:PART]``): the same
numbers as the folder make-ood-testset builds from it, its parts, and the refusals."""

from pathlib import Path

import pytest

import selseg
from selseg.api.arguments import ArgumentError
from selseg.data.errors import DatasetError
from selseg.data.formats import labelled_dataset
from selseg.data.split_test_set import SplitSpec, SplitTestSet, parse_split_spec
from tests.fakedata import write_segnet_tree
from tests.official_layouts import write_idd

CHECKPOINT = Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt"


@pytest.mark.parametrize("text, spec", [
    ("idd_lite:../data/idd-lite:train", SplitSpec("idd_lite", Path("../data/idd-lite"), "train")),
    ("idd_lite:../data/idd-lite:train:test", SplitSpec("idd_lite", Path("../data/idd-lite"), "train", "test")),
    ("segnet:C:/data/camvid:train", SplitSpec("segnet", Path("C:/data/camvid"), "train")),
    ("segnet:C:/data/camvid:val:val", SplitSpec("segnet", Path("C:/data/camvid"), "val", "val")),
])
def test_specs_parse_and_print_back(text, spec):
    assert parse_split_spec(text) == spec
    assert parse_split_spec(str(spec)) == spec


@pytest.mark.parametrize("text", ["idd_lite:root", "nope:root:train", "segnet::train", "segnet"])
def test_bad_specs_name_the_form(text):
    with pytest.raises(DatasetError, match="FORMAT:ROOT:SPLIT"):
        parse_split_spec(text)


def test_a_split_scores_as_the_folder_built_from_it(tmp_path):
    root = write_segnet_tree(tmp_path / "id", {"train": 1, "val": 1, "test": 5})
    folder = selseg.make_ood_testset(root, out=tmp_path / "folder", class_table="synthetic_streets", objects=(0, 0))
    common = dict(resize=(32, 40), out=None)
    built = selseg.evaluate_checkpoint(CHECKPOINT, images=folder / "images", labels=folder / "labels", **common)
    split = selseg.evaluate_checkpoint(CHECKPOINT, test_set=f"segnet:{root}:test", class_table="synthetic_streets",
                                       **common)
    assert split.manifest["test_set"] == f"segnet:{root}:test" and "images" not in split.manifest
    assert split.manifest["image_count"] == built.manifest["image_count"] == 5
    assert split.miou == pytest.approx(built.miou, abs=1e-9)
    for name in ("max_softmax", "ood_decoder"):
        assert split.scorers[name]["coverage"]["miou_at"] == pytest.approx(built.scorers[name]["coverage"]["miou_at"])
    cal = selseg.calibrate(CHECKPOINT, test_set=f"segnet:{root}:test", class_table="synthetic_streets",
                           resize=(32, 40), out=tmp_path / "cal.json")
    assert cal.validation_images == f"segnet:{root}:test" and cal.image_count == 5


def test_a_part_holds_that_part_s_frames(tmp_path):
    root, _ = write_idd(tmp_path / "idd", {str(s): ["frame0005", "frame0010"] for s in range(12)})
    whole = labelled_dataset("idd_lite", root, "train")
    for part in ("val", "test"):
        data = SplitTestSet(f"idd_lite:{root}:train:{part}")
        assert [p.image for p in data.pairs] == [p.image for p in whole.part(part).pairs]
        item = data[0]
        assert ((item["ood_target"] == 255) == (item["seg"] == 255)).all() and set(item["ood_target"].unique().tolist()) <= {0, 255}


def test_a_split_in_other_classes_is_refused_with_the_map_to_use(tmp_path):
    root, _ = write_idd(tmp_path / "idd")
    with pytest.raises(ArgumentError, match=r"idd_lite:.*:train is labelled with 'idd_level1'.*--label-map"):
        selseg.evaluate_checkpoint(CHECKPOINT, test_set=f"idd_lite:{root}:train", out=None)
    with pytest.raises(ArgumentError, match="not both"):
        selseg.evaluate_checkpoint(CHECKPOINT, test_set=f"idd_lite:{root}:train", images=root, labels=root, out=None)
