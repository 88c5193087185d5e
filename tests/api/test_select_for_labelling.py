"""select-for-labelling: the queue's values against an independent computation on the same
network, the formats a labelling tool reads, and the refusals."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from selseg.api import ArgumentError, calibrate, select_for_labelling
from selseg.cli.main import main
from selseg.cli.select import SELECTION_RULES as CLI_RULES
from selseg.data.image_io import list_images, read_rgb
from selseg.evaluation.calibration import Calibration
from selseg.evaluation.frame_selection import SELECTION_RULES
from selseg.evaluation.scores import ALL_SCORERS
from selseg.model.checkpoint import load_checkpoint
from tests.fakedata import write_segnet_tree

CHECKPOINT = str(Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt")


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("al")
    seg = write_segnet_tree(tmp / "seg", {"train": 1, "val": 3, "test": 6})
    pool = tmp / "pool"
    for i, f in enumerate(list_images(seg / "test")):  # nested, as IDD's SEQ/ID_image.jpg
        (pool / f"seq{i % 2}").mkdir(parents=True, exist_ok=True)
        (pool / f"seq{i % 2}" / f.name).write_bytes(f.read_bytes())
    cal = tmp / "cal.json"
    calibrate(CHECKPOINT, images=seg / "val", labels=seg / "valannot", out=cal, ignore_id=5)  # synthetic void
    return pool, cal, tmp


def _independent(pool, score):
    model, _ = load_checkpoint(CHECKPOINT)
    out = {}
    with torch.no_grad():
        for f in list_images(pool, recursive=True):
            x = torch.from_numpy(read_rgb(f).transpose(2, 0, 1).copy())[None]
            out[f.relative_to(pool).as_posix()] = ALL_SCORERS[score](model.eval()(x))[0].double().numpy()
    return out


def test_the_cli_lists_every_rule():
    assert CLI_RULES == SELECTION_RULES


def test_rejected_share_and_mean_score_match_the_network(world, tmp_path):
    pool, cal, _ = world
    maps = _independent(pool, "max_softmax")
    t = Calibration.read(cal).coverage_threshold("max_softmax", 0.6)
    rows = select_for_labelling(CHECKPOINT, pool=pool, count=4, out=tmp_path / "q.csv", rule="rejected-share",
                                score="max_softmax", calibration=cal, coverage=0.6)
    shares = {n: float((m >= t).mean()) for n, m in maps.items()}
    expected = sorted(shares, key=lambda n: (-shares[n], -maps[n].mean(), n))[:4]
    assert [r["frame"] for r in rows] == expected
    assert all(r["value"] == pytest.approx(shares[r["frame"]], abs=1e-12) for r in rows)
    assert all(r["mean_score"] == pytest.approx(maps[r["frame"]].mean(), abs=1e-9) for r in rows)
    written = list(csv.DictReader(open(tmp_path / "q.csv")))
    assert [w["frame"] for w in written] == expected and [w["rank"] for w in written] == ["1", "2", "3", "4"]
    assert written[0]["rule"] == "rejected-share" and "/" in written[0]["frame"]  # the path under the pool


def test_rejected_share_without_calibration_takes_the_pools_own_threshold(world, tmp_path):
    pool, _, _ = world
    maps = _independent(pool, "max_softmax")  # frames of 40 x 48 < POOL_SAMPLE_PIXELS: every pixel
    t = float(np.quantile(np.concatenate([m.ravel() for m in maps.values()]), 0.7))
    rows = select_for_labelling(CHECKPOINT, pool=pool, count=6, out=tmp_path / "q.json", rule="rejected-share",
                                score="max_softmax", coverage=0.7)
    shares = {n: float((m >= t).mean()) for n, m in maps.items()}
    assert [r["frame"] for r in rows] == sorted(shares, key=lambda n: (-shares[n], -maps[n].mean(), n))
    assert all(r["value"] == pytest.approx(shares[r["frame"]], abs=1e-6) for r in rows)
    manifest = json.loads((tmp_path / "q.json").read_text())["manifest"]
    assert manifest["threshold_from"] == "pool" and manifest["threshold"] == pytest.approx(t, rel=1e-6)
    # about 30% of the pool's pixels are at or above its 70% quantile
    assert np.mean([shares[n] for n in maps]) == pytest.approx(0.3, abs=0.01)


def test_json_queue_exclusions_random_and_k_center(world, tmp_path):
    pool, _, _ = world
    names = sorted(_independent(pool, "ood_decoder"))
    rows = select_for_labelling(CHECKPOINT, pool=pool, count=10, out=tmp_path / "q.json", rule="mean-score",
                                score="ood_decoder", exclude=names[:2])
    assert len(rows) == 4 and not {r["frame"] for r in rows} & set(names[:2])
    data = json.loads((tmp_path / "q.json").read_text())
    assert data["of"] == 4 and data["manifest"]["excluded"] == 2 and data["queue"] == rows
    a = select_for_labelling(CHECKPOINT, pool=pool, count=6, out=tmp_path / "r1.csv", rule="random", seed=1)
    b = select_for_labelling(CHECKPOINT, pool=pool, count=6, out=tmp_path / "r2.csv", rule="random", seed=1)
    assert [r["frame"] for r in a] == [r["frame"] for r in b] and sorted(r["frame"] for r in a) == names
    k = select_for_labelling(CHECKPOINT, pool=pool, count=3, out=tmp_path / "k.csv", rule="k-center", candidates=2)
    top = [r["frame"] for r in select_for_labelling(CHECKPOINT, pool=pool, count=6, out=tmp_path / "m.csv",
                                                    rule="mean-score")]
    assert k[0]["frame"] == top[0] and {r["frame"] for r in k} <= set(top[:6])


def test_k_center_starts_from_the_candidate_farthest_from_the_labelled_frames(world, tmp_path):
    pool, _, _ = world
    model, _ = load_checkpoint(CHECKPOINT)
    feats = {}
    with torch.no_grad():  # pooled encoder features, by hand
        for f in list_images(pool, recursive=True):
            x = torch.from_numpy(np.ascontiguousarray(read_rgb(f).transpose(2, 0, 1)))[None]
            v = model(x, return_embeddings=True)["features"][0].mean(dim=(1, 2)).double().numpy()
            feats[str(f.relative_to(pool))] = v / np.linalg.norm(v)
    labelled = sorted(feats)[:2]
    k = select_for_labelling(CHECKPOINT, pool=pool, count=2, out=tmp_path / "k.csv", rule="k-center", candidates=2,
                             exclude=labelled)
    top = [r["frame"] for r in select_for_labelling(CHECKPOINT, pool=pool, count=4, out=tmp_path / "m.csv",
                                                    rule="mean-score", exclude=labelled)]
    farthest = max(top, key=lambda n: min(np.linalg.norm(feats[n] - feats[m]) for m in labelled))
    assert k[0]["frame"] == farthest and k[0]["value"] == pytest.approx(
        min(np.linalg.norm(feats[farthest] - feats[m]) for m in labelled), rel=1e-4)
    assert not set(r["frame"] for r in k) & set(labelled)


def test_refusals(world, tmp_path, capsys):
    pool, cal, _ = world
    with pytest.raises(ArgumentError, match="needs an ensemble"):
        select_for_labelling(CHECKPOINT, pool=pool, count=2, out=tmp_path / "q.csv", rule="mutual-information")
    with pytest.raises(ArgumentError, match="must end in .csv or .json"):
        select_for_labelling(CHECKPOINT, pool=pool, count=2, out=tmp_path / "q.txt", rule="random")
    with pytest.raises(ArgumentError, match="exclude: 1 frames are not in"):
        select_for_labelling(CHECKPOINT, pool=pool, count=2, out=tmp_path / "q.csv", rule="random", exclude=["nope.png"])
    with pytest.raises(ArgumentError, match="no max_softmax threshold for coverage 0.55"):
        select_for_labelling(CHECKPOINT, pool=pool, count=2, out=tmp_path / "q.csv", score="max_softmax",
                             calibration=cal, coverage=0.55)
    assert main(["select-for-labelling", str(pool), "--checkpoint", CHECKPOINT, "--count", "0", "--rule", "random",
                 "--out", str(tmp_path / "q.csv")]) == 2
    assert "count" in capsys.readouterr().err
    assert not (tmp_path / "q.csv").exists()
