import torch
from torchvision import tv_tensors

from selseg.data.transforms import OoDImageTransform, PairedTransform


def test_image_and_label_get_the_same_crop_and_flip():
    # the label encodes the pixel's column, the image's red channel encodes it too
    cols = torch.arange(60).repeat(40, 1)
    image = torch.stack([cols, cols, cols]).to(torch.uint8)
    seg = cols.to(torch.uint8)
    for seed in range(5):
        torch.manual_seed(seed)
        img_out, seg_out = PairedTransform(crop=(20, 30), hflip=True)(image, seg)
        assert img_out.shape == (3, 20, 30) and seg_out.shape == (20, 30)
        assert torch.equal(img_out[0], seg_out)


def test_resize_keeps_label_values():
    seg = torch.randint(0, 4, (40, 60), dtype=torch.uint8)
    seg[:5] = 255
    _, out = PairedTransform(resize=(23, 37))(torch.zeros(3, 40, 60, dtype=torch.uint8), seg)
    assert out.shape == (23, 37) and set(out.unique().tolist()) <= {0, 1, 2, 3, 255}


def test_ood_transform_size():
    assert OoDImageTransform((16, 24))(torch.zeros(3, 50, 70, dtype=torch.uint8)).shape == (3, 16, 24)


def test_ood_image_smaller_than_the_crop_is_upscaled(tmp_path):
    import numpy as np
    from PIL import Image

    from selseg.data.image_folder import UnlabelledImageFolder

    Image.fromarray(np.zeros((10, 12), np.uint8)).save(tmp_path / "tiny.png")  # grey, smaller than the crop
    folder = UnlabelledImageFolder(tmp_path, transform=OoDImageTransform((32, 48)))
    assert folder[0].shape == (3, 32, 48)


def test_random_scale_draws_its_factor_uniformly_and_keeps_the_aspect():
    from selseg.data.transforms import RandomScale

    image, seg = torch.zeros(3, 40, 60, dtype=torch.uint8), torch.zeros(40, 60, dtype=torch.uint8)
    heights = []
    for seed in range(300):
        torch.manual_seed(seed)
        img_out, seg_out = RandomScale((0.5, 2.0))(tv_tensors.Image(image), tv_tensors.Mask(seg))
        h, w = seg_out.shape
        assert img_out.shape == (3, h, w) and 20 <= h <= 80 and abs(w - 1.5 * h) <= 1.0
        heights.append(h)
    factors = torch.tensor(heights, dtype=torch.float64) / 40
    # uniform on [0.5, 2]: mean 1.25, standard deviation 1.5 / sqrt(12) = 0.433; both ends reached
    assert abs(factors.mean() - 1.25) < 0.08 and abs(factors.std() - 0.433) < 0.05
    assert factors.min() < 0.55 and factors.max() > 1.95


def test_random_scale_is_raised_to_the_crop_with_the_aspect_kept():
    from selseg.data.transforms import RandomScale

    # factors 0.1-0.2 of 40x60 are smaller than 30x30: the factor becomes 30/40, so 30x45
    _, seg_out = RandomScale((0.1, 0.2), (30, 30))(tv_tensors.Image(torch.zeros(3, 40, 60, dtype=torch.uint8)),
                                                  tv_tensors.Mask(torch.zeros(40, 60, dtype=torch.uint8)))
    assert seg_out.shape == (30, 45)
    out, _ = PairedTransform(crop=(30, 30), scale=(0.1, 0.2))(torch.zeros(3, 40, 60, dtype=torch.uint8),
                                                               torch.zeros(40, 60, dtype=torch.uint8))
    assert out.shape == (3, 30, 30)


def test_image_and_label_get_the_same_scale_crop_and_flip():
    # right half class 1, and the image bright there: away from the one edge they must agree
    seg = torch.zeros(40, 60, dtype=torch.uint8)
    seg[:, 30:] = 1
    image = (seg * 200).expand(3, 40, 60).contiguous()
    edges = 0
    for seed in range(20):
        torch.manual_seed(seed)
        img_out, seg_out = PairedTransform(crop=(20, 30), hflip=True, scale=(0.5, 1.5))(image, seg)
        assert img_out.shape == (3, 20, 30) and set(seg_out.unique().tolist()) <= {0, 1}
        plain = (img_out[0] == 0) | (img_out[0] == 200)
        assert torch.equal(img_out[0][plain], seg_out[plain] * 200)
        edges = max(edges, int((~plain).sum()))
    assert edges <= 20 * 4  # the blended edge: a few columns of the 20 rows


def test_the_datamodule_rescales_training_frames_by_data_random_scale(tmp_path):
    from torchvision.transforms.v2 import functional as F

    from selseg.config import load_config
    from selseg.data.datamodule import SelSegDataModule
    from selseg.data.formats import labelled_dataset
    from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree
    from tests.test_config_validation import DEMO

    trees = write_segnet_tree(tmp_path / "camvid"), write_ood_folder(tmp_path / "ood")
    # a 64x64 frame halved is 32x32, the whole crop: the item is the frame resized twice
    cfg = load_config(DEMO, tiny_overrides(tmp_path, *trees) + [
        "data.resize=[64,64]", "data.crop_size=[32,32]", "data.random_scale=[0.5,0.5]", "data.hflip=false",
        "data.in_dist.class_table=synthetic_streets"])
    item = SelSegDataModule(cfg.data).train_set[0]
    raw = labelled_dataset("segnet", trees[0], "train", "synthetic_streets")[0]
    image = F.resize(F.resize(tv_tensors.Image(raw["image"]), [64, 64], antialias=True), [32, 32], antialias=True)
    seg = F.resize(F.resize(tv_tensors.Mask(raw["seg"]), [64, 64]), [32, 32])
    assert torch.equal(item["image"], image.as_subclass(torch.Tensor))
    assert torch.equal(item["seg"], seg.as_subclass(torch.Tensor))
