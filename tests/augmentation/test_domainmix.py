import math

import numpy as np
import pytest
import torch
from skimage.color import rgb2hsv

from selseg.augmentation import DomainMix
from selseg.augmentation.functional import blend, gamma_for_mean, gaussian_alpha, match_hue_value
from selseg.conventions import IGNORE_INDEX, OOD


def make_batch(b=6, h=30, w=40, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"image": torch.randint(0, 256, (b, 3, h, w), generator=g, dtype=torch.uint8),
            "seg": torch.randint(0, 5, (b, h, w), generator=g).to(torch.uint8),
            "ood_target": torch.zeros(b, h, w, dtype=torch.uint8),
            "ood_image": torch.randint(0, 256, (b, 3, h, w), generator=g, dtype=torch.uint8)}


def plain(**kw):
    """DomainMix with blending, colour matching and jitter off: pixels are copied exactly."""
    args = dict(max_crops=1, blend_sigma=(0.0, 0.0), match_hue_value=False, jitter=(0, 0, 0, 0))
    args.update(kw)
    return DomainMix(**args)


def test_labels_follow_pixels_in_every_direction():
    batch = make_batch(b=8)
    aug = plain(ood_background_probability=0.5, same_dataset_probability=0.5)
    params = aug.sample(8, 30, 40, torch.Generator().manual_seed(3))
    out = aug.apply(params, batch)
    pool = torch.cat([batch["image"], batch["ood_image"]]).float() / 255
    pool_seg = torch.cat([batch["seg"], torch.full_like(batch["seg"], IGNORE_INDEX)])
    pool_ood = torch.cat([batch["ood_target"], torch.full_like(batch["ood_target"], OOD)])
    seen = set()
    for b in range(8):
        bg = b + 8 * int(params.background_is_ood[b])
        exp_img, exp_seg, exp_ood = pool[bg].clone(), pool_seg[bg].clone(), pool_ood[bg].clone()
        if params.active[b, 0]:
            src = int(params.src_index[b, 0])
            t, l, h, w = params.src_box[b, 0].tolist()
            dt, dl = params.dst_pos[b, 0].tolist()
            exp_img[:, dt:dt + h, dl:dl + w] = pool[src][:, t:t + h, l:l + w]
            exp_seg[dt:dt + h, dl:dl + w] = pool_seg[src][t:t + h, l:l + w]
            exp_ood[dt:dt + h, dl:dl + w] = pool_ood[src][t:t + h, l:l + w]
            seen.add((bool(params.background_is_ood[b]), src >= 8))
        torch.testing.assert_close(out["image"][b], exp_img, atol=1e-6, rtol=0)
        assert torch.equal(out["seg"][b], exp_seg) and torch.equal(out["ood_target"][b], exp_ood)
    assert len(seen) >= 3  # several of: OoD->ID, ID->ID, ID->OoD, OoD->OoD


def test_ood_background_carries_ood_labels_and_id_crops_carry_theirs():
    batch = make_batch()
    out = plain(ood_background_probability=1.0, same_dataset_probability=0.0, probability=1.0)(batch, torch.Generator().manual_seed(1))
    pasted = out["pasted"]
    assert torch.all(out["ood_target"][~pasted] == OOD) and torch.all(out["seg"][~pasted] == IGNORE_INDEX)
    assert torch.all(out["ood_target"][pasted] == 0) and torch.all(out["seg"][pasted] < 5)


def hsv_stats(rgb, mask):
    """Independent oracle: scikit-image HSV, circular mean hue (radians), mean value."""
    hsv = rgb2hsv(rgb.permute(1, 2, 0).numpy().astype(np.float64))
    m = mask.numpy()
    ang = 2 * np.pi * hsv[..., 0][m]
    return math.atan2(np.sin(ang).mean(), np.cos(ang).mean()), hsv[..., 2][m].mean()


def circular_gap(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


@pytest.mark.parametrize("crop_hue, target_hue", [(0.05, 0.55), (0.97, 0.03), (0.3, 0.8)])
def test_hue_value_matching(crop_hue, target_hue):
    from skimage.color import hsv2rgb

    rng = np.random.default_rng(0)

    def patch(hue, value):
        hsv = np.stack([(hue + rng.normal(0, 0.02, (20, 20))) % 1, rng.uniform(0.5, 0.9, (20, 20)),
                        np.clip(value + rng.normal(0, 0.05, (20, 20)), 0.1, 0.9)], -1)
        return torch.from_numpy(hsv2rgb(hsv)).permute(2, 0, 1).float()

    crop, target = patch(crop_hue, 0.7)[None], patch(target_hue, 0.35)[None]
    region = torch.zeros(1, 1, 20, 20, dtype=torch.bool)
    region[..., 4:16, 3:17] = True
    th, tv = hsv_stats(target[0], region[0, 0])
    ch, cv = hsv_stats(crop[0], region[0, 0])
    assert circular_gap(ch, th) > 0.3 and abs(cv - tv) > 0.2  # different before
    mh, mv = hsv_stats(match_hue_value(crop, region, target, region)[0], region[0, 0])
    assert circular_gap(mh, th) < 0.02 and abs(mv - tv) < 0.01


def chroma_weighted_stats(rgb, mask):
    """Independent oracle for ``chroma_gamma``: scikit-image HSV, circular mean hue weighted by
    chroma (s x v), mean value."""
    hsv = rgb2hsv(rgb.permute(1, 2, 0).numpy().astype(np.float64))
    m = mask.numpy()
    ang, chroma = 2 * np.pi * hsv[..., 0][m], (hsv[..., 1] * hsv[..., 2])[m]
    return math.atan2((chroma * np.sin(ang)).sum(), (chroma * np.cos(ang)).sum()), hsv[..., 2][m].mean()


def hsv_image(hue, sat, val):
    from skimage.color import hsv2rgb

    return torch.from_numpy(hsv2rgb(np.stack([hue % 1, sat, val], -1))).permute(2, 0, 1).float()[None]


def test_chroma_gamma_matches_chroma_weighted_hue_and_mean_value_without_clipping():
    rng = np.random.default_rng(1)
    # target: mostly grey road (low saturation, random hues) with some blue (hue 0.6) pixels; bright
    grey = rng.uniform(size=(24, 24)) < 0.7
    target = hsv_image(np.where(grey, rng.uniform(size=(24, 24)), 0.6 + rng.normal(0, 0.02, (24, 24))),
                       np.where(grey, rng.uniform(0.0, 0.06, (24, 24)), rng.uniform(0.4, 0.8, (24, 24))),
                       rng.uniform(0.75, 0.95, (24, 24)))
    # crop: leaves with dark and bright parts (an additive shift to the target's mean clips), whose
    # hue runs with the value (dark green to bright yellow): the gamma changes the chroma weights
    value = rng.uniform(0.15, 0.98, (24, 24))
    crop = hsv_image(0.35 - 0.2 * value + rng.normal(0, 0.01, (24, 24)), rng.uniform(0.5, 0.9, (24, 24)), value)
    region = torch.zeros(1, 1, 24, 24, dtype=torch.bool)
    region[..., 2:22, 3:21] = True
    th, tv = chroma_weighted_stats(target[0], region[0, 0])
    assert circular_gap(th, 2 * np.pi * 0.6) < 0.1  # the oracle's target hue is the blue, not the grey noise
    out = match_hue_value(crop, region, target, region, "chroma_gamma")
    mh, mv = chroma_weighted_stats(out[0], region[0, 0])
    assert circular_gap(mh, th) < 0.02 and abs(mv - tv) < 0.01
    v_in, v_out = rgb2hsv(crop[0].permute(1, 2, 0).numpy())[..., 2], rgb2hsv(out[0].permute(1, 2, 0).numpy())[..., 2]
    m = region[0, 0].numpy()
    order = np.argsort(v_in[m], kind="stable")
    assert np.all(np.diff(v_out[m][order]) >= -1e-4)  # monotone: the crop keeps its shading
    assert (v_out[m] > 0.995).sum() == (v_in[m] > 0.995).sum()  # nothing washed out to white
    shifted = rgb2hsv(match_hue_value(crop, region, target, region, "shift")[0].permute(1, 2, 0).numpy())[..., 2]
    assert (shifted[m] > 0.995).sum() > 20  # what the additive shift does to the same crop


@pytest.mark.parametrize("noise", [0, 2])
def test_chroma_gamma_keeps_the_hue_of_a_crop_pasted_on_grey(noise):
    rng = np.random.default_rng(2)
    level = torch.from_numpy(rng.uniform(0.2, 0.8, (16, 16))).float()
    # exact greys (HSV hue 0, red, by convention), or greys with +-noise/255 per channel (JPEG-like)
    target = (level.expand(1, 3, 16, 16) + torch.from_numpy(rng.integers(-noise, noise + 1, (1, 3, 16, 16)) / 255)).float()
    crop = hsv_image(0.33 + rng.normal(0, 0.01, (16, 16)), np.full((16, 16), 0.7), rng.uniform(0.3, 0.7, (16, 16)))
    region = torch.ones(1, 1, 16, 16, dtype=torch.bool)
    hue = lambda x: rgb2hsv(x[0].permute(1, 2, 0).numpy())[..., 0]
    gentle, literal = match_hue_value(crop, region, target, region, "chroma_gamma"), \
        match_hue_value(crop, region, target, region, "shift")
    assert np.abs(hue(gentle) - hue(crop)).max() < 2e-3 + 0.004 * noise  # turns (1 = 2 pi)
    assert circular_gap(2 * np.pi * np.median(hue(literal)), 2 * np.pi * 0.33) > 1.0  # the literal rule recolours
    if not noise:
        assert circular_gap(2 * np.pi * np.median(hue(literal)), 0.0) < 0.3  # ... green to red
    assert abs(rgb2hsv(gentle[0].permute(1, 2, 0).numpy())[..., 2].mean() - level.mean().item()) < 0.01


def test_chroma_gamma_leaves_empty_regions_alone_and_black_black():
    rng = np.random.default_rng(4)
    crop = torch.from_numpy(rng.uniform(0.1, 0.9, (2, 3, 12, 12))).float()
    crop[0, :, :4] = 0.0  # black rows
    target = torch.from_numpy(rng.uniform(0.6, 1.0, (2, 3, 12, 12))).float()
    region = torch.ones(2, 1, 12, 12, dtype=torch.bool)
    region[1] = False  # second sample: nothing to match
    out = match_hue_value(crop, region, target, region, "chroma_gamma")
    assert torch.allclose(out[1], crop[1], atol=1e-5)
    assert torch.equal(out[0, :, :4], crop[0, :, :4])  # black stays black (a gamma curve fixes 0)
    assert out[0, :, 4:].mean() > crop[0, :, 4:].mean() + 0.05  # the rest brightened towards the target


@pytest.mark.parametrize("target", [0.05, 0.3, 0.62, 0.9])
def test_gamma_for_mean_against_brentq(target):
    from scipy.optimize import brentq

    rng = np.random.default_rng(3)
    v = rng.uniform(0.05, 0.95, (1, 1, 10, 12))
    w = (rng.uniform(size=v.shape) < 0.6).astype(np.float64)
    expected = brentq(lambda g: (v ** g * w).sum() / w.sum() - target, 1 / 16, 16)
    got = gamma_for_mean(torch.from_numpy(v).float(), torch.from_numpy(w).float(), torch.tensor([target]))
    assert got.item() == pytest.approx(expected, rel=1e-3)


def border_gradient(image, col):
    """Mean absolute horizontal gradient at the crop's left edge, and the gradient energy."""
    gx = image[..., 1:] - image[..., :-1]
    return gx[..., col - 1].abs().mean().item(), (gx ** 2).sum().item()


def test_gaussian_blend_lowers_the_gradient_at_the_border():
    bg, layer = torch.full((1, 1, 32, 32), 0.2), torch.full((1, 1, 32, 32), 0.8)
    hard = torch.zeros(1, 1, 32, 32, dtype=torch.bool)
    hard[..., 8:24, 10:26] = True
    hard_paste = blend(bg, layer, hard.float())
    soft_paste = blend(bg, layer, gaussian_alpha(hard, torch.tensor([2.0])))
    (g_hard, e_hard), (g_soft, e_soft) = border_gradient(hard_paste, 10), border_gradient(soft_paste, 10)
    assert g_soft < 0.5 * g_hard and e_soft < 0.5 * e_hard
    assert torch.equal(gaussian_alpha(hard, torch.tensor([0.0])), hard.float())


def test_same_dataset_rate_and_sources():
    aug = DomainMix(max_crops=3, same_dataset_probability=0.25, ood_background_probability=0.4)
    p = aug.sample(2000, 32, 32, torch.Generator().manual_seed(0))
    same = p.same_dataset[p.active]
    n = same.numel()
    assert abs(same.float().mean().item() - 0.25) < 4 * math.sqrt(0.25 * 0.75 / n)
    bg = p.background_is_ood[:, None].expand_as(p.src_index)
    src_ood = p.src_index >= 2000
    src_sample = p.src_index % 2000
    own = torch.arange(2000)[:, None].expand_as(p.src_index)
    assert torch.equal((src_ood == bg)[p.active], p.same_dataset[p.active])
    assert torch.all(src_sample[p.same_dataset] != own[p.same_dataset])  # another sample's image
    assert torch.all(src_sample[~p.same_dataset] == own[~p.same_dataset])
    assert abs(p.background_is_ood.float().mean().item() - 0.4) < 0.05


def test_deterministic_given_a_seed():
    batch = make_batch()
    a = DomainMix()(batch, torch.Generator().manual_seed(7))
    b = DomainMix()(batch, torch.Generator().manual_seed(7))
    c = DomainMix()(batch, torch.Generator().manual_seed(8))
    assert torch.equal(a["image"], b["image"]) and torch.equal(a["seg"], b["seg"])
    assert not torch.equal(a["image"], c["image"])


@pytest.mark.parametrize("size", [(8, 8), (17, 23), (64, 200), (360, 480)])
def test_any_size_and_crops_stay_inside(size):
    h, w = size
    batch = make_batch(b=2, h=h, w=w)
    aug = DomainMix(max_crops=3, crop_area=(0.05, 0.9))
    p = aug.sample(2, h, w, torch.Generator().manual_seed(0))
    top, left, bh, bw = p.src_box.unbind(-1)
    assert torch.all(top + bh <= h) and torch.all(left + bw <= w)
    assert torch.all(p.dst_pos[..., 0] + bh <= h) and torch.all(p.dst_pos[..., 1] + bw <= w)
    out = aug.apply(p, batch)
    assert out["image"].shape == (2, 3, h, w) and 0 <= out["image"].min() and out["image"].max() <= 1


def test_border_ignore_marks_only_the_blended_band():
    batch = make_batch(b=4, h=48, w=48)
    aug = DomainMix(max_crops=1, blend_sigma=(3.0, 3.0), border_label="ignore", probability=1.0,
                    ood_background_probability=0.0, same_dataset_probability=0.0, crop_area=(0.2, 0.2))
    out = aug(batch, torch.Generator().manual_seed(2))
    hard = plain(ood_background_probability=0.0, same_dataset_probability=0.0, probability=1.0,
                 crop_area=(0.2, 0.2))(batch, torch.Generator().manual_seed(2))
    ignored = out["ood_target"] == IGNORE_INDEX
    assert ignored.any()
    # everything not ignored has the hard-paste label; the band hugs the crop border
    assert torch.equal(out["ood_target"][~ignored], hard["ood_target"][~ignored])
    assert ignored.float().mean() < 0.3


def test_jitter_changes_colours_and_zero_jitter_does_not():
    batch = make_batch()
    none = plain(probability=0.0)(batch)
    assert torch.allclose(none["image"], batch["image"].float() / 255, atol=1e-6)
    jittered = DomainMix(probability=0.0, jitter=(0.3, 0.3, 0.3, 0.1))(batch, torch.Generator().manual_seed(0))
    assert (jittered["image"] - none["image"]).abs().mean() > 0.02


def test_bad_inputs_are_refused():
    batch = make_batch()
    small = dict(batch, ood_image=batch["ood_image"][..., :10, :10])
    with pytest.raises(ValueError, match="same size|one size"):
        DomainMix()(small)
    grey = dict(batch, image=batch["image"][:, :1], ood_image=batch["ood_image"][:, :1])
    with pytest.raises(ValueError, match=r"\[B, 3, H, W\]"):
        DomainMix()(grey)
    with pytest.raises(ValueError, match="border_label"):
        DomainMix(border_label="soft")
    with pytest.raises(ValueError, match="hue_value_method"):
        DomainMix(hue_value_method="mean")
