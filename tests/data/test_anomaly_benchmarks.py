"""The benchmark suites read their published layouts: the frames and names the toolkit would
take, the label values turned into 0 / 1 / 255 as the toolkit turns them, and clear errors."""

import numpy as np
import pytest

from selseg.data.anomaly_benchmarks import (LAF_KNOWN_OBJECTS, LAF_TEST_UNLABELLED, SUITE_NAMES, SUITES,
                                            BenchmarkFrames, LabelValues, folder_suite, suite_named)
from selseg.data.errors import DatasetError
from tests.anomaly_layouts import (laf_ids, write_anomaly_folder, write_fishyscapes_laf, write_fishyscapes_static,
                                   write_lost_and_found, write_road_anomaly, write_smiyc_anomaly, write_smiyc_obstacle)


def _expected(label, in_dist, anomaly):
    out = np.full(label.shape, 255, np.uint8)
    out[np.isin(label, in_dist)] = 0
    out[np.isin(label, anomaly)] = 1
    return out


def _targets(suite, frames):
    data = BenchmarkFrames(suite, frames)
    return {item["name"]: item for item in (data[i] for i in range(len(data)))}


def test_the_cli_lists_every_suite():
    from selseg.cli.benchmark import BENCHMARK_SUITES

    assert BENCHMARK_SUITES == SUITE_NAMES


def test_anomaly_track_validation_frames_are_scored_and_test_frames_only_listed(tmp_path):
    root, labels = write_smiyc_anomaly(tmp_path)
    suite = SUITES["smiyc-anomaly"]
    frames = suite.find_frames(root)
    assert [f.name for f in frames] == ["test0000", "test0001", "validation0000", "validation0001", "validation0002"]
    assert [f.name for f in frames if f.label is None] == ["test0000", "test0001"]
    items = _targets(suite, frames)
    assert sorted(items) == sorted(labels)
    for name, label in labels.items():
        assert np.array_equal(items[name]["ood_target"].numpy(), label)  # already 0 / 1 / 255
        assert (items[name]["seg"] == 255).all()  # no classes
        assert items[name]["image"].shape == (3, *label.shape)
    assert suite.component_sizes == (500, 100) and suite.persistence_name == "AnomalyTrack-all"


def test_obstacle_track_validation_is_the_toolkits(tmp_path):
    root, _ = write_smiyc_obstacle(tmp_path)
    frames = SUITES["smiyc-obstacle"].find_frames(root)
    scored = sorted(f.name for f in frames if f.label is not None)
    # validation_19 and validation_21.._29 are dropped by the toolkit; another scene is not validation
    assert scored == ["validation_1", "validation_2"]
    assert SUITES["smiyc-obstacle"].component_sizes == (50, 10)


def test_lost_and_found_no_known_drops_the_toolkits_frames(tmp_path):
    root, labels = write_lost_and_found(tmp_path)
    suite = SUITES["smiyc-laf-noknown"]
    frames = suite.find_frames(root)
    ids = laf_ids(1203)
    expected = [fid for i, fid in enumerate(ids) if i not in LAF_TEST_UNLABELLED and not fid.startswith(LAF_KNOWN_OBJECTS)]
    assert [f.name for f in frames] == expected
    assert ids[17] not in [f.name for f in frames] and len(expected) < 1203 - 17
    name = frames[0].name
    target = _targets(suite, frames[:1])[name]["ood_target"].numpy()
    assert np.array_equal(target, _expected(labels[name], [1], list(range(2, 201))))
    assert (target[0] == 255).all() and target[2, 0] == 255 and (target[1, 1:3] == 1).all()
    assert suite.persistence_name == "LostAndFound-test"


def test_lost_and_found_of_another_size_is_refused(tmp_path):
    root, _ = write_lost_and_found(tmp_path, count=20)
    with pytest.raises(DatasetError, match="20 frames, but Lost & Found's test split has 1203"):
        SUITES["smiyc-laf-noknown"].find_frames(root)


def test_road_anomaly_labels_two_as_anomaly(tmp_path):
    root, labels = write_road_anomaly(tmp_path)
    suite = SUITES["road-anomaly"]
    items = _targets(suite, suite.find_frames(root))
    assert sorted(items) == sorted(labels)
    for name, label in labels.items():
        target = items[name]["ood_target"].numpy()
        assert np.array_equal(target, _expected(label, [0], [2])) and set(np.unique(target)) == {0, 1}


def test_fishyscapes_labels_find_their_lost_and_found_images(tmp_path):
    root, labels = write_fishyscapes_laf(tmp_path / "fishy", tmp_path / "laf")
    suite = SUITES["fishyscapes-laf"]
    frames = suite.find_frames(root, images_root=tmp_path / "laf")
    assert [f.name for f in frames] == ["0000", "0001", "0002"]
    assert frames[0].image.name == "04_Maurener_Weg_8_000000_000030_leftImg8bit.png"
    items = _targets(suite, frames)
    assert all(np.array_equal(items[n]["ood_target"].numpy(), labels[n]) for n in labels)
    with pytest.raises(DatasetError, match="needs the Lost & Found images"):
        suite.find_frames(root)
    next((tmp_path / "laf").rglob("*Maurener*_leftImg8bit.png")).unlink()
    with pytest.raises(DatasetError, match="04_Maurener_Weg_8_000000_000030 is not under"):
        suite.find_frames(root, images_root=tmp_path / "laf")


def test_fishyscapes_static_frames_are_cityscapes_frames_plus_their_overlays(tmp_path):
    root, labels, images = write_fishyscapes_static(tmp_path / "fs_val_v3", tmp_path / "cityscapes")
    suite = SUITES["fishyscapes-static"]
    frames = suite.find_frames(root, images_root=tmp_path / "cityscapes")
    assert [f.name for f in frames] == ["0000", "0001", "0002"]
    assert frames[1].image.name == "lindau_000012_000019_leftImg8bit.png"
    assert frames[1].overlay.name == "0001_lindau_000012_000019_rgb.npz"
    items = _targets(suite, frames)
    for name in labels:
        assert np.array_equal(items[name]["ood_target"].numpy(), labels[name])
        # the overlay is added and clipped: pixels off the object are the Cityscapes frame's own
        assert np.array_equal(items[name]["image"].numpy().transpose(1, 2, 0), images[name])
    with pytest.raises(DatasetError, match="needs the Cityscapes images"):
        suite.find_frames(root)
    np.savez(root / "0002_munster_000087_000019_rgb.npz", rgb=np.zeros((3, 3, 3), np.int16))
    with pytest.raises(DatasetError, match="overlay is \\(3, 3, 3\\) but its image"):
        _targets(suite, suite.find_frames(root, images_root=tmp_path / "cityscapes"))
    (root / "0002_munster_000087_000019_rgb.npz").unlink()
    with pytest.raises(DatasetError, match="no overlay 0002_\\*_rgb.npz beside it"):
        suite.find_frames(root, images_root=tmp_path / "cityscapes")


def test_folder_suite_takes_explicit_values(tmp_path):
    root, labels = write_anomaly_folder(tmp_path, values={"in": 7, "anomaly": 3, "void": 9})
    suite = folder_suite(in_dist=(7,), anomaly=(3,))
    items = _targets(suite, suite.find_frames(root))
    for name, label in labels.items():
        assert np.array_equal(items[name]["ood_target"].numpy(), _expected(label, [7], [3]))


def test_bad_layouts_and_values_are_named(tmp_path):
    with pytest.raises(DatasetError, match="dataset_AnomalyTrack: folder not found"):
        SUITES["smiyc-anomaly"].find_frames(tmp_path)
    (tmp_path / "frames").mkdir()
    with pytest.raises(DatasetError, match="no frames found"):
        SUITES["road-anomaly"].find_frames(tmp_path)
    with pytest.raises(ValueError, match="both in-distribution and anomalous"):
        LabelValues((0, 1), (1,))
    with pytest.raises(KeyError, match="no benchmark suite 'smiyc'"):
        suite_named("smiyc")
    root, labels = write_road_anomaly(tmp_path / "ra", names=("a",))
    from PIL import Image

    Image.fromarray(np.zeros((5, 5), np.uint8)).save(root / "frames" / "a.labels" / "labels_semantic.png")
    with pytest.raises(DatasetError, match=r"label is 5x5 but its image .*a\.jpg is 32x24"):
        BenchmarkFrames(SUITES["road-anomaly"], SUITES["road-anomaly"].find_frames(root))[0]
