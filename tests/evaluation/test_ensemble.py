"""Ensembles of checkpoints: mean probabilities, mutual information and the OoD spread against
a by-hand computation, and the refusals."""

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

import selseg
from selseg.api.arguments import ArgumentError
from selseg.data.labelled_ood_folder import LabelledOoDFolder
from selseg.data.object_sources import ShapeSource
from selseg.evaluation.scores import ENSEMBLE_SCORERS, SCORERS, energy_score
from selseg.model.checkpoint import read_checkpoint
from selseg.model.ensemble import Ensemble
from tests.fakedata import write_ood_folder, write_segnet_tree

CHECKPOINT = Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt"


@pytest.fixture(scope="module")
def members(tmp_path_factory):
    """The fixture checkpoint, a copy of it under another name, and a perturbed one."""
    tmp = tmp_path_factory.mktemp("ensemble")
    shutil.copy2(CHECKPOINT, tmp / "a.ckpt")
    shutil.copy2(CHECKPOINT, tmp / "a_copy.ckpt")
    ckpt = read_checkpoint(CHECKPOINT)
    gen = torch.Generator().manual_seed(0)
    ckpt["state_dict"] = {k: v + 0.05 * torch.randn(v.shape, generator=gen) if v.is_floating_point() and v.ndim > 1
                          else v for k, v in ckpt["state_dict"].items()}
    torch.save(ckpt, tmp / "b.ckpt")
    other = read_checkpoint(CHECKPOINT)
    other["selseg"]["class_table"] = {**other["selseg"]["class_table"], "name": "other",
                                      "class_names": ["a", "b", "c", "d", "e"]}
    torch.save(other, tmp / "other.ckpt")
    frames, photos = write_segnet_tree(tmp / "id", {"train": 1, "val": 1, "test": 5}), write_ood_folder(tmp / "ood")
    folder = selseg.make_ood_testset(frames, out=tmp / "set", class_table="synthetic_streets",
                                     shapes=ShapeSource(str(photos), part="all"))
    return tmp, folder / "images", folder / "labels"


def test_the_ensemble_averages_probabilities_and_measures_disagreement(members):
    tmp, _, _ = members
    a, _ = selseg.load_checkpoint(tmp / "a.ckpt")
    b, _ = selseg.load_checkpoint(tmp / "b.ckpt")
    images = torch.randint(0, 255, (2, 3, 24, 32), dtype=torch.uint8)
    with torch.no_grad():
        oa, ob, oe = a(images), b(images), Ensemble([a, b]).eval()(images)
    pa, pb = torch.softmax(oa["seg_logits"], 1), torch.softmax(ob["seg_logits"], 1)
    mean = (pa + pb) / 2
    assert torch.allclose(torch.softmax(oe["seg_logits"], 1), mean, atol=1e-5)

    def entropy(p):
        return -(p * p.clamp_min(1e-12).log()).sum(1)

    mi = (entropy(mean) - (entropy(pa) + entropy(pb)) / 2) / math.log(5)
    assert torch.allclose(oe["mutual_information"], mi.clamp(0, 1), atol=1e-5) and mi.max() > 1e-4
    qa, qb = torch.sigmoid(oa["ood_logits"][:, 0]), torch.sigmoid(ob["ood_logits"][:, 0])
    assert torch.allclose(torch.sigmoid(oe["ood_logits"][:, 0]), (qa + qb) / 2, atol=1e-5)
    assert torch.allclose(oe["ood_spread"], (qa - qb).abs(), atol=1e-5)  # 2 x std of two values
    # the logit scores take the mean logits
    assert torch.allclose(energy_score(oe), energy_score({"seg_logits": (oa["seg_logits"] + ob["seg_logits"]) / 2}))
    with torch.no_grad():
        same = Ensemble([a, a]).eval()(images)
    assert float(same["mutual_information"].max()) < 1e-5 and float(same["ood_spread"].max()) < 1e-6


def test_an_ensemble_is_evaluated_like_one_network(members, tmp_path):
    tmp, images, labels = members
    both = selseg.evaluate_checkpoint([tmp / "a.ckpt", tmp / "b.ckpt"], images=images, labels=labels,
                                      score="mutual_information", out=tmp_path / "e")
    assert set(both.scorers) == set(SCORERS) | set(ENSEMBLE_SCORERS)
    assert both.manifest["checkpoint"] == [str(tmp / "a.ckpt"), str(tmp / "b.ckpt")] and both.manifest["seed"] is None
    # by hand: the argmax of the mean probabilities
    a, _ = selseg.load_checkpoint(tmp / "a.ckpt")
    b, _ = selseg.load_checkpoint(tmp / "b.ckpt")
    data = LabelledOoDFolder(images, labels, 5)
    inter, union = np.zeros(5), np.zeros(5)
    for i in range(len(data)):
        item = data[i]
        with torch.no_grad():
            p = (torch.softmax(a(item["image"][None])["seg_logits"], 1) + torch.softmax(b(item["image"][None])["seg_logits"], 1))
        pred, seg = p[0].argmax(0).numpy(), item["seg"].numpy()
        for c in range(5):
            inter[c] += np.sum((pred == c) & (seg == c) & (seg != 255))
            union[c] += np.sum(((pred == c) | (seg == c)) & (seg != 255))
    assert both.miou == pytest.approx(float(np.mean(inter[union > 0] / union[union > 0])), abs=1e-6)
    # two copies of one network: the network's own numbers, no disagreement
    alone = selseg.evaluate_checkpoint(tmp / "a.ckpt", images=images, labels=labels)
    twice = selseg.evaluate_checkpoint([tmp / "a.ckpt", tmp / "a_copy.ckpt"], images=images, labels=labels)
    assert twice.miou == pytest.approx(alone.miou)
    assert twice.block("max_softmax")["coverage"]["aurc"] == pytest.approx(alone.block("max_softmax")["coverage"]["aurc"],
                                                                           abs=1e-3)


def test_ensemble_refusals(members, tmp_path):
    tmp, images, labels = members
    folder = dict(images=images, labels=labels)
    with pytest.raises(ArgumentError, match=r"other.ckpt segments 'other' \['a', 'b', 'c', 'd', 'e'\]: the members "
                                            r"must segment the same classes"):
        selseg.evaluate_checkpoint([tmp / "a.ckpt", tmp / "other.ckpt"], **folder)
    with pytest.raises(ArgumentError, match="given twice"):
        selseg.evaluate_checkpoint([tmp / "a.ckpt", tmp / "a.ckpt"], **folder)
    with pytest.raises(ArgumentError, match="give several checkpoints"):
        selseg.evaluate_checkpoint(tmp / "a.ckpt", **folder, score="mutual_information")
    with pytest.raises(ArgumentError, match="needs out"):
        selseg.calibrate([tmp / "a.ckpt", tmp / "b.ckpt"], **folder)
    cal = selseg.calibrate([tmp / "a.ckpt", tmp / "b.ckpt"], **folder, out=tmp_path / "ens.json")
    assert "mutual_information" in cal.scorers and cal.checkpoint.endswith("b.ckpt")


def test_cli_takes_several_checkpoints(members, tmp_path, capsys):
    from selseg.cli.main import main

    tmp, images, labels = members
    assert main(["evaluate", "--checkpoint", str(tmp / "a.ckpt"), str(tmp / "b.ckpt"), "--images", str(images),
                 "--labels", str(labels), "--score", "mutual_information", "--out", str(tmp_path / "e"),
                 "--quiet"]) == 0
    result = selseg.EvaluationResult.read(tmp_path / "e")
    assert result.score == "mutual_information" and len(result.manifest["checkpoint"]) == 2
    code = main(["evaluate", "--checkpoint", str(tmp / "a.ckpt"), str(tmp / "other.ckpt"), "--images", str(images),
                 "--labels", str(labels), "--out", str(tmp_path / "f"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "must segment the same classes" in err


def test_predict_refuses_an_ensemble(members, tmp_path):
    tmp, images, _ = members
    with pytest.raises(ArgumentError, match="export an ensemble of several as one graph"):
        selseg.predict([tmp / "a.ckpt", tmp / "b.ckpt"], [images], out=tmp_path / "p")
    with pytest.raises(ArgumentError, match="a score of an ensemble"):
        selseg.predict(tmp / "a.ckpt", [images], out=tmp_path / "p", score="mutual_information", threshold=0.5)


def test_test_time_augmentation_averages_the_views(members, tmp_path):
    from selseg.model.ensemble import TestTimeAugmentation

    tmp, images, labels = members
    a, _ = selseg.load_checkpoint(tmp / "a.ckpt")
    x = torch.randint(0, 255, (1, 3, 24, 32), dtype=torch.uint8)
    with torch.no_grad():
        out = TestTimeAugmentation(a, (1.0, 0.5), flip=True).eval()(x)
        views = []
        for scale in (1.0, 0.5):
            small = x if scale == 1.0 else torch.nn.functional.interpolate(
                x.float(), scale_factor=scale, mode="bilinear", align_corners=False).round().clamp(0, 255).to(torch.uint8)
            for mirrored in (False, True):
                logits = a(small.flip(-1) if mirrored else small)["seg_logits"]
                logits = logits.flip(-1) if mirrored else logits
                logits = torch.nn.functional.interpolate(logits, size=(24, 32), mode="bilinear", align_corners=False)
                views.append(torch.softmax(logits, 1))
    assert torch.allclose(torch.softmax(out["seg_logits"], 1), torch.stack(views).mean(0), atol=1e-5)
    assert float(out["mutual_information"].max()) > 0
    result = selseg.evaluate_checkpoint(tmp / "a.ckpt", images=images, labels=labels, tta_flip=True,
                                        score="mutual_information")
    assert result.manifest["tta"] == {"scales": [1.0], "flip": True}
    with pytest.raises(ArgumentError, match="alone is one view"):
        selseg.evaluate_checkpoint(tmp / "a.ckpt", images=images, labels=labels, tta_scales=(1.0,))
    with pytest.raises(ArgumentError, match="needs out"):
        selseg.calibrate(tmp / "a.ckpt", images=images, labels=labels, tta_flip=True)
