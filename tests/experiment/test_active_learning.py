"""The active-learning loop on tiny data: rounds of labels chosen by each rule, the start network
fine-tuned on every frame labelled so far, each round's network choosing the next frames."""

import csv
import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from selseg.data.errors import DatasetError
from selseg.data.labelled import part_of
from selseg.experiment.active_learning import LoopPlan, publish_loop, run_active_learning
from tests.fakedata import SMALL_CPU, tiny_camvid_checkpoint
from tests.official_layouts import write_idd

ROOT = Path(__file__).parents[2]
# sequences 5 and 10 fall in the split's val part (the pool), 0 in its test part
POOL_SEQUENCES = {"5": ["000001", "000002", "000003", "000004"], "10": ["000001", "000002", "000003", "000004"]}
TEST_SEQUENCES = {"0": ["000007", "000008"]}


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("loop")
    assert {part_of(s) for s in POOL_SEQUENCES} == {"val"} and {part_of(s) for s in TEST_SEQUENCES} == {"test"}
    idd, raw = write_idd(tmp / "idd", {**POOL_SEQUENCES, **TEST_SEQUENCES}, size=(40, 48))
    pool = tmp / "pool"  # the val part as a test-set folder names its frames: SEQ_ID.jpg
    pool.mkdir()
    for seq, frames in POOL_SEQUENCES.items():
        for frame in frames:
            shutil.copy(idd / "leftImg8bit" / "train" / seq / f"{frame}_image.jpg", pool / f"{seq}_{frame}.jpg")
    checkpoint, ood = tiny_camvid_checkpoint(tmp / "camvid")
    return tmp, idd, raw, pool, checkpoint, ood


def plan_for(world, out, **kw):
    tmp, idd, _, pool, checkpoint, ood = world
    overrides = (f"data.in_dist.root={idd}", f"data.ood.root={ood}", "data.crop_size=[32,32]", "data.batch_size=4",
                 "stages.finetune.max_steps=2", "stages.finetune.checkpoint_every_n_steps=2", *SMALL_CPU)
    plan = LoopPlan(checkpoint=str(checkpoint), config=str(ROOT / "configs" / "camvid" / "finetune_idd.yaml"),
                    pool=str(pool), test_set=f"idd_lite:{idd}:train:test", out=str(out), rounds=(4, 6),
                    rules=("random", "rejected-share"), label_map="camvid:idd_level1", overrides=overrides,
                    bootstrap=20)
    return dataclasses.replace(plan, **kw)


def test_the_loop_labels_nested_sets_and_fine_tunes_on_exactly_them(world, tmp_path):
    _, _, raw, pool, checkpoint, _ = world
    rows = run_active_learning(plan_for(world, tmp_path / "al"), log=lambda *_: None)
    assert [(r["rule"], r["labelled"]) for r in rows] == [("start", 0), ("random", 4), ("random", 6),
                                                          ("rejected-share", 4), ("rejected-share", 6)]
    pool_names = sorted(p.name for p in pool.iterdir())
    for rule in ("random", "rejected-share"):
        seed = tmp_path / "al" / rule / "seed0"
        first = (seed / "labelled0004" / "labelled.txt").read_text().split()
        second = (seed / "labelled0006" / "labelled.txt").read_text().split()
        assert len(first) == 4 and second[:4] == first and len(set(second)) == 6 and set(second) <= set(pool_names)
        # round 2's frames were chosen by round 1's fine-tuned network, among the frames not yet labelled
        manifest = json.loads((seed / "labelled0006" / "queue.json").read_text())["manifest"]
        assert manifest["checkpoint"] == [str(seed / "labelled0004" / "run" / "checkpoints" / "finetune.ckpt")]
        assert manifest["excluded"] == 4
        # the start checkpoint is fine-tuned on exactly the labelled frames (their IDD pixel counts)
        stats = json.loads((seed / "labelled0006" / "run" / "class_stats.json").read_text())
        expected = np.bincount(np.concatenate([raw[Path(n).stem].ravel() for n in second]), minlength=256)[:7]
        assert stats["pixel_counts"] == expected.tolist()
        config = (seed / "labelled0006" / "run" / "config.yaml").read_text()
        assert f"init_checkpoint: {checkpoint}" in config
    start = json.loads((tmp_path / "al" / "start" / "eval" / "metrics.json").read_text())
    assert rows[0]["miou"] == start["seg"]["miou"] and start["manifest"]["image_count"] == 2
    written = list(csv.DictReader(open(tmp_path / "al" / "curves.csv")))
    assert [w["rule"] for w in written] == [r["rule"] for r in rows]
    assert float(written[1]["miou"]) == pytest.approx(rows[1]["miou"], abs=1e-6)
    assert (tmp_path / "al" / "curves.png").stat().st_size > 0
    written = publish_loop(tmp_path / "al", tmp_path / "pub")
    assert tmp_path / "pub" / "rejected-share" / "seed0" / "labelled0006.json" in written
    published = json.loads((tmp_path / "pub" / "rejected-share" / "seed0" / "labelled0006.json").read_text())
    assert published["seg"]["miou"] == pytest.approx(rows[-1]["miou"], abs=1e-12)
    assert (tmp_path / "pub" / "random" / "seed0" / "labelled0004.queue.json").is_file()
    assert json.loads((tmp_path / "pub" / "start.json").read_text())["seg"]["miou"] == rows[0]["miou"]


def test_a_finished_loop_is_not_run_again_and_its_rows_are_the_same(world, tmp_path):
    plan = plan_for(world, tmp_path / "al", rules=("random",), rounds=(4,))
    rows = run_active_learning(plan, log=lambda *_: None)
    ckpt = tmp_path / "al" / "random" / "seed0" / "labelled0004" / "run" / "checkpoints" / "finetune.ckpt"
    stamp = ckpt.stat().st_mtime_ns
    again = run_active_learning(plan, log=lambda *_: None)
    assert ckpt.stat().st_mtime_ns == stamp
    assert [(r["rule"], r["labelled"], r["miou"]) for r in again] == [(r["rule"], r["labelled"], r["miou"]) for r in rows]


def test_summary_only_gives_the_curves_of_the_finished_rounds_and_starts_nothing(world, tmp_path):
    plan = plan_for(world, tmp_path / "al", rules=("random",), rounds=(4,))
    with pytest.raises(DatasetError, match="start network is not evaluated"):
        run_active_learning(plan, log=lambda *_: None, summary_only=True)
    assert not (tmp_path / "al").exists()
    rows = run_active_learning(plan, log=lambda *_: None)
    # a plan with a further round and another seed: only the finished round of seed 0 is in the curves
    wider = dataclasses.replace(plan, rounds=(4, 6), seeds=(0, 1))
    again = run_active_learning(wider, log=lambda *_: None, summary_only=True)
    assert [(r["rule"], r["seed"], r["labelled"], r["miou"]) for r in again] == [
        (r["rule"], r["seed"], r["labelled"], r["miou"]) for r in rows]
    assert not (tmp_path / "al" / "random" / "seed1").exists()
    assert not (tmp_path / "al" / "random" / "seed0" / "labelled0006").exists()
    assert len(list(csv.DictReader(open(tmp_path / "al" / "curves.csv")))) == 2


def test_a_pool_that_holds_test_frames_or_too_few_frames_is_refused(world, tmp_path):
    _, idd, _, pool, _, _ = world
    mixed = tmp_path / "mixed"
    shutil.copytree(pool, mixed)
    shutil.copy(idd / "leftImg8bit" / "train" / "0" / "000007_image.jpg", mixed / "0_000007.jpg")
    with pytest.raises(DatasetError, match="1 frames of the pool are frames of the test set"):
        run_active_learning(plan_for(world, tmp_path / "a", rounds=(4,), pool=str(mixed)))
    with pytest.raises(DatasetError, match="8 frames, fewer than the last round's 9"):
        run_active_learning(plan_for(world, tmp_path / "b", rounds=(4, 9)))
    with pytest.raises(ValueError, match="increasing"):
        run_active_learning(plan_for(world, tmp_path / "c", rounds=(4, 4)))


def test_curve_points_average_the_seeds_and_their_bars_hold_every_seeds_interval():
    from selseg.experiment.active_learning import curve_points

    rows = [{"labelled": 25, "seed": 0, "miou": 0.40, "miou_lo": 0.39, "miou_hi": 0.41},
            {"labelled": 25, "seed": 1, "miou": 0.46, "miou_lo": 0.44, "miou_hi": 0.48},  # mean 0.43: above seed 0's
            {"labelled": 50, "seed": 1, "miou": 0.50, "miou_lo": None, "miou_hi": None}]  # one seed, no interval
    xs, mean, below, above = curve_points(rows, "miou")
    assert xs == [25, 50]
    assert mean == pytest.approx([0.43, 0.50])
    assert below == pytest.approx([0.43 - 0.39, 0.0]) and above == pytest.approx([0.48 - 0.43, 0.0])
