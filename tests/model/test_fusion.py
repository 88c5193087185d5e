import torch
from torch import nn

from selseg import build_model
from selseg.model.fusion import fuse_for_inference


def test_fused_model_matches_eval_outputs_and_has_no_batchnorm_left():
    torch.manual_seed(0)
    model = build_model(5)
    model.train()
    with torch.no_grad():  # move BN statistics away from their init so fusion is not trivial
        for _ in range(3):
            model(torch.randn(2, 3, 48, 64) * 2 + 0.5)
    model.eval()
    fused, count = fuse_for_inference(model)
    x = torch.randn(2, 3, 48, 64)
    with torch.no_grad():
        ref, out = model(x), fused(x)
    for key in ("seg_logits", "ood_logits"):
        torch.testing.assert_close(out[key], ref[key], rtol=1e-4, atol=1e-4)
    assert not any(isinstance(m, nn.BatchNorm2d) for m in fused.ood_decoder.modules())
    assert not any(isinstance(m, nn.BatchNorm2d) for m in fused.encoder.modules())
    remaining = sum(isinstance(m, nn.BatchNorm2d) for m in fused.modules())
    assert count > 20 and remaining < sum(isinstance(m, nn.BatchNorm2d) for m in model.modules())
    assert any(isinstance(m, nn.BatchNorm2d) for m in model.ood_decoder.modules())  # the original is untouched
