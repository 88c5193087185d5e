"""A CamVid network fine-tuned on frames labelled in another class table (IDD's level 1),
through the class map: data.label_map, model.init_checkpoint, data.in_dist.train_frames."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from selseg import build_model
from selseg.api.training import train as train_and_report
from selseg.config import ConfigError, load_config
from selseg.data.class_map import get_class_map
from selseg.data.class_table import get_class_table
from selseg.data.errors import DatasetError
from selseg.losses import Criterion
from selseg.model.checkpoint import CheckpointError, read_checkpoint
from selseg.training.module import SelSegModule
from selseg.training.runner import train
from tests.fakedata import SMALL_CPU, tiny_camvid_checkpoint
from tests.official_layouts import write_idd

ROOT = Path(__file__).parents[2]
FINETUNE = ROOT / "configs" / "camvid" / "finetune_idd.yaml"
SEQUENCES = {"0": ["000011", "000012", "000013"], "4": ["000021", "000022", "000023"]}
LABELLED = ["0/000012_image.jpg", "0/000013_image.jpg", "4/000021_image.jpg", "4/000023_image.jpg"]
SMALL = SMALL_CPU


def state(path):
    return read_checkpoint(path)["state_dict"]


@pytest.fixture(scope="module")
def camvid_network(tmp_path_factory):
    return tiny_camvid_checkpoint(tmp_path_factory.mktemp("camvid"))


@pytest.fixture
def idd(tmp_path):
    return write_idd(tmp_path / "idd", SEQUENCES, size=(40, 48))


def finetune_cfg(tmp_path, idd_root, ood, init, extra=()):
    queue = tmp_path / "queue.csv"  # as select-for-labelling writes it
    with open(queue, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["rank", "frame", "rule", "value", "mean_score"])
        writer.writerows([i + 1, name, "random", "", 0.5] for i, name in enumerate(LABELLED))
    return load_config(FINETUNE, [f"data.in_dist.root={idd_root}", f"data.ood.root={ood}", f"run_dir={tmp_path / 'ft'}",
                                  f"data.in_dist.train_frames={queue}", f"model.init_checkpoint={init}",
                                  "data.crop_size=[32,32]", "data.batch_size=4", "stages.finetune.max_steps=3",
                                  "stages.finetune.checkpoint_every_n_steps=2", "trainer.log_every_n_steps=1", *SMALL, *extra])


def test_the_loss_is_the_cross_entropy_of_the_probabilities_summed_per_target_class():
    cmap = get_class_map("camvid:idd_level1")
    torch.manual_seed(0)
    model = build_model(11, "resnet18", False)
    weights = torch.rand(7) + 0.5
    module = SelSegModule(model, Criterion({"ce": 1.0}, weights), lambda b: b, ["encoder", "seg_decoder"], lr=1e-3,
                          weight_decay=0.0, max_steps=1, lr_schedule="constant", void_is_ood=False, num_classes=7,
                          class_map=cmap).eval()
    images = torch.randint(0, 256, (2, 3, 32, 32), dtype=torch.uint8)
    seg = torch.randint(0, 7, (2, 32, 32), dtype=torch.uint8)
    seg[0, :4] = 255  # void: not in the loss
    with torch.no_grad():
        terms, _ = module._common_step({"image": images, "seg": seg}, "val")
        p = torch.softmax(model(images)["seg_logits"].double(), dim=1)  # [B, 11, H, W] CamVid probabilities
    # by hand: each IDD class's probability is the sum of its CamVid classes' (the map's groups)
    idd, camvid = get_class_table("idd_level1"), get_class_table("camvid")
    grouped = torch.stack([sum(p[:, camvid.class_names.index(c)] for c in cmap.groups()[name])
                           for name in idd.class_names], dim=1)
    grouped = grouped / grouped.sum(1, keepdim=True)  # CamVid classes mapped to void drop out
    kept = seg != 255
    t = seg.long().clamp_max(6)
    nll = -grouped.gather(1, t[:, None])[:, 0].log()
    w = weights.double()[t]
    expected = (w * nll)[kept].sum() / w[kept].sum()
    assert float(terms["ce"]) == pytest.approx(float(expected), rel=1e-5)


def test_a_camvid_network_fine_tunes_on_listed_idd_frames_and_keeps_its_classes(tmp_path, camvid_network, idd):
    init, ood = camvid_network
    (idd_root, raw) = idd
    outcome = train_and_report(finetune_cfg(tmp_path, idd_root, ood, init, ["evaluation.enabled=true",
                                                                            "evaluation.num_examples=1"]))
    final, run = outcome.checkpoint, outcome.run_dir
    meta = read_checkpoint(final)["selseg"]
    assert meta["class_table"]["name"] == "camvid" and len(meta["class_table"]["class_names"]) == 11
    start, end = state(init), state(final)
    assert start.keys() == end.keys()
    changed = {k.split(".")[1] for k in start if k.startswith("model.") and not torch.equal(start[k], end[k])}
    # the OoD decoder is kept exactly as the checkpoint had it: the start was the checkpoint's
    assert changed == {"encoder", "seg_decoder"}
    # the class weights' pixel counts are those of the listed frames only, in IDD's classes
    stats = json.loads((run / "class_stats.json").read_text())
    assert stats["class_names"] == list(get_class_table("idd_level1").class_names)
    listed = [f"{name.split('/')[0]}_{Path(name).stem.removesuffix('_image')}" for name in LABELLED]
    counts = np.bincount(np.concatenate([raw[k].ravel() for k in listed]), minlength=256)[:7]
    assert stats["pixel_counts"] == counts.tolist()
    # no validation split: no validation loop ran
    logged = open(next((run / "logs" / "finetune").rglob("metrics.csv"))).readline()
    assert "train/ce" in logged and "val/" not in logged
    # the report scores the network in the labels' classes
    metrics = json.loads((run / "metrics.json").read_text())
    assert list(metrics["seg"]["per_class_iou"]) == stats["class_names"]


def test_a_start_in_another_class_table_or_a_map_into_another_is_refused(tmp_path, camvid_network, idd):
    init, ood = camvid_network
    with pytest.raises(DatasetError, match="maps into 'camvid'"):
        train(finetune_cfg(tmp_path, idd[0], ood, init, ["data.label_map=cityscapes:camvid"]))
    with pytest.raises(CheckpointError, match="model.init_checkpoint .* of 'camvid'.* of 'idd_level1'"):
        train(finetune_cfg(tmp_path, idd[0], ood, init, ["data.label_map=null"]))
    with pytest.raises(CheckpointError, match="model.init_checkpoint .*resnet18 at output stride 8"):
        train(finetune_cfg(tmp_path, idd[0], ood, init, ["model.output_stride=16", "model.ood_hidden=[8,8,8]"]))
    with pytest.raises(ConfigError, match="data.label_map must be one of"):
        finetune_cfg(tmp_path, idd[0], ood, init, ["data.label_map=camvid:mars"])
    with pytest.raises(ConfigError, match="model.init_checkpoint must be set with data.label_map camvid:idd_level1"):
        load_config(FINETUNE, [f"data.in_dist.root={idd[0]}"])
