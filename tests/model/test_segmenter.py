import pytest
import torch

from selseg import build_model
from selseg.model import PretrainedWeightsUnavailable


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return build_model(num_classes=5)


def test_parts_and_widths(model):
    assert model.encoder.out_channels == 512
    hidden = [m for m in model.ood_decoder.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert len(hidden) == 3
    assert len([m for m in model.projection_head.modules() if isinstance(m, torch.nn.BatchNorm2d)]) == 2
    assert model.projection_head.mlp[-1].out_channels == 64


@pytest.mark.parametrize("size", [(32, 32), (45, 61)])
def test_training_outputs_and_shapes(model, size):
    model.train()
    out = model(torch.randn(2, 3, *size))
    assert out["seg_logits"].shape == (2, 5, *size)
    assert out["ood_logits"].shape == (2, 1, *size)
    fh, fw = -(-size[0] // 8), -(-size[1] // 8)
    assert out["features"].shape == (2, 512, fh, fw)
    assert out["projections"].shape == (2, 64, fh, fw)


def test_inference_never_runs_projection_head(model, monkeypatch):
    model.eval()
    called = []
    monkeypatch.setattr(model.projection_head, "forward", lambda f: called.append(1))
    with torch.no_grad():
        out = model(torch.randn(1, 3, 32, 32))
    assert set(out) == {"seg_logits", "ood_logits"} and not called


def test_every_parameter_gets_a_gradient(model):
    model.train()
    # timm zero-initialises each block's last BN (zero_init_last), which blocks the residual
    # branch's gradient at step 0 by design; open it to test that every part is connected.
    for name, module in model.encoder.named_modules():
        if name.endswith("bn2"):
            torch.nn.init.ones_(module.weight)
    out = model(torch.randn(2, 3, 32, 32))
    # random weights: a plain mean has zero gradient through BatchNorm
    sum(torch.sum(v * torch.randn_like(v)) for k, v in out.items() if k != "features").backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not torch.any(p.grad != 0)]
    assert missing == []


def test_output_stride_is_eight(model):
    model.eval()
    with torch.no_grad():
        assert model.encoder(torch.randn(1, 3, 64, 96)).shape[-2:] == (8, 12)


def test_bad_input_shape(model):
    with pytest.raises(ValueError, match=r"\[B, 3, H, W\]"):
        model(torch.randn(1, 1, 32, 32))


def test_pretrained_without_network_fails_clearly(monkeypatch, tmp_path):
    import huggingface_hub.constants

    # offline as on this machine, without waiting for network timeouts
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)
    monkeypatch.setenv("HF_HOME", str(tmp_path))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    with pytest.raises(PretrainedWeightsUnavailable, match="pretrained=false"):
        build_model(3, pretrained=True)


def test_pretrained_from_local_file(tmp_path):
    import timm
    from safetensors.torch import save_file

    reference = timm.create_model("resnet18", pretrained=False)
    save_file(reference.state_dict(), str(tmp_path / "w.safetensors"))
    model = build_model(3, pretrained=True, weights_path=str(tmp_path / "w.safetensors"))
    torch.testing.assert_close(model.encoder.body.conv1.weight, reference.conv1.weight)


def test_heads_not_asked_for_are_not_run():
    torch.manual_seed(0)
    model = build_model(num_classes=3, backbone="test_resnet").eval()
    calls = []
    model.seg_decoder.register_forward_hook(lambda *_: calls.append("seg"))
    model.ood_decoder.register_forward_hook(lambda *_: calls.append("ood"))
    x = torch.rand(1, 3, 32, 40)
    both = model(x)
    calls.clear()
    ood_only = model(x, heads=("ood_logits",))
    assert calls == ["ood"] and set(ood_only) == {"ood_logits"}
    torch.testing.assert_close(ood_only["ood_logits"], both["ood_logits"])
    calls.clear()
    seg_only = model(x, heads=("seg_logits",))
    assert calls == ["seg"] and set(seg_only) == {"seg_logits"}
    torch.testing.assert_close(seg_only["seg_logits"], both["seg_logits"])
    with pytest.raises(ValueError, match="heads"):
        model(x, heads=("seg",))
