"""docs/deployment.md's perception-node block, run as it is written there, on an int8 graph of
the small fixture checkpoint."""

import re
from pathlib import Path

import numpy as np

import selseg
from tests.fakedata import write_segnet_tree

DOC = Path(__file__).parents[2] / "docs" / "deployment.md"
CHECKPOINT = Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt"


def test_the_perception_node_block_runs_as_written(tmp_path, monkeypatch, capsys):
    frames = write_segnet_tree(tmp_path / "frames", {"train": 6}, size=(64, 80))
    selseg.export_onnx(CHECKPOINT, out=tmp_path / "selseg.onnx", height=64, width=80, int8=True,
                       calibration_images=frames / "train", calibration_count=6)
    monkeypatch.chdir(tmp_path)
    block = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)[0]
    scope: dict = {}
    exec(compile(block, str(DOC), "exec"), scope)
    table = selseg.load_checkpoint(CHECKPOINT)[1].class_table
    assert str(tuple(table.class_names)) in capsys.readouterr().out
    ids, trusted = scope["ids"], scope["trusted"]
    assert ids.shape == trusted.shape == (720, 1280) and ids.dtype == np.uint8 and trusted.dtype == bool
    p = scope["predictor"](np.zeros((720, 1280, 3), np.uint8))
    assert np.array_equal(trusted, p.score < 0.5)
