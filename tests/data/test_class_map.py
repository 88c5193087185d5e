"""Class maps between class tables: the shipped ones against the datasets' own hierarchies,
their checks, and the grouping of probabilities and labels."""

import numpy as np
import pytest
import torch

from selseg.conventions import IGNORE_INDEX
from selseg.data.class_map import ClassMap, class_map_names, get_class_map, read_class_map
from selseg.data.class_table import CAMVID, IDD_LEVEL1, IDD_LEVEL3, SYNTHETIC_STREETS, ClassTable
from selseg.data.errors import DatasetError


def test_the_shipped_maps_load():
    assert set(class_map_names()) >= {"camvid:idd_level1", "cityscapes:idd_level1", "cityscapes:camvid",
                                      "idd_level3:idd_level1"}
    for name in class_map_names():
        cmap = get_class_map(name)
        assert cmap.name == name and len(cmap.assignment) == cmap.source.num_classes


def test_idd_level3_to_level1_is_idds_own_hierarchy():
    # IDD's label table: level-3 ids 0-1 drivable, 2-3 non-drivable, 4-5 living things, 6-12
    # vehicles, 13-21 roadside objects, 22-24 far objects, 25 sky
    level1 = [0, 0, 1, 1, 2, 2] + [3] * 7 + [4] * 9 + [5] * 3 + [6]
    assert get_class_map("idd_level3:idd_level1").assignment == tuple(level1)
    assert IDD_LEVEL3.num_classes == 26 and IDD_LEVEL1.num_classes == 7


def test_camvid_to_idd():
    groups = get_class_map("camvid:idd_level1").groups()
    assert groups["drivable"] == ["road"] and groups["non_drivable"] == ["pavement"]
    assert set(groups["far_objects"]) == {"building", "tree"}
    assert set(groups["roadside_objects"]) == {"pole", "sign_symbol", "fence"}
    assert set(groups["living_things"]) == {"pedestrian", "bicyclist"} and "void" not in groups
    assert get_class_map("cityscapes:camvid").groups()["void"] == ["terrain"]


def _write(tmp_path, text):
    path = tmp_path / "m.yaml"
    path.write_text(text)
    return path


def test_a_map_file_is_checked_when_loaded(tmp_path):
    full = {"sky": "sky", "building": "far_objects", "road": "drivable", "vegetation": "far_objects", "car": "vehicles"}

    def text(mapping, target="idd_level1"):
        return f"source: synthetic_streets\ntarget: {target}\nmap:\n" + "".join(f"  {k}: {v}\n" for k, v in mapping.items())

    with pytest.raises(DatasetError, match=r"unmapped: \['car'\]"):
        read_class_map(_write(tmp_path, text({k: v for k, v in full.items() if k != "car"})))
    with pytest.raises(DatasetError, match=r"not classes of 'synthetic_streets': \['truck'\]"):
        read_class_map(_write(tmp_path, text({**full, "truck": "vehicles"})))
    with pytest.raises(DatasetError, match=r"\['lorries'\] are not classes of 'idd_level1'"):
        read_class_map(_write(tmp_path, text({**full, "car": "lorries"})))
    # three IDD classes receive nothing from these five: refused (their IoU would be 0)
    with pytest.raises(DatasetError, match=r"target classes \['non_drivable', 'living_things', 'roadside_objects'\] receive no"):
        read_class_map(_write(tmp_path, text(full)))
    with pytest.raises(DatasetError, match=r"unknown class table 'kitti'"):
        read_class_map(_write(tmp_path, text(full, target="kitti")))
    with pytest.raises(DatasetError, match="exactly the keys source, target and map"):
        read_class_map(_write(tmp_path, "source: camvid\ntarget: idd_level1\n"))
    with pytest.raises(DatasetError, match="not a YAML class map"):
        read_class_map(_write(tmp_path, "map: [unclosed\n"))
    with pytest.raises(DatasetError, match=r"unknown class map 'camvid:kitti'; known: \["):
        get_class_map("camvid:kitti")


COARSE = ClassTable("coarse", ("sky", "far", "ground", "vehicle"), (0, 1, 2, 3), (255,), ((0, 0, 0),) * 4)


def test_probabilities_are_summed_per_group():
    cmap = ClassMap(SYNTHETIC_STREETS, COARSE, (0, 1, 2, 1, 3))  # building and vegetation -> far
    p = torch.softmax(torch.randn(2, 5, 3, 4), dim=1)
    q = cmap.map_probabilities(p)
    by_hand = torch.stack([p[:, 0], p[:, 1] + p[:, 3], p[:, 2], p[:, 4]], dim=1)
    assert torch.allclose(q, by_hand, atol=1e-6)


def test_a_void_source_class_drops_out_and_the_rest_is_renormalised():
    cmap = ClassMap(SYNTHETIC_STREETS, ClassTable("three", ("sky", "far", "ground"), (0, 1, 2), (255,), ((0, 0, 0),) * 3),
                    (0, 1, 2, 1, -1))  # car: void
    p = torch.softmax(torch.randn(1, 5, 2, 2), dim=1)
    kept = torch.stack([p[:, 0], p[:, 1] + p[:, 3], p[:, 2]], dim=1)
    assert torch.allclose(cmap.map_probabilities(p), kept / kept.sum(1, keepdim=True), atol=1e-6)
    lookup = cmap.train_id_lookup()
    labels = np.array([[0, 1, 2], [3, 4, IGNORE_INDEX]], np.uint8)
    assert lookup[labels].tolist() == [[0, 1, 2], [1, IGNORE_INDEX, IGNORE_INDEX]]
    assert cmap.groups()["void"] == ["car"]


def test_camvid_map_covers_every_camvid_class():
    cmap = get_class_map("camvid:idd_level1")
    assert cmap.source == CAMVID and all(a >= 0 for a in cmap.assignment)
    assert torch.equal(cmap.matrix().sum(0), torch.ones(11))  # each source class in exactly one group
