"""A test set is never replaced silently: building into a folder that holds files is refused
unless asked to overwrite (evaluations made on the old set would describe frames that are gone),
and predict refuses to write inside its own input folder."""

import json
from pathlib import Path

import pytest

import selseg
from selseg.api.arguments import ArgumentError
from selseg.data.object_sources import ShapeSource
from tests.fakedata import write_ood_folder, write_segnet_tree

CHECKPOINT = Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt"


@pytest.fixture(scope="module")
def trees(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("overwrite")
    return write_segnet_tree(tmp / "id", {"train": 1, "val": 1, "test": 3}), write_ood_folder(tmp / "ood")


def test_a_pasted_test_set_is_rebuilt_only_with_overwrite(trees, tmp_path):
    seg, ood = trees
    build = dict(class_table="synthetic_streets", shapes=ShapeSource(str(ood), part="all"))
    out = selseg.make_ood_testset(seg, out=tmp_path / "t", seed=0, **build)
    first = json.loads((out / "manifest.json").read_text())
    (out / "images" / "stray.png").write_bytes((out / "images" / "f0000.png").read_bytes())
    with pytest.raises(ArgumentError, match=r"already holds its manifest.json and 3 entries .*--overwrite"):
        selseg.make_ood_testset(seg, out=out, seed=1, **build)
    assert json.loads((out / "manifest.json").read_text()) == first  # untouched
    selseg.make_ood_testset(seg, out=out, seed=1, overwrite=True, **build)
    assert json.loads((out / "manifest.json").read_text()) != first
    assert not (out / "images" / "stray.png").exists()  # the folder holds the new build only
    assert sorted(p.name for p in (out / "images").iterdir()) == ["f0000.png", "f0001.png", "f0002.png"]


def test_a_shifted_test_set_is_rebuilt_only_with_overwrite(trees, tmp_path):
    seg, _ = trees
    args = dict(in_dist=seg, class_table="synthetic_streets", corruptions=("gaussian_noise",), severities=(1,))
    out = selseg.make_shifted_testset(out=tmp_path / "s", **args)
    with pytest.raises(ArgumentError, match="already holds"):
        selseg.make_shifted_testset(out=out, seed=3, **args)
    selseg.make_shifted_testset(out=out, seed=3, overwrite=True, **args)
    assert json.loads((out / "manifest.json").read_text())["seed"] == 3


def test_predict_refuses_to_write_inside_an_input_folder(trees):
    seg, _ = trees
    with pytest.raises(ArgumentError, match="lies inside the input folder"):
        selseg.predict(CHECKPOINT, [seg / "test"], out=seg / "test" / "pred")
    assert not (seg / "test" / "pred").exists()
