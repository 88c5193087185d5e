"""Training with an ImageNet encoder from an installed weights package, end to end."""

from importlib import resources

import pytest
import torch

from selseg import build_model, load_checkpoint
from selseg.config import load_config
from selseg.model import pretrained_weights as pw
from selseg.training.runner import train
from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree

DEMO = resources.files("selseg") / "configs" / "demo.yaml"


def test_build_model_loads_the_package_weights_and_their_normalisation():
    imagenet = pw.imagenet_state_dict("tf_efficientnet_lite0")
    model = build_model(5, "tf_efficientnet_lite0", pretrained=True, output_stride=16)
    body = model.encoder.body.state_dict()
    assert all(torch.equal(body[k], imagenet[k]) for k in body)
    assert torch.equal(model.normalize.mean.flatten(), torch.full((3,), 0.5))
    scratch = build_model(5, "tf_efficientnet_lite0", pretrained=False)
    assert not torch.equal(scratch.encoder.body.conv_stem.weight, imagenet["conv_stem.weight"])


def test_a_run_with_the_pretrained_encoder_starts_from_imagenet_and_reloads_offline(tmp_path):
    trees = write_segnet_tree(tmp_path / "id"), write_ood_folder(tmp_path / "ood")
    cfg = load_config(DEMO, tiny_overrides(tmp_path, *trees, (2, 1)) + [
        "model.backbone=tf_efficientnet_lite0", "model.pretrained=true", "model.output_stride=16",
        "evaluation.enabled=false"])
    result = train(cfg)
    model, meta = load_checkpoint(result.run.stage_checkpoint("stage2"))  # rebuilt with pretrained=False
    assert meta.config["model"]["backbone"] == "tf_efficientnet_lite0" and meta.config["model"]["pretrained"]
    assert torch.equal(model.normalize.std.flatten(), torch.full((3,), 0.5))
    imagenet = pw.imagenet_state_dict("tf_efficientnet_lite0")["conv_stem.weight"]
    trained = model.encoder.body.conv_stem.weight
    # two AdamW steps at lr 0.002 move each weight by at most ~0.004; a fresh init is far away
    assert (trained - imagenet).abs().max() < 0.01
    assert (build_model(5, "tf_efficientnet_lite0").encoder.body.conv_stem.weight - imagenet).abs().max() > 0.1
    with torch.no_grad():
        out = model(torch.rand(1, 3, 40, 48))
    assert out["seg_logits"].shape == (1, 5, 40, 48) and torch.isfinite(out["ood_logits"]).all()


def test_the_encoder_can_learn_slower_than_the_heads():
    from selseg.losses.criterion import Criterion
    from selseg.training.module import SelSegModule

    def optimizer(factor, trainable):
        module = SelSegModule(build_model(5, "test_resnet"), Criterion({"ce": 1.0}, torch.ones(5)), None, trainable,
                              lr=0.01, weight_decay=0.0, max_steps=10, lr_schedule="constant", void_is_ood=True,
                              num_classes=5, encoder_lr_factor=factor)
        return module.configure_optimizers()

    groups = optimizer(0.1, ["encoder", "seg_decoder"]).param_groups
    assert [g["lr"] for g in groups] == [pytest.approx(0.001), 0.01]
    model_encoder = {id(p) for p in build_model(5, "test_resnet").encoder.parameters()}  # other ids: a count check
    assert len(groups[0]["params"]) == len(model_encoder)
    assert len(optimizer(1.0, ["encoder", "seg_decoder"]).param_groups) == 1  # as before the option
    assert [g["lr"] for g in optimizer(0.1, ["ood_decoder"]).param_groups] == [0.01]
