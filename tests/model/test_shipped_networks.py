"""Every network the zoo ships (selseg/zoo/registry.yaml): its file whole (sha256, size), its
config and model card present, and its outputs on real CamVid frames as recorded when it was
shipped, so that a change of weights or of pre-processing fails here."""

import json
from pathlib import Path

import numpy as np
import pytest

from selseg.config import load_config
from selseg.api.zoo import REFERENCE_FRAMES, reference_outputs
from selseg.model.zoo import file_sha256, reference_file, shipped_networks

ROOT = Path(__file__).parents[2]
CAMVID_TEST = ROOT.parent / "shared" / "data" / "camvid" / "test"
NETWORKS = list(shipped_networks().values())


@pytest.mark.parametrize("network", NETWORKS, ids=[n.name for n in NETWORKS])
def test_a_shipped_network_is_whole_and_documented(network):
    assert network.path.is_file() and file_sha256(network.path) == network.sha256
    assert network.path.stat().st_size <= 40 * 2**20
    assert (ROOT / network.card).is_file() and network.name in (ROOT / network.card).read_text()
    load_config(ROOT / network.config)  # the config that trains it still loads
    assert reference_file(network).is_file()


@pytest.mark.integration
@pytest.mark.skipif(not CAMVID_TEST.is_dir(), reason="no CamVid here (../shared/data)")
@pytest.mark.parametrize("network", NETWORKS, ids=[n.name for n in NETWORKS])
def test_a_shipped_network_segments_real_frames_as_recorded(network):
    recorded = json.loads(reference_file(network).read_text())
    got = reference_outputs(network.name, [CAMVID_TEST / f for f in REFERENCE_FRAMES])
    for r, g in zip(recorded, got, strict=True):
        assert g["frame"] == r["frame"] and g["pixels"] == r["pixels"]
        # the same segmentation, up to a few pixels on class borders (another CPU's rounding)
        assert np.abs(np.subtract(g["class_pixels"], r["class_pixels"])).sum() <= 0.002 * r["pixels"], g["frame"]
        assert g["mean_ood_probability"] == pytest.approx(r["mean_ood_probability"], abs=1e-3)
