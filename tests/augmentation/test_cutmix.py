import torch

from selseg.augmentation import CutMix, NoPaste
from selseg.augmentation.boxes import box_masks, sample_boxes
from selseg.conventions import IGNORE_INDEX, OOD


def make_batch(b=4, h=24, w=32):
    g = torch.Generator().manual_seed(0)
    return {"image": torch.randint(0, 255, (b, 3, h, w), generator=g, dtype=torch.uint8),
            "seg": torch.randint(0, 5, (b, h, w), generator=g).to(torch.uint8),
            "ood_target": torch.zeros(b, h, w, dtype=torch.uint8),
            "ood_image": torch.randint(0, 255, (b, 3, h, w), generator=g, dtype=torch.uint8)}


def test_labels_follow_pixels():
    batch = make_batch()
    aug = CutMix(probability=1.0, max_crops=3)
    params = aug.sample(4, 24, 32, torch.Generator().manual_seed(1))
    out = aug.apply(params, batch)
    inside = box_masks(params.boxes, params.active, 24, 32).any(1)
    assert inside.any() and (~inside).any()
    assert torch.equal(out["image"].permute(0, 2, 3, 1)[inside], batch["ood_image"].permute(0, 2, 3, 1)[inside])
    assert torch.equal(out["image"].permute(0, 2, 3, 1)[~inside], batch["image"].permute(0, 2, 3, 1)[~inside])
    assert torch.all(out["seg"][inside] == IGNORE_INDEX) and torch.equal(out["seg"][~inside], batch["seg"][~inside])
    assert torch.all(out["ood_target"][inside] == OOD) and torch.all(out["ood_target"][~inside] == 0)


def test_boxes_stay_inside_and_respect_area():
    boxes, active = sample_boxes(500, 17, 29, 2, 0.7, (0.05, 0.3), (0.5, 2.0), torch.Generator().manual_seed(2))
    top, left, h, w = boxes.unbind(-1)
    assert torch.all(top >= 0) and torch.all(left >= 0) and torch.all(top + h <= 17) and torch.all(left + w <= 29)
    rate = active[:, 0].float().mean().item()
    assert 0.62 < rate < 0.78  # probability 0.7, 500 samples
    area = (h * w).float() / (17 * 29)
    assert area.max() <= 0.45  # 0.3 plus rounding and clipping


def test_deterministic_given_generator():
    a = CutMix(max_crops=2).sample(3, 20, 20, torch.Generator().manual_seed(5))
    b = CutMix(max_crops=2).sample(3, 20, 20, torch.Generator().manual_seed(5))
    assert torch.equal(a.boxes, b.boxes) and torch.equal(a.active, b.active)


def test_probability_zero_and_nopaste_change_nothing():
    batch = make_batch()
    for out in (CutMix(probability=0.0)(batch), NoPaste()(batch)):
        assert torch.equal(out["image"], batch["image"]) and torch.equal(out["seg"], batch["seg"])
        assert not out["pasted"].any()
