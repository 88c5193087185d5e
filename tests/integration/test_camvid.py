"""Real data from ../shared/data (CamVid, the OoD image pool); skipped when it is absent."""

from pathlib import Path

import pytest
import torch

from selseg.config import load_config
from selseg.data.datamodule import SelSegDataModule
from selseg.data.image_folder import UnlabelledImageFolder

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "data"
CONFIG = ROOT / "configs" / "camvid" / "oodcon_cutmix.yaml"

pytestmark = [pytest.mark.integration,
              pytest.mark.skipif(not (DATA / "camvid").is_dir(), reason=f"{DATA} is absent")]


def real_overrides(tmp_path):
    return [f"data.in_dist.root={DATA / 'camvid'}", f"data.ood.root={DATA / 'ood-images'}", f"run_dir={tmp_path / 'run'}",
            "data.num_workers=0", "data.batch_size=2", "data.val_batch_size=2", "trainer.limit_val_batches=2",
            "stages.stage1.max_steps=2", "stages.stage2.max_steps=2", "stages.stage1.val_every_n_steps=null",
            "stages.stage2.val_every_n_steps=null", "trainer.enable_progress_bar=false"]


def test_camvid_and_ood_pool_read_as_they_come(tmp_path):
    dm = SelSegDataModule(load_config(CONFIG, real_overrides(tmp_path)).data)
    assert (len(dm.train_set), len(dm.val_set)) == (367, 101)
    assert dm.class_pixel_counts.shape == (11,) and bool((dm.class_pixel_counts > 0).all())
    every = UnlabelledImageFolder(DATA / "ood-images")
    assert len(every) == 1000
    assert 150 <= len(UnlabelledImageFolder(DATA / "ood-images", "holdout", 0.2)) <= 250
    item = dm.train_set[0]
    assert item["image"].shape == (3, 128, 128) and item["seg"].shape == (128, 128)
    assert set(torch.unique(item["seg"]).tolist()) <= set(range(11)) | {255}


def test_both_stages_run_on_real_data(tmp_path):
    from selseg.training.runner import train

    result = train(load_config(CONFIG, real_overrides(tmp_path)))
    assert result.run.is_finished()
    assert result.run.stage_checkpoint("stage2").is_file()


@pytest.mark.skipif(not (DATA / "coco-tiny").is_dir(), reason="coco-tiny is absent")
def test_coco_tiny_objects_into_camvid_test(tmp_path):
    import json

    from selseg.cli.main import main

    assert main(["make-ood-testset", "--in-dist", str(DATA / "camvid"), "--coco-annotations",
                 str(DATA / "coco-tiny" / "annotations" / "instances_val2017.json"), "--coco-images",
                 str(DATA / "coco-tiny" / "val2017"), "--out", str(tmp_path / "set"), "--limit", "5"]) == 0
    manifest = json.loads((tmp_path / "set" / "manifest.json").read_text())
    assert len(manifest["frames"]) == 5
    pasted = [p["object"] for frame in manifest["frames"].values() for p in frame]
    assert pasted and not any(f"({c})" in o for o in pasted for c in ("person", "car", "bus", "bicycle"))
