import torch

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
