import csv
import json
import math
from importlib import resources

import pytest

from selseg.cli.main import main
from selseg.evaluation.result import EvaluationResult
from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree

DEMO = str(resources.files("selseg") / "configs" / "demo.yaml")


def sets(items):
    return [arg for item in items for arg in ("--set", item)]


@pytest.fixture
def overrides(tmp_path):
    id_root, ood_root = write_segnet_tree(tmp_path / "id"), write_ood_folder(tmp_path / "ood", count=12)
    items = tiny_overrides(tmp_path, id_root, ood_root, (2, 2))
    return [i for i in items if not i.startswith("data.ood.part")] + ["data.ood.holdout_fraction=0.3"]


def test_train_end_to_end(tmp_path, overrides, capsys):
    assert main(["train", "--config", DEMO, *sets(overrides)]) == 0
    run = tmp_path / "run"
    for name in ("config.yaml", "status.json", "metrics.json", "report.md", "loss_curves.png", "coverage.png",
                 "examples.png", "checkpoints/stage1.ckpt", "checkpoints/stage2.ckpt", "checkpoints/stage2/last.ckpt",
                 "logs/stage1/attempt0/metrics.csv"):
        assert (run / name).is_file(), name
    assert list((run / "logs" / "stage1").glob("events.out.tfevents.*"))
    metrics = EvaluationResult.read(run / "metrics.json")  # the one layout, as selseg evaluate writes it
    assert json.loads((run / "metrics.json").read_text())["layout"] == 2
    assert set(metrics.scorers) == {"ood_decoder", "max_softmax", "entropy", "max_logit", "energy", "combined",
                                   "frame_max_softmax"}
    for block in metrics.scorers.values():
        m = block["ood"]
        assert 0 <= m["auroc"] <= 1 and 0 <= m["ap"] <= 1 and 0 <= m["best_iou"] <= 1
    assert 0 <= metrics.seg["miou"] <= 1 and len(metrics.seg["per_class_iou"]) == 5
    assert len(metrics.block("ood_decoder")["coverage"]["curve"]) == 20
    assert "report" in capsys.readouterr().out
    # a second start in the same folder is refused; --resume of a finished run trains nothing
    assert main(["train", "--config", DEMO, *sets(overrides)]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert main(["train", "--resume", "--run-dir", str(run), "--no-eval"]) == 0


def test_config_error_exit_code_and_message(tmp_path, overrides, capsys):
    assert main(["train", "--config", DEMO, *sets(overrides + ["model.backbon=resnet18"])]) == 2
    err = capsys.readouterr().err
    assert "override 'model.backbon=resnet18': invalid config key 'model.backbon'" in err
    assert not (tmp_path / "run").exists()


def test_dataset_error_exit_code(tmp_path, overrides, capsys):
    assert main(["train", "--config", DEMO, *sets(overrides + [f"data.in_dist.root={tmp_path / 'nowhere'}"])]) == 2
    assert "nowhere/train: folder not found" in capsys.readouterr().err


@pytest.mark.slow
def test_ddp_on_two_cpu_processes(tmp_path, overrides):
    """DDP re-runs the command for rank 1: only rank 0 may claim the run folder and report."""
    import subprocess
    import sys

    items = [i for i in overrides if not i.startswith("data.batch_size")] + [
        "data.batch_size=2", "trainer.devices=2", "trainer.strategy=ddp", "trainer.accelerator=cpu"]
    cmd = [sys.executable, "-m", "selseg.cli.main", "train", "--config", DEMO, *sets(items)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "starts at step 0 of 2" in done.stderr and ", on 2 processes (DDPStrategy)" in done.stderr  # both ranks ran
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    assert status["state"] == "finished" and status["stages_done"] == ["stage1", "stage2"]
    assert (tmp_path / "run" / "metrics.json").is_file()
    # rank 0 recorded its dataset scans for rank 1; OoDCon ran over both ranks' vectors
    assert len(json.loads((tmp_path / "run" / "dataset_scans.json").read_text())) == 2
    logged = [float(v) for f in (tmp_path / "run" / "logs" / "stage1").rglob("metrics.csv")
              for row in csv.DictReader(f.open()) for k, v in row.items() if k == "train/oodcon" and v]
    assert logged and all(math.isfinite(v) for v in logged)


@pytest.mark.slow
def test_ddp_trains_the_shipped_cityscapes_bdd100k_config(tmp_path):
    """The shipped Cityscapes + BDD100K config (two datasets mixed, OoDCon + DomainMix) under DDP
    on 2 CPU processes, on fixtures in the official layouts: unchanged but for sizes and steps."""
    import subprocess
    import sys
    from pathlib import Path

    from omegaconf import OmegaConf

    from tests.fakedata import tiny_shipped_config

    config = Path(__file__).parents[2] / "configs" / "cityscapes_bdd100k" / "oodcon_domainmix.yaml"
    cfg = tiny_shipped_config(config, tmp_path, write_segnet_tree(tmp_path / "id"), write_ood_folder(tmp_path / "ood"))
    cfg.data.batch_size, cfg.trainer.devices, cfg.trainer.strategy = 2, 2, "ddp"
    OmegaConf.save(cfg, tmp_path / "resolved.yaml")
    done = subprocess.run([sys.executable, "-m", "selseg.cli.main", "train", "--config", str(tmp_path / "resolved.yaml"),
                           "--no-eval"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "starts at step 0 of 2" in done.stderr and ", on 2 processes (DDPStrategy)" in done.stderr  # both ranks ran
    status = json.loads((Path(cfg.run_dir) / "status.json").read_text())
    assert status["state"] == "finished" and status["stages_done"] == list(cfg.stages)
    assert len(json.loads((Path(cfg.run_dir) / "dataset_scans.json").read_text())) == 3  # cityscapes, bdd100k, val


@pytest.mark.slow
def test_ddp_validation_miou_is_the_whole_validation_set(tmp_path):
    """The validation confusion matrix is summed over the 2 ranks: the logged val/miou equals
    one process's mIoU of the same weights on the whole validation split (4 frames, so the
    DistributedSampler pads nothing)."""
    import subprocess
    import sys

    import torch

    from selseg.data.class_table import get_class_table
    from selseg.data.segnet_layout import SegNetLayoutDataset
    from selseg.evaluation.confusion import ConfusionMatrix
    from selseg.model.checkpoint import load_checkpoint

    id_root = write_segnet_tree(tmp_path / "id", {"train": 8, "val": 4, "test": 2})
    items = [i for i in tiny_overrides(tmp_path, id_root, write_ood_folder(tmp_path / "ood"), (2, 1))
             if not i.startswith("data.batch_size")] + [
        "data.batch_size=2", "data.val_batch_size=1", "trainer.devices=2", "trainer.strategy=ddp",
        "trainer.accelerator=cpu", "data.in_dist.class_table=synthetic_streets"]
    done = subprocess.run([sys.executable, "-m", "selseg.cli.main", "train", "--config", DEMO, *sets(items), "--no-eval"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    logged = [float(row["val/miou"]) for f in sorted((tmp_path / "run" / "logs" / "stage1").rglob("metrics.csv"))
              for row in csv.DictReader(f.open()) if row.get("val/miou")]
    assert logged  # validated at the end of the stage's only epoch: the stage's final weights
    model, meta = load_checkpoint(tmp_path / "run" / "checkpoints" / "stage1.ckpt")
    val = SegNetLayoutDataset(id_root, "val", get_class_table("synthetic_streets"))
    confusion = ConfusionMatrix(meta.num_classes)
    with torch.no_grad():
        for i in range(len(val)):
            item = val[i]
            confusion.update(model(item["image"][None])["seg_logits"].argmax(1), item["seg"][None])
    assert logged[-1] == pytest.approx(confusion.miou(), abs=1e-6)
