"""Every shipped method config trains a few steps on tiny fake data, through the one runner."""

from importlib import resources
from pathlib import Path

import pytest

from selseg.config import load_config
from selseg.training.runner import train
from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree

# base.yaml and parts/ are fragments that other configs inherit, not methods
CONFIGS = sorted(p for p in (Path(__file__).parents[2] / "configs").rglob("*.yaml")
                 if p.name != "base.yaml" and p.parent.name != "parts")
CONFIGS.append(Path(str(resources.files("selseg") / "configs" / "demo.yaml")))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.parent.name + "/" + p.stem)
def test_config_trains(tmp_path, path):
    id_root, ood_root = write_segnet_tree(tmp_path / "id"), write_ood_folder(tmp_path / "ood")
    shipped = load_config(path, [f"data.in_dist.root={id_root}", f"data.ood.root={ood_root}"])
    ood_part = "none" if shipped.data.ood.part == "none" else "all"
    cfg = load_config(path, tiny_overrides(tmp_path, id_root, ood_root, (2,) * len(shipped.stages),
                                           tuple(shipped.stages), ood_part)
                      + ["data.in_dist.class_table=synthetic_streets", "data.resize=null", "data.num_workers=0"])
    result = train(cfg)
    assert result.run.is_finished()
    for stage in cfg.stages:
        assert result.run.stage_checkpoint(stage).is_file()
