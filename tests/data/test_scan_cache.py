"""Dataset scans recorded in the run folder: read back instead of re-reading every label map
when the files are unchanged (DDP ranks > 0, resumed runs), scanned again when one changed."""

import json
import os

import numpy as np
import pytest
import torch
from PIL import Image

from selseg.data.datamodule import SelSegDataModule
from selseg.data.errors import DatasetError
from selseg.data.labelled import LabelledDataset
from selseg.data.scan_cache import SCANS_FILE
from tests.training.test_training import tiny_cfg, trees  # noqa: F401 (fixture)


def test_recorded_scans_are_used_until_a_file_changes(tmp_path, trees, monkeypatch):  # noqa: F811
    data = tiny_cfg(tmp_path, trees).data
    first = SelSegDataModule(data)
    assert first.scans.hits == 0
    first.scans.write(tmp_path)
    record = json.loads((tmp_path / SCANS_FILE).read_text())
    assert len(record) == 2  # train and val

    real_scan = LabelledDataset.scan_raw
    calls = []

    def counting(self, *args, **kwargs):
        calls.append(self.split)
        return real_scan(self, *args, **kwargs)

    monkeypatch.setattr(LabelledDataset, "scan_raw", counting)
    again = SelSegDataModule(data, scans_from=tmp_path / SCANS_FILE)
    assert calls == [] and again.scans.hits == 2  # no label map read
    assert torch.equal(again.class_pixel_counts, first.class_pixel_counts)
    assert again.train_set.frame_sizes == first.train_set.frame_sizes

    # one changed label map: its split is read (and checked) again, the other is not
    label = sorted((trees[0] / "trainannot").iterdir())[0]
    ids = np.asarray(Image.open(label)).copy()
    ids[:4, :4] = 1 if ids[0, 0] != 1 else 2  # another class there
    Image.fromarray(ids).save(label)
    os.utime(label, ns=(label.stat().st_atime_ns, label.stat().st_mtime_ns + 10**9))
    changed = SelSegDataModule(data, scans_from=tmp_path / SCANS_FILE)
    assert calls == ["train"] and changed.scans.hits == 1
    assert not torch.equal(changed.class_pixel_counts, first.class_pixel_counts)
    # ... and a broken one is an error again, not a recorded pass
    ids[0, 0] = 200
    Image.fromarray(ids).save(label)
    os.utime(label, ns=(label.stat().st_atime_ns, label.stat().st_mtime_ns + 2 * 10**9))
    with pytest.raises(DatasetError, match="label ids \\[200\\]"):
        SelSegDataModule(data, scans_from=tmp_path / SCANS_FILE)
    # a damaged record is not trusted
    (tmp_path / SCANS_FILE).write_text("{not json")
    ids[0, 0] = 0
    Image.fromarray(ids).save(label)
    assert SelSegDataModule(data, scans_from=tmp_path / SCANS_FILE).scans.hits == 0
    for damaged in ("[1, 2]", json.dumps({k: {"raw": [1]} for k in record})):  # valid JSON, not a record
        (tmp_path / SCANS_FILE).write_text(damaged)
        assert SelSegDataModule(data, scans_from=tmp_path / SCANS_FILE).scans.hits == 0
