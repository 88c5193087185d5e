"""Mixed in-distribution training (Cityscapes + BDD100K, one class table), ``selseg data
check``, and the class-table checks around checkpoints and run folders."""

import json

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from torch.utils.data import WeightedRandomSampler

from selseg.cli.main import main
from selseg.config import load_config, with_schema_defaults
from selseg.data.datamodule import SelSegDataModule, mixing_weights
from selseg.data.errors import DatasetError
from tests.data.test_official_layouts import cityscapes_train_ids
from tests.fakedata import write_ood_folder, write_segnet_tree
from tests.official_layouts import write_bdd100k, write_cityscapes, write_wilddash

MIXED = """
data:
  in_dist: {{format: cityscapes, root: {cs}, weight: 3.0}}
  extra_in_dist: [{{format: bdd100k, root: {bdd}, weight: 1.0, resize: [24, 48]}}]
  ood: {{root: {ood}, part: all}}
  resize: [32, 64]
  crop_size: [16, 16]
  batch_size: 2
  num_workers: 0
stages:
  s1: {{losses: {{ce: 1.0}}, trainable: [encoder, seg_decoder]}}
"""


@pytest.fixture
def mixed(tmp_path):
    cs, cs_raw = write_cityscapes(tmp_path / "cityscapes")
    bdd, bdd_raw = write_bdd100k(tmp_path / "bdd100k")
    ood = write_ood_folder(tmp_path / "ood")
    path = tmp_path / "mixed.yaml"
    path.write_text(MIXED.format(cs=cs, bdd=bdd, ood=ood))
    return load_config(path), cs_raw, bdd_raw


def test_mixing_weights_give_each_dataset_its_share():
    w = mixing_weights([4, 3], [3.0, 1.0])
    assert w[:4].sum().item() == pytest.approx(0.75) and w[4:].sum().item() == pytest.approx(0.25)
    draws = torch.tensor(list(WeightedRandomSampler(w, 40000, generator=torch.Generator().manual_seed(0))))
    assert (draws < 4).float().mean().item() == pytest.approx(0.75, abs=0.01)


def test_mixed_datamodule_counts_both_datasets_and_samples_by_weight(mixed):
    cfg, cs_raw, bdd_raw = mixed
    dm = SelSegDataModule(cfg.data)
    assert dm.class_table.name == "cityscapes" and [len(d) for d in dm.train_sets] == [4, 3]
    cs = np.concatenate([cityscapes_train_ids(v).ravel() for k, v in cs_raw.items() if k.startswith("train/")])
    bdd = np.concatenate([v.ravel() for k, v in bdd_raw.items() if k.startswith("train/")])
    per_dataset = [np.array([(labels == c).sum() for c in range(19)], float) for labels in (cs, bdd)]
    assert [c.tolist() for c in dm.dataset_pixel_counts] == [c.astype(int).tolist() for c in per_dataset]
    # class weights see each dataset's frequencies in its share (3:1), not the raw pixel sums
    expected = (0.75 * per_dataset[0] / per_dataset[0].sum() + 0.25 * per_dataset[1] / per_dataset[1].sum())
    got = dm.class_pixel_counts.numpy()
    assert np.allclose(got / got.sum(), expected) and got.sum() == pytest.approx(sum(c.sum() for c in per_dataset))
    # each dataset resized to its own frame size before the common crop
    assert [ds.transform.pipeline.transforms[0].size for ds in dm.train_sets] == [[32, 64], [24, 48]]
    items = dm.training_items()
    assert len(items) == 7 and items[5]["seg"].shape == (16, 16) and "ood_image" in items[5]
    sampler = dm.train_dataloader().sampler.base  # inside the loader's RecordedOrder
    assert isinstance(sampler, WeightedRandomSampler) and len(sampler) == 7
    assert dm.sample_weights[:4].sum().item() == pytest.approx(0.75)


def test_mixing_datasets_of_other_classes_is_refused(tmp_path, mixed):
    cfg, _, _ = mixed
    cfg.data.extra_in_dist[0].format = "segnet"
    cfg.data.extra_in_dist[0].root = str(write_segnet_tree(tmp_path / "streets"))
    cfg.data.extra_in_dist[0].class_table = "synthetic_streets"
    with pytest.raises(DatasetError, match=r"other classes than 'cityscapes'"):
        SelSegDataModule(cfg.data)


def test_a_run_config_from_before_a_schema_change_still_matches():
    cfg = load_config(None, ["data.in_dist.root=/x", "data.ood.root=/y", "stages.s1.losses={ce: 1.0}"])
    saved = OmegaConf.to_container(cfg, resolve=True)
    del saved["data"]["extra_in_dist"], saved["data"]["in_dist"]["weight"], saved["data"]["in_dist"]["resize"]  # not written by older selsegs
    assert with_schema_defaults(saved) == OmegaConf.to_container(cfg, resolve=True)


def test_data_check_summarises_and_fails_on_a_bad_split(tmp_path, capsys):
    root, written = write_cityscapes(tmp_path / "cs")
    report = tmp_path / "report.json"
    assert main(["data", "check", str(root), "--format", "cityscapes", "--splits", "train", "val",
                 "--workers", "0", "--json", str(report)]) == 0
    out = capsys.readouterr().out
    assert "train: 4 pairs; sizes 32x64 (4)" in out and "val: 2 pairs" in out
    data = json.loads(report.read_text())
    raw = np.concatenate([v.ravel() for k, v in written.items() if k.startswith("train/")])
    assert {int(k): v["pixels"] for k, v in data["splits"]["train"]["ids"].items()} == {
        int(i): int((raw == i).sum()) for i in np.unique(raw)}
    assert data["splits"]["train"]["ids"]["7"]["name"] == "road" and data["splits"]["train"]["ids"]["4"]["name"] == "void"
    # the default splits include test, which this tree lacks: reported, exit status 1
    assert main(["data", "check", str(root), "--format", "cityscapes", "--workers", "0"]) == 1
    assert "test: ERROR" in capsys.readouterr().out


def test_a_class_table_left_to_the_format_default_matches_the_written_name(tmp_path):
    from selseg.training.run_folder import RunFolder, RunFolderError

    base = ["data.in_dist.root=/x", "data.ood.root=/y", "stages.s1.losses={ce: 1.0}"]
    folder = RunFolder(tmp_path / "run")
    folder.start(load_config(None, base + ["data.in_dist.class_table=camvid"]), resume=False)
    folder.check_config(load_config(None, base))  # null = segnet's own table, camvid
    with pytest.raises(RunFolderError, match=r"differs .* at \['data.in_dist.class_table'\]"):
        folder.check_config(load_config(None, base + ["data.in_dist.class_table=synthetic_streets"]))


def test_data_check_on_a_wrong_format_names_the_expected_layout(tmp_path, capsys):
    root, _ = write_wilddash(tmp_path / "wd")
    assert main(["data", "check", str(root), "--format", "cityscapes", "--splits", "val", "--workers", "0"]) == 1
    assert "leftImg8bit/val: folder not found; a Cityscapes root holds" in capsys.readouterr().out
    assert main(["data", "check", str(root), "--format", "kitti"]) == 2
    assert "unknown dataset format 'kitti'" in capsys.readouterr().err
    assert main(["data", "check", str(root), "--format", "wilddash", "--class-table", "cityscape"]) == 2
    assert "unknown class table 'cityscape'" in capsys.readouterr().err


def test_data_check_of_an_image_folder_gives_its_fixed_parts(tmp_path):
    from selseg.data.check import check_dataset
    from selseg.data.image_folder import UnlabelledImageFolder
    from tests.official_layouts import write_imagenet

    root = write_imagenet(tmp_path / "imagenet", synsets=4, per_synset=5) / "train"
    s = check_dataset(root, "images")["summary"]
    assert s["images"] == 20 and s["folders"] == 4 and s["sizes"] == {"30x40": 20}
    parts = s["parts (holdout_fraction 0.2)"]
    assert parts == {"train": len(UnlabelledImageFolder(root, "train")), "holdout": len(UnlabelledImageFolder(root, "holdout"))}


def test_data_check_decodes_every_image_by_default(tmp_path, capsys):
    from tests.fakedata import write_segnet_tree

    root = write_segnet_tree(tmp_path / "camvid", {"train": 3, "val": 1, "test": 1}, ext=".jpg")
    path = root / "train" / "f0001.jpg"
    path.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.85)])  # header intact, body cut
    assert main(["data", "check", str(root), "--format", "segnet", "--class-table", "synthetic_streets",
                 "--workers", "0"]) == 1
    out = capsys.readouterr().out
    assert "f0001.jpg: truncated or corrupt" in out
    assert main(["data", "check", str(root), "--format", "segnet", "--class-table", "synthetic_streets",
                 "--workers", "0", "--verify", "header"]) == 0  # the header alone looks fine
