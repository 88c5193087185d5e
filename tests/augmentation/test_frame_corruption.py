"""Whole-frame corruption in training batches (stages.NAME.corruption), checked against the
imagecorruptions package called directly."""

import numpy as np
import pytest
import torch

from selseg.augmentation import CutMix, FrameCorruption, Sequential, build_augmentation
from selseg.config import load_config
from selseg.evaluation.corruptions import HELD_OUT, resolve_corruptions


def make_batch(b=6, h=40, w=48, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"image": torch.randint(0, 256, (b, 3, h, w), generator=g, dtype=torch.uint8),
            "seg": torch.randint(0, 5, (b, h, w), generator=g),
            "ood_target": torch.randint(0, 2, (b, h, w), generator=g, dtype=torch.uint8)}


def package_corrupt(frame: np.ndarray, name: str, severity: int, seed: int) -> np.ndarray:
    from imagecorruptions import corrupt

    np.random.seed(seed)
    return corrupt(frame, severity=severity, corruption_name=name)


def test_every_frame_is_the_package_corruption_of_its_draw():
    aug = FrameCorruption(1.0, list(HELD_OUT), (1, 5))
    batch = make_batch()
    out = aug(batch, torch.Generator().manual_seed(3))
    draws = aug.sample(6, torch.Generator().manual_seed(3))
    assert [d[0] for d in draws] == list(range(6)) and out["corrupted"].all()
    for i, name, severity, seed in draws:
        frame = batch["image"][i].permute(1, 2, 0).numpy()
        expected = package_corrupt(frame, name, severity, seed)
        assert np.array_equal(out["image"][i].permute(1, 2, 0).numpy(), expected), (name, severity)
        assert not np.array_equal(expected, frame)
    # labels untouched: the corruptions move no pixel
    assert torch.equal(out["seg"], batch["seg"]) and torch.equal(out["ood_target"], batch["ood_target"])
    assert out["image"].dtype == torch.uint8 and out["image"].shape == batch["image"].shape


def test_probability_and_draw_ranges():
    aug = FrameCorruption(0.5, ["gaussian_blur", "saturate"], (2, 3))
    draws = aug.sample(400, torch.Generator().manual_seed(0))
    assert 160 < len(draws) < 240
    assert {d[1] for d in draws} == {"gaussian_blur", "saturate"} and {d[2] for d in draws} == {2, 3}
    batch = make_batch(b=16)
    out = aug(batch, torch.Generator().manual_seed(1))
    kept = ~out["corrupted"]
    assert 0 < int(kept.sum()) < 16
    assert torch.equal(out["image"][kept], batch["image"][kept])
    assert not torch.equal(out["image"][~kept], batch["image"][~kept])
    none = FrameCorruption(0.0, list(HELD_OUT))(batch, torch.Generator().manual_seed(1))
    assert torch.equal(none["image"], batch["image"]) and not none["corrupted"].any()


def test_float_frames_are_corrupted_through_their_uint8_copy():
    aug = FrameCorruption(1.0, ["speckle_noise"], (4, 4))
    batch = make_batch(b=2)
    floats = {**batch, "image": batch["image"].float() / 255}
    out_u8 = aug(batch, torch.Generator().manual_seed(5))
    out_f = aug(floats, torch.Generator().manual_seed(5))
    assert out_f["image"].dtype == torch.float32
    assert torch.allclose(out_f["image"] * 255, out_u8["image"].float(), atol=1e-3)


def test_the_global_stream_makes_runs_repeatable():
    aug = FrameCorruption(0.7, list(HELD_OUT))
    batch = make_batch()
    torch.manual_seed(11)
    a = aug(batch)["image"]
    torch.manual_seed(11)
    b = aug(batch)["image"]
    assert torch.equal(a, b)


def test_the_held_out_corruptions_are_in_no_test_set():
    assert not set(HELD_OUT) & set(resolve_corruptions(["all"]))
    with pytest.raises(ValueError, match="unknown corruptions"):
        resolve_corruptions(["spatter"])


def test_a_stage_builds_the_paste_alone_unless_it_corrupts():
    cfg = load_config("configs/camvid/oodcon_cutmix_failure.yaml", ["stages.stage2.corruption.probability=0.5"])
    assert isinstance(build_augmentation(cfg.augmentation, cfg.stages.stage1.corruption), CutMix)
    both = build_augmentation(cfg.augmentation, cfg.stages.stage2.corruption)
    assert isinstance(both, Sequential) and isinstance(both.steps[0], CutMix)
    assert both.steps[1].probability == 0.5 and both.steps[1].names == tuple(HELD_OUT)


@pytest.mark.parametrize("override, key", [
    ("stages.stage2.corruption.probability=1.5", "stages.stage2.corruption.probability"),
    ("stages.stage2.corruption.names=[fogg]", "stages.stage2.corruption.names"),
    ("stages.stage2.corruption.names=[]", "stages.stage2.corruption.names"),
    ("stages.stage2.corruption.severities=[3,2]", "stages.stage2.corruption.severities"),
    ("stages.stage2.corruption.severities=[0,5]", "stages.stage2.corruption.severities"),
])
def test_bad_corruption_settings_name_the_key(override, key):
    from selseg.config import ConfigError

    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config("configs/camvid/oodcon_cutmix_failure.yaml", [override])


def test_crops_too_small_to_corrupt_are_refused_with_the_config():
    from selseg.config import ConfigError

    load_config("configs/camvid/oodcon_cutmix_failure.yaml", ["data.crop_size=[16,16]"])  # no corruption: fine
    with pytest.raises(ConfigError, match=r"data\.crop_size must be at least \[32, 32\] when stages\.stage2"):
        load_config("configs/camvid/oodcon_cutmix_failure.yaml", ["data.crop_size=[16,64]",
                                                                 "stages.stage2.corruption.probability=0.5"])
