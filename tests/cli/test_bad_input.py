"""Bad sizes, counts and fractions on every command: a one-line error naming the argument and
exit code 2, before a checkpoint or dataset is read; extreme values that pass validation train
(a step per stage) without a traceback."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import pytest

from selseg.cli.main import main
from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree

DEMO = str(resources.files("selseg") / "configs" / "demo.yaml")
CHECKPOINT = str(Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt")  # 5 classes
NOWHERE = "/nonexistent/selseg/model.ckpt"  # argument checks come before the checkpoint is read
FOLDER = str(Path(CHECKPOINT).parent)  # a folder that exists (checks that need the network come after the paths')
WRITABLE = "/tmp/selseg-never-written/o"  # an output the checks accept (the command stops before writing it)

EVALUATE = ["evaluate", "--checkpoint", NOWHERE, "--images", "/nonexistent/i", "--labels", "/nonexistent/l", "--out", "/nonexistent/o"]
CALIBRATE = ["calibrate", "--checkpoint", NOWHERE, "--images", "/nonexistent/i", "--labels", "/nonexistent/l"]
PREDICT = ["predict", "--checkpoint", NOWHERE, "/nonexistent/images", "--out", "/nonexistent/p"]
HARDEST = ["select-hardest", "--checkpoint", NOWHERE, "--images", "/nonexistent/i", "--labels", "/nonexistent/l",
           "--out", "/nonexistent/h.json"]
EXPORT = ["export", "--checkpoint", NOWHERE, "--out", "/nonexistent/m.onnx"]
TESTSET = ["make-ood-testset", "--in-dist", "/nonexistent/d", "--cutouts", "/nonexistent/c", "--out", "/nonexistent/t"]

CASES = [
    (EVALUATE + ["--resize", "0", "0"], "resize=[0, 0] must be two positive sizes"),
    (["evaluate", "--checkpoint", NOWHERE, "--images", "/nonexistent/i", "--out", "/nonexistent/o"],
     "(--test-set FORMAT:ROOT:SPLIT[:PART]: a dataset split), not both"),
    (EVALUATE + ["--test-set", "idd_lite:/nonexistent/r:train"], "not both"),
    (["evaluate", "--checkpoint", CHECKPOINT, "--test-set", "idd_lite:/nonexistent/r", "--out", "/nonexistent/o"],
     "must be FORMAT:ROOT:SPLIT or FORMAT:ROOT:SPLIT:PART"),
    (EVALUATE + ["--resize", "-4", "10"], "resize=[-4, 10] must be two positive sizes"),
    (EVALUATE + ["--batch-size", "0"], "batch_size=0 must be >= 1"),
    (EVALUATE + ["--bootstrap", "-1"], "bootstrap=-1 must be >= 0"),
    (EVALUATE + ["--examples", "-2"], "examples=-2 must be >= 0"),
    (EVALUATE + ["--component-sizes", "-1", "5"], "component_sizes[0]=-1 must be >= 0"),
    (EVALUATE + ["--component-sizes", "5", "-1"], "component_sizes[1]=-1 must be >= 0"),
    (EVALUATE + ["--ood-id", "300"], "ood_id=300 must be a label value in 0-255"),
    (EVALUATE + ["--ignore-id", "-1"], "ignore_id=-1 must be a label value in 0-255"),
    (EVALUATE + ["--ood-id", "255"], "ood_id=255 and ignore_id=255 must differ"),
    (["evaluate", "--checkpoint", CHECKPOINT, "--images", FOLDER, "--labels", FOLDER, "--out", WRITABLE, "--ood-id", "3"],
     "ood_id=3 must be above the class ids 0-4"),
    (["evaluate", "--checkpoint", CHECKPOINT, "--images", FOLDER, "--labels", FOLDER, "--out", WRITABLE, "--ood-only",
      "--ignore-id", "0"],
     "ignore_id=0 must be above 0 (in-distribution)"),
    (CALIBRATE + ["--resize", "0", "5"], "resize=[0, 5] must be two positive sizes"),
    (CALIBRATE + ["--tpr", "0"], "tpr=0.0 must be in (0, 1]"),
    (CALIBRATE + ["--tpr", "1.5"], "tpr=1.5 must be in (0, 1]"),
    (CALIBRATE + ["--coverages", "0.8", "0"], "coverages=[0.8, 0.0] must be in (0, 1]"),
    (CALIBRATE + ["--ood-id", "254", "--ignore-id", "254"], "must differ"),
    (PREDICT + ["--resize", "0", "0"], "resize=[0, 0] must be two positive sizes"),
    (PREDICT + ["--threshold", "1.5"], "threshold=1.5 must be in [0, 1]"),
    (PREDICT + ["--threshold", "-0.1"], "threshold=-0.1 must be in [0, 1]"),
    (PREDICT + ["--threshold", "nan"], "threshold=nan must be in [0, 1]"),
    (PREDICT + ["--coverage", "0"], "coverage=0.0 must be in (0, 1]"),
    (PREDICT + ["--coverage", "1.2"], "coverage=1.2 must be in (0, 1]"),
    (PREDICT + ["--threshold", "0.5", "--coverage", "0.8"], "give one of threshold, coverage and risk, not threshold and coverage"),
    (HARDEST + ["--count", "0"], "count=0 must be >= 1"),
    (HARDEST + ["--count", "3", "--resize", "10", "0"], "resize=[10, 0] must be two positive sizes"),
    (HARDEST + ["--count", "3", "--ood-id", "255"], "must differ"),
    (EXPORT + ["--height", "-5"], "height=-5 must be >= 1"),
    (EXPORT + ["--width", "0"], "width=0 must be >= 1"),
    (TESTSET + ["--objects", "3", "1"], "objects=[3, 1] must be two counts, 0 <= min <= max"),
    (TESTSET + ["--objects", "-1", "1"], "objects=[-1, 1] must be two counts"),
    (TESTSET + ["--height", "0", "2"], "height=[0.0, 2.0] must be fractions of the frame height"),
    (TESTSET + ["--height", "0.5", "0.2"], "height=[0.5, 0.2] must be fractions of the frame height"),
    (TESTSET + ["--in-dist-pastes", "1.5"], "in_dist_pastes=1.5 must be in [0, 1]"),
    (TESTSET + ["--feather", "-1"], "feather=-1.0 must be a number >= 0"),
    (TESTSET + ["--seed", "-1"], "seed=-1 must be >= 0"),
    (TESTSET + ["--limit", "0"], "limit=0 must be >= 1"),
    (TESTSET + ["--ood-id", "256"], "ood_id=256 must be a label value in 0-255"),
    (TESTSET[:3] + ["--shapes-from", "/nonexistent/s", "--shapes-holdout-fraction", "1", "--out", "/nonexistent/t"],
     "shapes.holdout_fraction=1.0 must be in (0, 1)"),
    (["preview-augment", "--config", DEMO, "--out", "/nonexistent/g.png", "--count", "0"], "--count=0 must be >= 1"),
    (["data", "check", "/nonexistent/d", "--format", "segnet", "--workers", "-1"], "--workers=-1 must be >= 0"),
    (["experiment", "/nonexistent/e.yaml", "--examples", "-1"], "--examples=-1 must be >= 0"),
    (["train", "--config", DEMO, "--set", "data.crop_size=[1,2"], "is not a valid YAML value for 'data.crop_size'"),
    (["train", "--config", DEMO, "--set", "data.ood.root=x: y: z"], "is not a valid YAML value for 'data.ood.root'"),
    (["train", "--config", DEMO, "--set", "data.in_dist.root=/x", "--set", "data.ood.root=/y", "--set",
      "loss.temperature=0"], "override 'loss.temperature=0': loss.temperature must be > 0, got 0.0"),
]


@pytest.mark.parametrize("argv, message", CASES, ids=[" ".join(a[:1] + a[-2:]) for a, _ in CASES])
def test_bad_argument_is_one_line_and_exit_2(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("selseg: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    assert message in err, err


def sets(items):
    return [arg for item in items for arg in ("--set", item)]


@pytest.fixture(scope="module")
def trees(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("extreme")
    return write_segnet_tree(tmp / "id"), write_ood_folder(tmp / "ood")  # frames 40 x 48


@pytest.mark.parametrize("extreme", [
    # the loss at its limits on the smallest frames the network takes, with one-unit heads
    ["loss.temperature=1e-6", "loss.rejection_ratio=0.99", "loss.max_vectors=2", "data.resize=[8,8]",
     "data.crop_size=[8,8]", "data.batch_size=2", "data.val_batch_size=1", "model.ood_hidden=[1,1,1]",
     "model.projection_hidden=[1,1]", "model.projection_dim=1", "model.input_std=[1e-3,1e-3,1e-3]",
     "stages.stage1.lr=1e3", "stages.stage1.weight_decay=1e3", "stages.stage1.encoder_lr_factor=0",
     "stages.stage1.val_every_n_steps=1", "stages.stage1.checkpoint_every_n_steps=1000", "trainer.limit_val_batches=1"],
    # the crop as large as the frame (no resize), pastes covering all of it
    ["data.resize=null", "data.crop_size=[40,48]", "augmentation.crop_area=[1,1]", "augmentation.max_crops=4",
     "augmentation.crop_aspect=[0.01,100]", "data.ood.scale=[1,1]", "augmentation.probability=1"],
    # DomainMix at the ends of its ranges
    ["augmentation.name=domainmix", "augmentation.blend_sigma=[40,40]", "augmentation.jitter=[1,1,1,0.5]",
     "augmentation.border_label=ignore", "augmentation.border_band=[0,1]", "augmentation.ood_background_probability=1",
     "augmentation.same_dataset_probability=1", "augmentation.hue_value_method=chroma_gamma"],
], ids=["loss-and-tiny-network", "crop-equals-frame", "domainmix-extremes"])
def test_extreme_valid_values_train_without_a_traceback(tmp_path, trees, extreme, capfd):
    overrides = tiny_overrides(tmp_path, *trees, (1, 1)) + extreme
    assert main(["train", "--config", DEMO, "--no-eval", "--quiet", *sets(overrides)]) in (0, 2)
    assert "Traceback" not in capfd.readouterr().err


def test_invalid_value_stops_before_the_run_folder(tmp_path, trees, capsys):
    overrides = tiny_overrides(tmp_path, *trees, (1, 1)) + ["stages.stage2.weight_decay=-1"]
    assert main(["train", "--config", DEMO, "--quiet", *sets(overrides)]) == 2
    assert "override 'stages.stage2.weight_decay=-1': stages.stage2.weight_decay must be >= 0" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_crop_larger_than_the_frames_without_resize(tmp_path, trees, capsys):
    overrides = tiny_overrides(tmp_path, *trees, (1, 1)) + ["data.resize=null", "data.crop_size=[41,48]"]
    assert main(["train", "--config", DEMO, "--no-eval", "--quiet", *sets(overrides)]) == 2
    err = capsys.readouterr().err
    assert "frames of 40x48 are smaller than data.crop_size [41, 48]" in err and "/train" in err
    assert not (tmp_path / "run").exists()  # refused before the run folder is claimed
