"""The frame cache: the same training items as decoding every sample, draw for draw; rebuilt
when a file changes; never half-written."""

import os

import numpy as np
import pytest
import torch
from PIL import Image

from selseg.data.datamodule import SelSegDataModule
from selseg.data.frame_cache import DecodedArrays
from tests.training.test_training import tiny_cfg, trees  # noqa: F401 (fixture)


def _items(dm: SelSegDataModule, n: int, seed: int = 0) -> list[dict]:
    torch.manual_seed(seed)
    items = dm.training_items()
    return [items[i % len(items)] for i in range(n)]


@pytest.mark.parametrize("extra", [[], ["data.random_scale=[0.8,1.6]"], ["data.resize=null", "data.crop_size=[32,32]"]])
def test_cached_items_equal_decoded_ones_draw_for_draw(tmp_path, trees, extra):  # noqa: F811
    data = tiny_cfg(tmp_path, trees, extra=["data.resize=[36,44]", "data.crop_size=[24,24]", *extra]).data
    plain = SelSegDataModule(data)
    cached = SelSegDataModule(data, cache_dir=tmp_path / "cache")
    assert cached.cache_dir is not None and plain.cache_dir is None
    for a, b in zip(_items(plain, 20), _items(cached, 20)):
        assert a["name"] == b["name"]
        for key in ("image", "seg", "ood_image"):
            assert a[key].dtype == b[key].dtype and torch.equal(a[key], b[key]), key
    files = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert len(files) == 4 and not any(".tmp" in f for f in files)  # frames and images: data + index each


def test_data_cache_frames_false_decodes_every_sample(tmp_path, trees):  # noqa: F811
    data = tiny_cfg(tmp_path, trees, extra=["data.cache_frames=false"]).data
    dm = SelSegDataModule(data, cache_dir=tmp_path / "cache")
    assert dm.cache_dir is None
    dm.training_items()
    assert not (tmp_path / "cache").exists()


def test_a_changed_frame_builds_a_new_cache(tmp_path, trees):  # noqa: F811
    data = tiny_cfg(tmp_path, trees).data
    first = SelSegDataModule(data, cache_dir=tmp_path / "cache")
    first.training_items()
    before = {p.name for p in (tmp_path / "cache").glob("frames-*.u8")}
    image = first.train_set.pairs[0].image
    pixels = np.asarray(Image.open(image)).copy()
    pixels[:4] = 255 - pixels[:4]
    Image.fromarray(pixels).save(image)
    os.utime(image, ns=(os.stat(image).st_atime_ns, os.stat(image).st_mtime_ns + 10**9))
    again = SelSegDataModule(data, cache_dir=tmp_path / "cache")
    torch.manual_seed(0)
    item = again.training_items().in_dist[0]
    after = {p.name for p in (tmp_path / "cache").glob("frames-*.u8")}
    assert len(after - before) == 1  # a new key
    plain = SelSegDataModule(data)
    torch.manual_seed(0)
    assert torch.equal(item["image"], plain.training_items().in_dist[0]["image"])


def test_arrays_round_trip_and_refuse_other_dtypes(tmp_path):
    rng = np.random.default_rng(0)
    items = [(rng.integers(0, 256, (3, h, w), dtype=np.uint8), rng.integers(0, 256, (h, w), dtype=np.uint8))
             for h, w in [(4, 5), (7, 3), (1, 1)]]
    arrays = DecodedArrays.build(tmp_path, "t", "key", iter(items), 3)
    assert len(arrays) == 3
    for want, got in zip(items, (arrays[i] for i in range(3))):
        assert all(np.array_equal(a, b) for a, b in zip(want, got))
    again = DecodedArrays.build(tmp_path, "t", "key", iter(()), 3)  # found: nothing written
    assert np.array_equal(again[1][0], items[1][0])
    with pytest.raises(TypeError, match="uint8"):
        DecodedArrays.build(tmp_path, "f", "key", iter([(np.zeros(3, np.float32),)]), 1)
    with pytest.raises(RuntimeError, match="2 items written, 3 expected"):
        DecodedArrays.build(tmp_path, "g", "key", iter(items[:2]), 3)
    assert not list(tmp_path.glob("g-*"))  # nothing left behind, not even the partial file
