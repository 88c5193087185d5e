"""Each method of configs/camvid/ does what distinguishes it (issue 5), through the shipped
configs and the one training path."""

from pathlib import Path

import lightning as L
import pytest
import torch

from selseg import build_model
from selseg.config import load_config
from selseg.conventions import IGNORE_INDEX, OOD
from selseg.losses import Criterion
from selseg.training.freezing import apply_trainable, set_stage_modes
from selseg.training.module import initial_ood_target
from selseg.training.runner import train
from tests.fakedata import tiny_shipped_config, write_ood_folder, write_segnet_tree

CAMVID = Path(__file__).parents[2] / "configs" / "camvid"


class SeenBatches(L.Callback):
    def __init__(self):
        self.batches = []

    def on_train_batch_start(self, trainer, module, batch, batch_idx):
        self.batches.append({k: v for k, v in batch.items() if k != "name"})


def test_baseline_never_sees_ood_pixels(tmp_path):
    id_root, ood_root = write_segnet_tree(tmp_path / "id"), write_ood_folder(tmp_path / "ood")
    cfg = tiny_shipped_config(CAMVID / "baseline.yaml", tmp_path, id_root, ood_root)
    seen = SeenBatches()
    result = train(cfg, callbacks=[seen])
    assert result.datamodule.ood_set is None and seen.batches
    for batch in seen.batches:
        assert "ood_image" not in batch  # no OoD image is even loaded
        target = initial_ood_target(batch["seg"], cfg.data.void_is_ood)
        assert not bool((target == OOD).any())  # void is ignored, not OoD
    assert set(cfg.stages.stage1.losses) == {"ce"} and cfg.augmentation.name == "none"


def _model_and_batch(seed=0):
    torch.manual_seed(seed)
    model = build_model(5)
    images = torch.randn(4, 3, 32, 32)
    ood_target = torch.zeros(4, 32, 32, dtype=torch.uint8)
    ood_target[:, 8:20, 8:20] = OOD
    seg = torch.randint(0, 5, (4, 32, 32)).masked_fill(ood_target == OOD, IGNORE_INDEX)
    return model, images, seg, ood_target


def test_kl_term_pushes_ood_softmax_toward_uniform(tmp_path):
    cfg = load_config(CAMVID / "kl_cutmix.yaml", ["data.in_dist.root=/x", "data.ood.root=/y"])
    weights = dict(cfg.stages.stage1.losses)
    assert weights.get("kl_uniform", 0) > 0 and weights.get("ce", 0) > 0
    trainable = list(cfg.stages.stage1.trainable)
    model, images, seg, ood_target = _model_and_batch()
    apply_trainable(model, trainable)
    set_stage_modes(model, trainable)
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    ood = ood_target == OOD

    def mean_max_prob(mask):  # in training mode (batch statistics): what the steps optimised
        with torch.no_grad():
            p = torch.softmax(model(images)["seg_logits"], 1).amax(1)
        return float(p[mask].mean())

    def steps(criterion, target, n=15):
        for _ in range(n):
            opt.zero_grad()
            criterion(model(images), target, ood_target)["loss"].backward()
            opt.step()

    # first make the segmenter confident everywhere (class 2 on every pixel, OoD region included)
    steps(Criterion({"ce": 1.0}), torch.full_like(seg, 2))
    confident = mean_max_prob(ood)
    assert confident > 0.6
    # then the method's terms: CE on in-distribution pixels, KL(u || softmax) on OoD pixels
    steps(Criterion(weights), seg)
    assert mean_max_prob(ood) - 1 / 5 < 0.5 * (confident - 1 / 5)  # at least halfway to uniform (1/K)
    assert mean_max_prob(~ood) > mean_max_prob(ood)


@pytest.mark.parametrize("config, stage, encoder_gets_gradient", [
    ("bce_cutmix", "stage1", True),  # the BCE method trains the encoder through the OoD decoder
    ("oodcon_cutmix", "stage2", False)])  # OoDCon's stage 2: only the OoD decoder learns
def test_which_parts_the_ood_decoder_gradient_reaches(config, stage, encoder_gets_gradient):
    cfg = load_config(CAMVID / f"{config}.yaml", ["data.in_dist.root=/x", "data.ood.root=/y"])
    trainable = list(cfg.stages[stage].trainable)
    assert "bce" in cfg.stages[stage].losses
    model, images, seg, ood_target = _model_and_batch(1)
    apply_trainable(model, trainable)
    Criterion({"bce": 1.0})(model(images), seg, ood_target)["loss"].backward()
    encoder_grads = [p.grad for p in model.encoder.parameters()]
    if encoder_gets_gradient:
        assert all(g is not None for g in encoder_grads) and sum(float(g.abs().sum()) for g in encoder_grads) > 0
    else:
        assert all(g is None for g in encoder_grads)
    assert all(p.grad is not None for p in model.ood_decoder.parameters())
