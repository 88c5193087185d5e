"""Shifted test sets: corruptions checked against independent formulas, deterministic by seed,
labels untouched, the (corruption, severity) pairs dealt evenly, and the API / CLI refusing bad
arguments by name."""

import json
from collections import Counter

import numpy as np
import pytest
from PIL import Image
from skimage.color import rgb2hsv, rgb2lab

from selseg.api import ArgumentError, make_shifted_testset, preview_corruptions
from selseg.cli.main import main
from selseg.evaluation.corruptions import CORRUPTIONS, FAMILIES, corrupt, resolve_corruptions
from selseg.evaluation.shifted_testset import assignments
from tests.fakedata import write_segnet_tree


def _street(h=64, w=80, seed=0):
    return np.random.default_rng(seed).integers(30, 220, (h, w, 3), dtype=np.uint8)


@pytest.mark.parametrize("name", list(CORRUPTIONS))
def test_every_corruption_keeps_the_frame_size_and_is_reproducible(name):
    image = _street()
    once, again = corrupt(image, name, 3, seed=5), corrupt(image, name, 3, seed=5)
    assert once.shape == image.shape and once.dtype == np.uint8
    assert np.array_equal(once, again)
    assert not np.array_equal(once, image)
    state = np.random.get_state()[1].copy()
    corrupt(image, name, 2, seed=1)
    assert np.array_equal(np.random.get_state()[1], state)  # numpy's global generator is left as it was


def test_gaussian_noise_has_imagenet_c_standard_deviation():
    grey = np.full((128, 128, 3), 128, np.uint8)
    for severity, sigma in ((1, 0.08), (2, 0.12)):  # ImageNet-C's c for severities 1, 2
        diff = corrupt(grey, "gaussian_noise", severity, seed=3).astype(float) - 128
        assert diff.std() == pytest.approx(sigma * 255, rel=0.03)
    a, b = corrupt(grey, "gaussian_noise", 1, seed=3), corrupt(grey, "gaussian_noise", 1, seed=4)
    assert not np.array_equal(a, b)  # the seed draws the noise


def test_night_is_gamma_and_gain():
    image = _street()
    for severity in (1, 4):
        gamma, gain = 1 + 0.5 * severity, 1 - 0.1 * severity
        expected = np.round(np.clip(gain * (image / 255.0) ** gamma, 0, 1) * 255)
        assert np.abs(corrupt(image, "night", severity).astype(float) - expected).max() <= 1


def test_white_balance_shifts_cielab_b_by_eight_per_severity():
    grey = np.full((40, 40, 3), 120, np.uint8)
    for seed in range(4):
        shifted = rgb2lab(corrupt(grey, "white_balance", 2, seed=seed))
        b = shifted[..., 2].mean()
        assert abs(b) == pytest.approx(16, abs=0.8)  # +-8 * severity, warm or cold as the seed says
        assert abs(shifted[..., 0].mean() - rgb2lab(grey)[..., 0].mean()) < 1.5  # lightness kept


def test_hue_rotation_turns_the_hue_by_18_degrees_per_severity():
    red = np.zeros((40, 40, 3), np.uint8)
    red[..., 0], red[..., 1], red[..., 2] = 200, 60, 60
    for severity in (1, 3):
        hue = rgb2hsv(corrupt(red, "hue_rotation", severity, seed=0))[..., 0].mean()
        turned = min(hue, 1 - hue)  # red sits at hue 0: the turn either way
        assert turned == pytest.approx(severity / 20, abs=0.01)


def test_bad_frames_and_names_are_refused():
    with pytest.raises(ValueError, match="at least 32"):
        corrupt(np.zeros((20, 64, 3), np.uint8), "fog", 1)
    with pytest.raises(ValueError, match="uint8"):
        corrupt(np.zeros((64, 64, 3), np.float32), "fog", 1)
    with pytest.raises(ValueError, match="severity 6"):
        corrupt(_street(), "fog", 6)
    with pytest.raises(ValueError, match="unknown corruption 'fogg'"):
        corrupt(_street(), "fogg", 1)
    assert resolve_corruptions(["colour", "fog"]) == ["fog", "hue_rotation", "white_balance", "night"]
    assert resolve_corruptions(["all"]) == list(CORRUPTIONS)
    assert set(FAMILIES) == {"noise", "blur", "weather", "digital", "colour"}
    with pytest.raises(ValueError, match="unknown corruptions \\['rain'\\]"):
        resolve_corruptions(["rain", "noise"])


def test_pairs_are_dealt_evenly_and_distinct_within_a_frame():
    corruptions, severities = ["fog", "snow", "night"], [1, 3, 5]
    plan = assignments(50, corruptions, severities, copies=4, seed=2)
    assert all(len(mine) == 4 and len(set(mine)) == 4 for mine in plan)
    counts = Counter(pair for mine in plan for pair in mine)
    assert len(counts) == 9 and max(counts.values()) - min(counts.values()) <= 1
    assert plan == assignments(50, corruptions, severities, copies=4, seed=2)
    assert plan != assignments(50, corruptions, severities, copies=4, seed=3)
    every = assignments(2, corruptions, severities, copies=None, seed=0)
    assert every[0] == every[1] and len(every[0]) == 9
    with pytest.raises(ValueError, match="copies=10"):
        assignments(2, corruptions, severities, copies=10, seed=0)


@pytest.fixture
def source(tmp_path):
    return write_segnet_tree(tmp_path / "camvid", {"test": 3}, size=(40, 48))


def test_shifted_testset_from_a_dataset_split(source, tmp_path):
    out = make_shifted_testset(out=tmp_path / "shifted", in_dist=source, class_table="synthetic_streets",
                               split="test", corruptions=("noise", "fog"), severities=(2, 5), copies=3, seed=1)
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["frames"]) == 9 and manifest["class_table"]["name"] == "synthetic_streets"
    assert manifest["ignore_id"] == 255 and manifest["copies"] == 3
    for name, frame in manifest["frames"].items():
        assert name == f"{frame['source']}__{frame['corruption']}-s{frame['severity']}"
        assert frame["family"] == CORRUPTIONS[frame["corruption"]].family and frame["severity"] in (2, 5)
        assert frame["corruption"] in ("gaussian_noise", "shot_noise", "impulse_noise", "fog")
        image = np.asarray(Image.open(out / "images" / f"{name}.png"))
        label = np.asarray(Image.open(out / "labels" / f"{name}.png"))
        raw = np.asarray(Image.open(source / "testannot" / f"{frame['source']}.png"))
        assert image.shape == (40, 48, 3) and label.shape == (40, 48)
        # labels carry over: the same classes where the raw map has them (train ids = raw ids here)
        assert set(np.unique(label)) <= set(np.unique(raw)) | {255}
    # the same seed writes the same frames; another seed other noise
    again = make_shifted_testset(out=tmp_path / "again", in_dist=source, class_table="synthetic_streets",
                                 corruptions=("noise", "fog"), severities=(2, 5), copies=3, seed=1)
    for name in manifest["frames"]:
        assert (out / "images" / f"{name}.png").read_bytes() == (again / "images" / f"{name}.png").read_bytes()


def test_shifted_testset_from_a_labelled_folder_keeps_labels_and_manifest(source, tmp_path):
    folder = tmp_path / "pasted"
    (folder / "images").mkdir(parents=True)
    (folder / "labels").mkdir()
    rng = np.random.default_rng(0)
    for i in range(2):
        Image.fromarray(rng.integers(0, 255, (36, 50, 3), dtype=np.uint8)).save(folder / "images" / f"f{i}.png")
        Image.fromarray(rng.choice(np.array([0, 1, 254, 255], np.uint8), (36, 50))).save(folder / "labels" / f"f{i}.png")
    (folder / "manifest.json").write_text(json.dumps({"class_table": {"name": "x"}, "ood_id": 254, "ignore_id": 255}))
    out = make_shifted_testset(out=tmp_path / "shifted", images=folder / "images", labels=folder / "labels",
                               corruptions=("contrast",), severities=(1,))
    manifest = json.loads((out / "manifest.json").read_text())
    assert (manifest["class_table"], manifest["ood_id"], manifest["ignore_id"]) == ({"name": "x"}, 254, 255)
    for i in range(2):
        assert np.array_equal(np.asarray(Image.open(out / "labels" / f"f{i}__contrast-s1.png")),
                              np.asarray(Image.open(folder / "labels" / f"f{i}.png")))
    # at another size the labels are resized nearest-neighbour, the frames corrupted at that size
    small = make_shifted_testset(out=tmp_path / "small", images=folder / "images", labels=folder / "labels",
                                 corruptions=("contrast",), severities=(1,), resize=(32, 40))
    label = np.asarray(Image.open(small / "labels" / "f0__contrast-s1.png"))
    expected = np.asarray(Image.open(folder / "labels" / "f0.png").resize((40, 32), Image.NEAREST))
    assert np.array_equal(label, expected)
    assert np.asarray(Image.open(small / "images" / "f0__contrast-s1.png")).shape == (32, 40, 3)


def test_bad_arguments_name_themselves(source, tmp_path):
    out = tmp_path / "x"
    for kwargs, message in (
            ({"in_dist": source, "images": source / "test", "labels": source / "testannot"}, "give images and labels"),
            ({"in_dist": source, "severities": (0, 2)}, "severities"),
            ({"in_dist": source, "severities": (2, 2)}, "severities"),
            ({"in_dist": source, "corruptions": ("rain",)}, "corruptions: unknown corruptions \\['rain'\\]"),
            ({"in_dist": source, "corruptions": ("fog",), "severities": (1,), "copies": 2}, "copies=2"),
            ({"in_dist": source, "resize": (16, 64)}, "at least 32"),
            ({"images": tmp_path / "nope", "labels": tmp_path / "nope"}, "is not a folder")):
        with pytest.raises(ArgumentError, match=message):
            make_shifted_testset(out=out, class_table="synthetic_streets", **kwargs)


def test_cli_lists_previews_and_builds(source, tmp_path, capsys):
    assert main(["make-shifted-testset", "--list"]) == 0
    listed = capsys.readouterr().out.split("\n")
    assert len([line for line in listed if line.strip()]) == len(CORRUPTIONS)
    frame = next((source / "test").iterdir())
    png = tmp_path / "preview.png"
    assert main(["make-shifted-testset", "--preview", str(frame), "--preview-out", str(png),
                 "--corruptions", "fog", "night", "--severities", "1", "5"]) == 0
    assert Image.open(png).size[0] > Image.open(png).size[1]  # two rows of three tiles
    assert main(["make-shifted-testset", "--in-dist", str(source), "--class-table", "synthetic_streets",
                 "--corruptions", "blur", "--severities", "3", "--copies", "2", "--out", str(tmp_path / "s"),
                 "--quiet"]) == 0
    assert "wrote 6 shifted frames" in capsys.readouterr().out
    assert main(["make-shifted-testset", "--in-dist", str(source), "--corruptions", "rain",
                 "--out", str(tmp_path / "t")]) == 2
    assert "rain" in capsys.readouterr().err


CHECKPOINT = __import__("pathlib").Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt"


def test_grouped_evaluation_equals_evaluating_each_group_alone(tmp_path):
    import shutil

    from selseg.api import evaluate_checkpoint, select_hardest

    source = write_segnet_tree(tmp_path / "camvid", {"test": 4}, size=(40, 48))
    pool = make_shifted_testset(out=tmp_path / "pool", in_dist=source, class_table="synthetic_streets",
                                corruptions=("noise", "weather"), severities=(1, 4), copies=3, seed=0)
    pooled = evaluate_checkpoint(CHECKPOINT, images=pool / "images", labels=pool / "labels", group_by="family",
                                 score="max_softmax", out=tmp_path / "eval")
    manifest = json.loads((pool / "manifest.json").read_text())
    assert set(pooled.groups) == {"noise", "weather"}
    assert sum(g["images"] for g in pooled.groups.values()) == len(manifest["frames"]) == 12
    for family in ("noise", "weather"):
        alone = tmp_path / family
        for sub in ("images", "labels"):
            (alone / sub).mkdir(parents=True)
        for name, frame in manifest["frames"].items():
            if frame["family"] == family:
                for sub in ("images", "labels"):
                    shutil.copy2(pool / sub / f"{name}.png", alone / sub / f"{name}.png")
        single = evaluate_checkpoint(CHECKPOINT, images=alone / "images", labels=alone / "labels", score="max_softmax")
        group = pooled.group(family)
        assert group.miou == pytest.approx(single.miou, abs=1e-9)
        for scorer in ("max_softmax", "ood_decoder"):
            assert group.block(scorer)["coverage"]["miou_at"] == pytest.approx(
                single.block(scorer)["coverage"]["miou_at"], abs=1e-9)
            assert group.block(scorer)["coverage"]["aurc"] == pytest.approx(single.block(scorer)["coverage"]["aurc"])
    # read back from metrics.json, and the groups of a hardest-N subset come from the pool's manifest
    from selseg.evaluation.result import EvaluationResult

    assert EvaluationResult.read(tmp_path / "eval").groups == pooled.to_dict()["groups"]
    select_hardest(CHECKPOINT, images=pool / "images", labels=pool / "labels", count=5, out=tmp_path / "h.json",
                   copy_to=tmp_path / "hardest")
    hardest = evaluate_checkpoint(CHECKPOINT, images=tmp_path / "hardest" / "images",
                                  labels=tmp_path / "hardest" / "labels", group_by="severity")
    assert sum(g["images"] for g in hardest.groups.values()) == 5 and set(hardest.groups) <= {"1", "4"}
    with pytest.raises(ArgumentError, match="group_by='family'.*no manifest"):
        evaluate_checkpoint(CHECKPOINT, images=source / "test", labels=source / "testannot", group_by="family")
