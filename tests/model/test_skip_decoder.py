"""The DeepLabV3+ decoder (output stride 16 with a skip from the stride-4 features) and the
ASPP width: the network they build, its checkpoints and its graph."""

import pytest
import torch
import torch.nn.functional as F

from selseg import build_model
from selseg.config import load_config
from selseg.model.encoder import DilatedEncoder
from selseg.model.heads import OoDDecoder, SegmentationDecoder, SkipOoDDecoder, SkipSegmentationDecoder


@pytest.mark.parametrize("backbone, low_channels", [("resnet18", 64), ("tf_efficientnet_lite0", 24)])
def test_the_skip_network_reads_the_stride_4_features_of_its_encoder(backbone, low_channels):
    torch.manual_seed(0)
    model = build_model(5, backbone, output_stride=16, seg_decoder="deeplabv3plus").eval()
    assert isinstance(model.seg_decoder, SkipSegmentationDecoder)
    assert model.encoder.low_level_channels == low_channels
    x = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        out = model(x)
        low, deep = model.encoder.body(model.normalize(x))
        assert low.shape[-2:] == (16, 24) and deep.shape[-2:] == (4, 6)  # strides 4 and 16
        # the decoder by hand: ASPP, upsampled to stride 4, beside the projected skip, refined
        d = model.seg_decoder
        context = F.interpolate(d.aspp(deep), size=(16, 24), mode="bilinear", align_corners=False)
        logits = d.classifier(d.refine(torch.cat([context, d.skip(low)], 1)))
        expected = F.interpolate(logits, size=(64, 96), mode="bilinear", align_corners=False)
        torch.testing.assert_close(out["seg_logits"], expected)
        # the OoD decoder reads the deep features, as in the plain network
        torch.testing.assert_close(out["ood_logits"], model.ood_decoder(deep, (64, 96)))


def test_the_stride_4_ood_decoder_joins_its_deep_layers_to_the_stride_4_features():
    torch.manual_seed(0)
    model = build_model(5, "tf_efficientnet_lite0", output_stride=16, ood_decoder_skip=True,
                        ood_hidden=(32, 16, 8)).eval()
    assert isinstance(model.ood_decoder, SkipOoDDecoder) and isinstance(model.seg_decoder, SegmentationDecoder)
    for m in model.modules():  # BN statistics away from the identity, so that every BN matters
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5), m.running_var.uniform_(0.5, 2.0)
    x = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        out = model(x)
        low, deep = model.encoder.body(model.normalize(x))
        d = model.ood_decoder
        # by hand: conv-BN-ReLU, conv-BN-ReLU, conv-BN at stride 16; + conv-BN of the stride-4
        # features; ReLU; conv to one logit
        h = deep
        for conv, bn, relu in ((d.deep[0], d.deep[1], True), (d.deep[3], d.deep[4], True), (d.deep[6], d.deep[7], False)):
            h = bn(F.conv2d(h, conv.weight, conv.bias))
            h = F.relu(h) if relu else h
        assert h.shape[1] == 8 and d.deep[6].bias is None
        joined = F.interpolate(h, size=(16, 24), mode="bilinear", align_corners=False) + d.skip[1](d.skip[0](low))
        logit = F.conv2d(F.relu(joined), d.out[1].weight, d.out[1].bias)
        torch.testing.assert_close(out["ood_logits"], F.interpolate(logit, size=(64, 96), mode="bilinear",
                                                                    align_corners=False))
        # the segmentation still reads the deep features alone
        torch.testing.assert_close(out["seg_logits"], model.seg_decoder(deep, (64, 96)))
    plain = build_model(5, "resnet18", output_stride=16)
    assert isinstance(plain.ood_decoder, OoDDecoder) and plain.encoder.low_level_channels is None


def test_the_skip_changes_the_logits_and_gets_gradients():
    torch.manual_seed(0)
    decoder = SkipSegmentationDecoder(32, 8, 3, channels=16, skip_channels=4).eval()
    deep, low = torch.randn(1, 32, 4, 4), torch.randn(1, 8, 16, 16, requires_grad=True)
    a = decoder(deep, low, (64, 64))
    assert not torch.allclose(a, decoder(deep, low + torch.randn_like(low), (64, 64)))
    a.pow(2).sum().backward()
    assert low.grad.abs().sum() > 0


def test_an_encoder_with_the_skip_holds_the_same_weights_as_one_without():
    torch.manual_seed(0)
    with_skip = DilatedEncoder("tf_efficientnet_lite0", output_stride=16, low_level=True).eval()
    plain = DilatedEncoder("tf_efficientnet_lite0", output_stride=16).eval()
    plain.load_state_dict(with_skip.state_dict())  # strict: the same keys and shapes
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(with_skip.forward_with_low_level(x)[0], plain(x))
    with pytest.raises(RuntimeError, match="low_level=True"):
        plain.forward_with_low_level(x)


def test_decoder_channels_sets_the_aspp_width_and_256_is_torchvisions_layout():
    from torchvision.models.segmentation.deeplabv3 import DeepLabHead

    ours = SegmentationDecoder(40, 5, (12, 24, 36))
    reference = DeepLabHead(40, 5, [12, 24, 36])
    ours.head.load_state_dict(reference.state_dict())  # strict: the same layout (checkpoints of earlier versions load)
    ours.eval(), reference.eval()
    x = torch.randn(1, 40, 6, 6)
    with torch.no_grad():
        torch.testing.assert_close(ours(x, (6, 6)), reference(x))
    narrow = build_model(5, "resnet18", output_stride=16, decoder_channels=128)
    assert narrow.seg_decoder.head[1].out_channels == 128
    assert narrow.seg_decoder.head[0].convs[0][0].out_channels == 128
    with pytest.raises(ValueError, match="seg_decoder must be one of"):
        build_model(5, seg_decoder="unet")


def test_config_takes_the_decoder_fields_and_refuses_an_unknown_decoder():
    from importlib import resources

    demo = resources.files("selseg") / "configs" / "demo.yaml"
    roots = ["data.in_dist.root=/x", "data.ood.root=/y"]
    cfg = load_config(demo, roots + ["model.seg_decoder=deeplabv3plus", "model.output_stride=16",
                                     "model.decoder_channels=96"])
    assert (cfg.model.seg_decoder, cfg.model.decoder_channels) == ("deeplabv3plus", 96)
    with pytest.raises(ValueError, match="model.seg_decoder must be 'deeplabv3' or 'deeplabv3plus', got 'fcn'"):
        load_config(demo, roots + ["model.seg_decoder=fcn"])


def test_a_skip_checkpoint_rebuilds_its_network_and_exports(tmp_path):
    from selseg.api.export import export_onnx
    from selseg.data.class_table import get_class_table
    from selseg.model.checkpoint import load_checkpoint
    from tests.fakedata import write_untrained_checkpoint

    from dataclasses import asdict

    from selseg.config import ModelConfig

    model_cfg = {**asdict(ModelConfig()), "output_stride": 16, "seg_decoder": "deeplabv3plus", "decoder_channels": 64,
                 "ood_decoder_skip": True}
    ckpt = write_untrained_checkpoint(tmp_path / "skip.ckpt", model_cfg, get_class_table("camvid"))
    model, _ = load_checkpoint(ckpt)
    assert isinstance(model.seg_decoder, SkipSegmentationDecoder)
    assert model.seg_decoder.aspp.project[0].out_channels == 64 and isinstance(model.ood_decoder, SkipOoDDecoder)
    result = export_onnx(ckpt, out=tmp_path / "skip.onnx", height=64, width=96)
    assert result.max_abs_difference is not None and result.max_abs_difference < 1e-3  # onnxruntime on another size
