"""A network scored in another class table through a class map: the grouped predictions and
scores against a by-hand computation, and the refusals."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

import selseg
from selseg.api.arguments import ArgumentError
from selseg.data.class_map import ClassMap
from selseg.data.class_table import SYNTHETIC_STREETS, ClassTable
from selseg.data.labelled_ood_folder import LabelledOoDFolder
from selseg.data.object_sources import ShapeSource
from selseg.evaluation.scores import ALL_SCORERS, SCORERS, energy_score, max_logit_score, max_softmax_score
from selseg.model.class_mapped import ClassMappedModel
from tests.fakedata import write_ood_folder, write_segnet_tree

CHECKPOINT = Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt"
COARSE = ClassTable("coarse", ("sky", "far", "ground", "vehicle"), (0, 1, 2, 3), (255,), ((9, 9, 9),) * 4)
TO_COARSE = ClassMap(SYNTHETIC_STREETS, COARSE, (0, 1, 2, 1, 3))  # building and vegetation -> far


@pytest.fixture(scope="module")
def coarse_set(tmp_path_factory):
    """A synthetic test folder (5 classes, OoD shapes pasted), its labels rewritten in COARSE."""
    tmp = tmp_path_factory.mktemp("mapped")
    frames, photos = write_segnet_tree(tmp / "id", {"train": 1, "val": 1, "test": 6}), write_ood_folder(tmp / "ood")
    fine = selseg.make_ood_testset(frames, out=tmp / "fine", class_table="synthetic_streets",
                                   shapes=ShapeSource(str(photos), part="all"))
    lookup = TO_COARSE.train_id_lookup()
    lookup[254] = 254  # the OoD id stays
    (tmp / "coarse" / "labels").mkdir(parents=True)
    for path in (fine / "labels").iterdir():
        Image.fromarray(lookup[np.asarray(Image.open(path))]).save(tmp / "coarse" / "labels" / path.name)
    shutil.copytree(fine / "images", tmp / "coarse" / "images")  # no manifest: it would name the fine table
    return tmp / "coarse" / "images", tmp / "coarse" / "labels"


def test_the_wrapper_groups_probabilities_and_keeps_the_rest():
    model, _ = selseg.load_checkpoint(CHECKPOINT)
    images = torch.randint(0, 255, (2, 3, 24, 32), dtype=torch.uint8)
    with torch.no_grad():
        native, mapped = model(images), ClassMappedModel(model, TO_COARSE).eval()(images)
    p = torch.softmax(native["seg_logits"], dim=1)
    grouped = torch.stack([p[:, 0], p[:, 1] + p[:, 3], p[:, 2], p[:, 4]], dim=1)
    assert torch.allclose(torch.softmax(mapped["seg_logits"], dim=1), grouped, atol=1e-5)
    assert torch.equal(mapped["native_seg_logits"], native["seg_logits"])
    assert torch.equal(mapped["ood_logits"], native["ood_logits"])
    # logit scores on the network's own logits; the native softmax scores as without the map
    assert torch.allclose(energy_score(mapped), energy_score(native))
    assert torch.allclose(max_logit_score(mapped), max_logit_score(native))
    assert torch.allclose(ALL_SCORERS["max_softmax_native"](mapped), max_softmax_score(native))
    assert torch.allclose(max_softmax_score(mapped), 1 - grouped.amax(1), atol=1e-5)
    with pytest.raises(KeyError, match="native_seg_logits"):
        ALL_SCORERS["max_softmax_native"](native)


def test_evaluation_in_the_target_table_matches_a_by_hand_count(coarse_set, tmp_path):
    images, labels = coarse_set
    result = selseg.evaluate_checkpoint(CHECKPOINT, images=images, labels=labels, label_map=TO_COARSE,
                                        out=tmp_path / "eval")
    assert set(result.scorers) == set(SCORERS) | {"max_softmax_native", "entropy_native"}
    assert result.manifest["class_table"] == "coarse"
    assert result.manifest["label_map"]["groups"]["far"] == ["building", "vegetation"]
    # by hand: argmax of the summed probabilities against the coarse labels, IoU per class
    model, _ = selseg.load_checkpoint(CHECKPOINT)
    data = LabelledOoDFolder(images, labels, 4)
    inter, union = np.zeros(4), np.zeros(4)
    for i in range(len(data)):
        item = data[i]
        with torch.no_grad():
            p = torch.softmax(model(item["image"][None])["seg_logits"], 1)[0]
        pred = torch.stack([p[0], p[1] + p[3], p[2], p[4]]).argmax(0).numpy()
        seg = item["seg"].numpy()
        valid = seg != 255
        for c in range(4):
            inter[c] += np.sum((pred == c) & (seg == c) & valid)
            union[c] += np.sum(((pred == c) | (seg == c)) & valid)
    present = union > 0
    assert result.miou == pytest.approx(float(np.mean(inter[present] / union[present])), abs=1e-6)
    # without the map the coarse ids read as fine ids of other classes: another mIoU
    plain = selseg.evaluate_checkpoint(CHECKPOINT, images=images, labels=labels)
    assert plain.miou != pytest.approx(result.miou)


def test_calibrations_belong_to_the_table_they_were_made_in(coarse_set, tmp_path):
    images, labels = coarse_set
    ckpt = tmp_path / "model.ckpt"
    shutil.copy2(CHECKPOINT, ckpt)
    plain = selseg.calibrate(ckpt, images=images, labels=labels, out=tmp_path / "plain.json")
    mapped = selseg.calibrate(ckpt, images=images, labels=labels, label_map=TO_COARSE, out=tmp_path / "mapped.json")
    assert mapped.class_table == "coarse" and "max_softmax_native" in mapped.scorers
    assert "max_softmax_native" not in plain.scorers
    with pytest.raises(ArgumentError, match="calibrated for class table 'synthetic_streets', the checkpoint has 'coarse'"):
        selseg.evaluate_checkpoint(ckpt, images=images, labels=labels, label_map=TO_COARSE, calibration=plain.path)
    result = selseg.evaluate_checkpoint(ckpt, images=images, labels=labels, label_map=TO_COARSE,
                                        calibration=mapped.path, score="max_softmax_native")
    assert result.score == "max_softmax_native" and result.block("max_softmax_native")["calibrated"] is not None


def test_a_map_from_another_table_is_refused(coarse_set):
    images, labels = coarse_set
    with pytest.raises(ArgumentError, match=r"trained on class table 'synthetic_streets', but the class map "
                                            r"camvid:idd_level1 maps the classes of 'camvid'"):
        selseg.evaluate_checkpoint(CHECKPOINT, images=images, labels=labels, label_map="camvid:idd_level1")
    with pytest.raises(ArgumentError, match=r"label_map: unknown class map 'camvid:kitti'"):
        selseg.select_hardest(CHECKPOINT, images=images, labels=labels, count=1, out="x.json", label_map="camvid:kitti")


def test_hardest_frames_in_the_target_table(coarse_set, tmp_path):
    images, labels = coarse_set
    rows = selseg.select_hardest(CHECKPOINT, images=images, labels=labels, count=2, out=tmp_path / "h.json",
                                 label_map=TO_COARSE)
    assert len(rows) == 2 and rows[0]["miou"] <= rows[1]["miou"]


def test_cli_label_map_errors_are_one_line(coarse_set, capsys):
    from selseg.cli.main import main

    images, labels = coarse_set
    code = main(["evaluate", "--checkpoint", str(CHECKPOINT), "--images", str(images), "--labels", str(labels),
                 "--label-map", "camvid:kitti", "--out", "unused", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "unknown class map 'camvid:kitti'" in err


def test_predict_writes_the_target_tables_ids(coarse_set, tmp_path):
    images, _ = coarse_set
    first = sorted(images.iterdir())[0]
    selseg.predict(CHECKPOINT, [first], out=tmp_path / "p", label_map=TO_COARSE, score="max_softmax_native",
                   threshold=0.5)
    ids = np.asarray(Image.open(tmp_path / "p" / f"{first.stem}_seg_ids.png"))
    model, _ = selseg.load_checkpoint(CHECKPOINT)
    image = torch.from_numpy(np.array(Image.open(first).convert("RGB"))).permute(2, 0, 1)[None]
    with torch.no_grad():
        out = model(image)
    p = torch.softmax(out["seg_logits"], 1)[0]
    assert np.array_equal(ids, torch.stack([p[0], p[1] + p[3], p[2], p[4]]).argmax(0).numpy())
    score = np.load(tmp_path / "p" / f"{first.stem}_ood.npy")
    assert np.allclose(score, max_softmax_score(out)[0].numpy(), atol=1e-5)  # the native classes' max-softmax
    with pytest.raises(ArgumentError, match="needs label_map"):
        selseg.predict(CHECKPOINT, [first], out=tmp_path / "q", score="max_softmax_native", threshold=0.5)
