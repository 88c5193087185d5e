"""One training over datasets labelled in tables of different coarseness (CamVid's 11 classes
beside IDD Lite's 7 level-1 classes): training ids, the partial-label cross-entropy, the
mixed datamodule, and the fixed parts of a split."""

import numpy as np
import pytest
import torch

from selseg.config import load_config
from selseg.conventions import IGNORE_INDEX, OOD, UNLABELLED_NOT_OOD
from selseg.data.class_map import get_class_map
from selseg.data.coarse_labels import LabelGroups
from selseg.data.datamodule import SelSegDataModule
from selseg.data.errors import DatasetError
from selseg.data.labelled import part_of
from selseg.losses.weighted_ce import weighted_cross_entropy
from selseg.training.module import initial_ood_target
from tests.fakedata import write_ood_folder, write_segnet_tree
from tests.official_layouts import write_idd

# IDD level-1 train id -> CamVid training id, written out by hand from the class map's YAML:
# one-member groups are the CamVid class; living things (pedestrian, bicyclist) = 11, roadside
# objects (pole, sign, fence) = 12, far objects (building, tree) = 13, in target-table order
IDD_TO_TRAINING = {0: 3, 1: 4, 2: 11, 3: 8, 4: 12, 5: 13, 6: 0}


def test_groups_of_the_camvid_to_idd_map():
    groups = LabelGroups.of(11, [get_class_map("camvid:idd_level1")])
    assert groups.groups == ((9, 10), (2, 6, 7), (1, 5)) and groups.num_ids == 14
    assert groups.names[2] == "far_objects (building+tree)"
    lookup = groups.lookup(get_class_map("camvid:idd_level1"), void_is_ood=False)
    assert {k: int(lookup[k]) for k in IDD_TO_TRAINING} == IDD_TO_TRAINING
    assert lookup[IGNORE_INDEX] == UNLABELLED_NOT_OOD
    assert groups.lookup(get_class_map("camvid:idd_level1"), void_is_ood=True)[IGNORE_INDEX] == IGNORE_INDEX
    counts = groups.pixel_counts(get_class_map("camvid:idd_level1"), torch.arange(1.0, 8.0))
    assert counts.tolist() == [7, 0, 0, 1, 2, 0, 0, 0, 4, 0, 0, 3, 5, 6]


def test_a_group_label_costs_minus_log_of_its_summed_probability():
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(2, 4, 3, 5))
    groups = ((1, 2), (0, 2, 3))
    target = rng.integers(0, 6, size=(2, 3, 5))
    target[0, 0, :2] = IGNORE_INDEX
    weights = np.array([1.0, 2.0, 0.5, 1.5, 3.0, 0.7])
    p = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    num = den = 0.0
    for b, y, x in np.ndindex(*target.shape):
        t = target[b, y, x]
        if t == IGNORE_INDEX:
            continue
        members = [t] if t < 4 else list(groups[t - 4])
        num += -weights[t] * np.log(p[b, members, y, x].sum())
        den += weights[t]
    got = weighted_cross_entropy(torch.tensor(logits), torch.tensor(target, dtype=torch.uint8),
                                 torch.tensor(weights), groups)
    assert got.item() == pytest.approx(num / den, rel=1e-5)
    # without group labels in the targets it is the plain weighted cross-entropy
    plain = torch.tensor(np.where(target >= 4, IGNORE_INDEX, target), dtype=torch.uint8)
    assert weighted_cross_entropy(torch.tensor(logits), plain, torch.tensor(weights), groups).item() == pytest.approx(
        weighted_cross_entropy(torch.tensor(logits), plain, torch.tensor(weights[:4])).item(), rel=1e-6)


MIXED = """
data:
  in_dist: {{format: segnet, root: {camvid}, class_table: camvid, weight: 1.0}}
  extra_in_dist: [{{format: idd_lite, root: {idd}, weight: 1.0, label_map: "camvid:idd_level1", void_is_ood: false,
                    val_split: null}}]
  ood: {{root: {ood}, part: all}}
  resize: null
  crop_size: [24, 24]
  hflip: false
  batch_size: 2
  num_workers: 0
  cache_frames: {cache}
stages:
  s1: {{losses: {{ce: 1.0}}, trainable: [encoder, seg_decoder]}}
"""


@pytest.fixture
def camvid_and_idd(tmp_path):
    camvid = write_segnet_tree(tmp_path / "camvid")  # raw ids 0-4 and 5: valid CamVid ids
    idd, raw = write_idd(tmp_path / "idd", size=(40, 48))
    ood = write_ood_folder(tmp_path / "ood")

    def config(cache: bool = False, **extra):
        path = tmp_path / "mixed.yaml"
        path.write_text(MIXED.format(camvid=camvid, idd=idd, ood=ood, cache=str(cache).lower()))
        cfg = load_config(path)
        for key, value in extra.items():
            cfg.data.extra_in_dist[0][key] = value
        return cfg
    return config, raw


@pytest.mark.parametrize("cache", [False, True])
def test_idd_frames_train_camvid_classes_through_their_groups(camvid_and_idd, tmp_path, cache):
    config, raw = camvid_and_idd
    dm = SelSegDataModule(config(cache).data, cache_dir=tmp_path / "cache")
    assert dm.label_groups.num_ids == 14 and len(dm.training_id_names) == 14
    # IDD's level-1 counts land at their training ids; CamVid's counts have no group pixels
    idd_counts = dm.dataset_pixel_counts[1]
    at_ids = torch.zeros(14, dtype=torch.float64)
    for level1, count in enumerate(idd_counts.tolist()):
        at_ids[IDD_TO_TRAINING[level1]] += count
    camvid_share = dm.dataset_pixel_counts[0].double() / dm.dataset_pixel_counts[0].sum()
    expected = 0.5 * torch.cat([camvid_share, torch.zeros(3, dtype=torch.float64)]) + 0.5 * at_ids / at_ids.sum()
    assert torch.allclose(dm.class_pixel_counts / dm.class_pixel_counts.sum(), expected)
    items = dm.training_items()
    n_camvid = len(dm.train_sets[0])
    for index in range(n_camvid, len(items)):
        item = items[index]
        name = dm.train_sets[1].name_of(dm.train_sets[1].pairs[index - n_camvid])
        # the crop's window is random: find it in the written map by matching its training ids
        written = np.vectorize(lambda r: UNLABELLED_NOT_OOD if r == 255 else IDD_TO_TRAINING[int(r)])(raw[name])
        seg = item["seg"].numpy()
        windows = [(y, x) for y in range(written.shape[0] - 23) for x in range(written.shape[1] - 23)
                   if np.array_equal(written[y:y + 24, x:x + 24], seg)]
        assert windows, name
    camvid_seg = torch.stack([items[i]["seg"] for i in range(n_camvid)])
    assert int(camvid_seg[camvid_seg != IGNORE_INDEX].max()) < 11  # CamVid's own ids, untouched
    # IDD's void is not OoD: unlabelled for both losses; CamVid's void stays OoD
    seg = torch.tensor([[UNLABELLED_NOT_OOD, IGNORE_INDEX, 13]], dtype=torch.uint8)
    assert initial_ood_target(seg, void_is_ood=True).tolist() == [[IGNORE_INDEX, OOD, 0]]


def test_a_label_map_that_does_not_fit_the_tables_is_refused(camvid_and_idd, tmp_path):
    config, _ = camvid_and_idd
    cfg = config(label_map="cityscapes:idd_level1")
    with pytest.raises(DatasetError, match=r"label_map cityscapes:idd_level1 must map data.in_dist's table 'camvid'"):
        SelSegDataModule(cfg.data)
    cfg = config(label_map=None)
    with pytest.raises(DatasetError, match=r"or a label_map from data.in_dist's table"):
        SelSegDataModule(cfg.data)


def test_the_zoo_parts_divide_sequences_and_train_part_keeps_the_others_out(tmp_path):
    shares = {name: 0 for name in ("zoo-train", "zoo-val", "zoo-test")}
    for i in range(20000):
        shares[part_of(f"seq{i}", division="zoo")] += 1
    assert shares["zoo-test"] / 20000 == pytest.approx(0.25, abs=0.01)
    assert shares["zoo-val"] / 20000 == pytest.approx(0.10, abs=0.01)
    sequences = {str(s): ["000001", "000002"] for s in range(12)}
    root, _ = write_idd(tmp_path / "idd", sequences, size=(40, 48))
    from selseg.data.formats import labelled_dataset

    ds = labelled_dataset("idd_lite", root, "train", None, None)
    parts = {p: {ds.group_of(x) for x in ds.part(p).pairs} for p in ("zoo-train", "zoo-val", "zoo-test")
             if any(part_of(s, division="zoo") == p for s in sequences)}
    assert set().union(*parts.values()) == set(sequences)
    assert all(parts[a].isdisjoint(parts[b]) for a in parts for b in parts if a != b)
    assert parts["zoo-train"] == {s for s in sequences if part_of(s, division="zoo") == "zoo-train"}
    # the default division is unchanged: a third of the groups in val
    assert part_of("0") == ("val" if __import__("zlib").crc32(b"part:0") % 10000 < 3333 else "test")


@pytest.mark.skipif(not __import__("pathlib").Path("../shared/data/idd-lite").is_dir(), reason="no IDD Lite here")
def test_the_zoo_test_part_of_idd_lite_holds_at_least_15_percent_of_its_frames():
    from selseg.data.formats import labelled_dataset

    ds = labelled_dataset("idd_lite", "../shared/data/idd-lite", "train", None, None)
    test, train = ds.part("zoo-test"), ds.part("zoo-train")
    assert len(test.pairs) / len(ds.pairs) >= 0.15
    assert not {ds.group_of(p) for p in test.pairs} & {ds.group_of(p) for p in train.pairs}
