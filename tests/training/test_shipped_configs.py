"""Every shipped method config trains a few steps on tiny fake data, through the one runner."""

from importlib import resources
from pathlib import Path

import pytest

from selseg.training.runner import train
from tests.fakedata import tiny_shipped_config, write_ood_folder, write_segnet_tree

# base.yaml and parts/ are fragments that other configs inherit, not methods
CONFIGS = sorted(p for p in (Path(__file__).parents[2] / "configs").rglob("*.yaml")
                 if p.name != "base.yaml" and p.parent.name != "parts")
CONFIGS.append(Path(str(resources.files("selseg") / "configs" / "demo.yaml")))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.parent.name + "/" + p.stem)
def test_config_trains(tmp_path, path):
    id_root, ood_root = write_segnet_tree(tmp_path / "id"), write_ood_folder(tmp_path / "ood")
    cfg = tiny_shipped_config(path, tmp_path, id_root, ood_root)
    result = train(cfg)
    assert result.run.is_finished()
    for stage in cfg.stages:
        assert result.run.stage_checkpoint(stage).is_file()
