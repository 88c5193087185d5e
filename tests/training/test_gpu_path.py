"""The GPU-oriented switches (bf16 autocast, channels_last, torch.compile), checked on CPU."""

from importlib import resources

import pytest
import torch

from selseg import build_model
from selseg.config import load_config
from selseg.evaluation.plots import read_metrics_csvs
from selseg.losses import Criterion
from selseg.training.module import SelSegModule
from selseg.training.runner import train
from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree

DEMO = resources.files("selseg") / "configs" / "demo.yaml"


@pytest.mark.parametrize("extra", [["trainer.precision=bf16-mixed"], ["model.channels_last=true"]],
                         ids=["bf16-mixed", "channels_last"])
def test_training_runs_with_the_switch(tmp_path, extra):
    trees = write_segnet_tree(tmp_path / "id"), write_ood_folder(tmp_path / "ood")
    result = train(load_config(DEMO, tiny_overrides(tmp_path, *trees, (2, 2)) + extra))
    assert result.run.is_finished()
    losses = [v for _, v in read_metrics_csvs(result.run.metrics_csvs("stage1"))["train/loss"]]
    assert losses and all(torch.isfinite(torch.tensor(losses)))


def test_channels_last_gives_the_same_outputs():
    torch.manual_seed(0)
    model = build_model(5).eval()
    x = torch.randn(2, 3, 40, 48)
    with torch.no_grad():
        ref = model(x)
        model = model.to(memory_format=torch.channels_last)
        got = model(x.contiguous(memory_format=torch.channels_last))
    for key in ref:
        torch.testing.assert_close(got[key], ref[key], rtol=1e-4, atol=1e-4)


def test_bf16_autocast_loss_is_close_to_float32():
    torch.manual_seed(0)
    model = build_model(5).train()
    x = torch.randn(2, 3, 32, 32)
    seg = torch.randint(0, 5, (2, 32, 32))
    ood = torch.zeros(2, 32, 32, dtype=torch.uint8)
    ood[:, :10] = 1
    crit = Criterion({"ce": 1.0, "oodcon": 1.0, "bce": 1.0})
    state = {k: v.clone() for k, v in model.state_dict().items()}
    ref = crit(model(x), seg, ood)
    model.load_state_dict(state)  # same BN running stats for the second pass
    with torch.autocast("cpu", dtype=torch.bfloat16):
        got = crit(model(x), seg, ood)
    for key in ("ce", "oodcon", "bce"):
        assert got[key].dtype == torch.float32
        assert got[key].item() == pytest.approx(ref[key].item(), rel=5e-2)


@pytest.mark.slow
def test_compiled_network_matches_eager_and_keeps_state_dict_keys():
    torch.manual_seed(0)
    model = build_model(5).eval()
    eager = SelSegModule(model, Criterion({"ce": 1.0}), None, ["encoder"], lr=1e-3, weight_decay=0.0, max_steps=1,
                         lr_schedule="constant", void_is_ood=True, num_classes=5)
    compiled = SelSegModule(model, Criterion({"ce": 1.0}), None, ["encoder"], lr=1e-3, weight_decay=0.0, max_steps=1,
                            lr_schedule="constant", void_is_ood=True, num_classes=5, compile=True)
    assert compiled.state_dict().keys() == eager.state_dict().keys()
    images = torch.randint(0, 256, (1, 3, 32, 32), dtype=torch.uint8)
    with torch.no_grad():
        ref, got = eager.eval()(images), compiled.eval()(images)
    torch.testing.assert_close(got["seg_logits"], ref["seg_logits"], rtol=1e-4, atol=1e-4)
