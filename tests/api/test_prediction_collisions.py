"""predict over inputs whose stems collide (two folders holding frame.png, a.png beside a.jpg):
one set of outputs per input, names kept for every other input, predict.json listing them all."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import selseg
from selseg.api import ArgumentError
from selseg.api.prediction import output_names
from selseg.cli.main import main

CHECKPOINT = Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt"


def image(path: Path, seed: int) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.random.default_rng(seed).integers(0, 255, (24, 32, 3), dtype=np.uint8)).save(path)
    return path


def test_names_keep_stems_and_tell_collisions_apart(tmp_path):
    files = [tmp_path / p for p in ("left/frame.png", "right/frame.png", "left/other.png", "c/x.jpg", "c/x.png",
                                    "d/sub/y.png", "e/sub/y.png", "f/Frame.png")]
    assert output_names(files) == ["left__frame", "right__frame", "other", "x.jpg", "x.png", "d__sub__y", "e__sub__y",
                                   "f__Frame"]
    assert output_names([tmp_path / "a/f0000.png", tmp_path / "a/f0001.png"]) == ["f0000", "f0001"]


def test_a_collision_no_name_resolves_is_refused(tmp_path):
    clash = [tmp_path / "left/frame.png", tmp_path / "right/frame.png", tmp_path / "z/left__frame.png"]
    with pytest.raises(ArgumentError, match=r"inputs: \S*/left/frame.png and \S*/z/left__frame.png would both write left__frame_\*"):
        output_names(clash)
    with pytest.raises(ArgumentError, match="would both write"):  # one name on macOS / Windows file systems
        output_names([tmp_path / "a/Frame.png", tmp_path / "a/frame.png"])


def test_predict_writes_one_set_of_outputs_per_input(tmp_path):
    inputs = [image(tmp_path / "in/left/frame.png", 0), image(tmp_path / "in/right/frame.png", 1),
              image(tmp_path / "in/c/x.png", 2), image(tmp_path / "in/c/x.jpg", 3), image(tmp_path / "in/solo.png", 4)]
    out = tmp_path / "out"
    # folders and a file inside one of them: every image once
    run = selseg.predict(CHECKPOINT, [tmp_path / "in/left", tmp_path / "in/right", tmp_path / "in/c",
                                      tmp_path / "in/solo.png", tmp_path / "in/c/x.png"], out=out, threshold=0.5)
    assert sorted(map(str, run.images)) == sorted(map(str, inputs))
    assert sorted(run.names) == ["left__frame", "right__frame", "solo", "x.jpg", "x.png"]
    listing = json.loads((out / "predict.json").read_text())
    assert listing["images"] == [str(p) for p in run.images]
    written = {entry["image"]: entry["outputs"] for entry in listing["outputs"]}
    assert set(written) == {str(p) for p in inputs}
    files = [name for names in written.values() for name in names]
    assert len(files) == len(set(files)) == 5 * 6 and sorted(files) == sorted(p.name for p in out.iterdir()
                                                                              if p.name != "predict.json")
    # each output is its own input's: the scores of the two frame.png differ
    assert not np.array_equal(np.load(out / "left__frame_ood.npy"), np.load(out / "right__frame_ood.npy"))


def test_predict_refuses_an_unresolvable_collision_before_writing(tmp_path, capsys):
    image(tmp_path / "a/Frame.png", 0), image(tmp_path / "a/frame.png", 1)
    assert main(["predict", "--checkpoint", str(CHECKPOINT), str(tmp_path / "a"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "would both write" in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()
