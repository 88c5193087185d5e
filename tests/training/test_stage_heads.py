"""A training step runs only the decoders its loss reads; validation also the segmentation."""

import pytest
import torch

from selseg import build_model
from selseg.data.class_map import get_class_map
from selseg.losses.criterion import Criterion
from selseg.training.module import SelSegModule


def _module(losses: dict, trainable: list[str], class_map=None, classes: int = 5) -> SelSegModule:
    torch.manual_seed(0)
    model = build_model(11 if class_map else classes, "test_resnet")
    return SelSegModule(model, Criterion(losses), lambda b: b, trainable, lr=1e-3, weight_decay=0.0, max_steps=1,
                        lr_schedule="constant", void_is_ood=True, num_classes=classes, class_map=class_map)


def _batch(classes: int) -> dict:
    seg = torch.randint(0, classes, (2, 32, 32), dtype=torch.uint8)
    seg[:, :6, :6] = 255
    return {"image": torch.randint(0, 256, (2, 3, 32, 32), dtype=torch.uint8), "seg": seg}


def _decoders_run(module: SelSegModule, stage: str, batch: dict) -> tuple[list[str], dict]:
    calls: list[str] = []
    hooks = [module.model.seg_decoder.register_forward_hook(lambda *_: calls.append("seg_decoder")),
             module.model.ood_decoder.register_forward_hook(lambda *_: calls.append("ood_decoder"))]
    module.train(stage == "train")
    terms, _ = module._common_step(batch, stage)
    for hook in hooks:
        hook.remove()
    return calls, terms


@pytest.mark.parametrize("losses,trainable,train_runs", [
    ({"ce": 1.0, "oodcon": 1.0}, ["encoder", "seg_decoder", "projection_head"], ["seg_decoder"]),
    ({"bce": 1.0}, ["ood_decoder"], ["ood_decoder"]),
    ({"failure": 1.0}, ["ood_decoder"], ["seg_decoder", "ood_decoder"]),
])
def test_training_runs_the_decoders_of_its_loss_and_validation_adds_the_segmentation(losses, trainable, train_runs):
    module = _module(losses, trainable)
    batch = _batch(5)
    calls, terms = _decoders_run(module, "train", batch)
    assert calls == train_runs
    val_calls, val_terms = _decoders_run(module, "val", batch)
    assert "seg_decoder" in val_calls  # the validation mIoU reads the segmentation
    assert set(terms) == set(val_terms) == {*losses, "loss"}


def test_the_bce_stage_of_a_class_mapped_network_trains_without_the_segmentation():
    module = _module({"bce": 1.0}, ["ood_decoder"], get_class_map("camvid:idd_level1"), classes=7)
    calls, terms = _decoders_run(module, "train", _batch(7))
    assert calls == ["ood_decoder"] and torch.isfinite(terms["loss"])
    _, outputs = module._common_step(_batch(7), "val")
    assert outputs["seg_logits"].shape[1] == 7  # validation still through the class map
