"""experiments/frame_weight_sweep.py: the pooled coverage mIoU of max-softmax weighted by the
frame's mean confidence, for each weight."""

import json
import sys

import numpy as np
import pytest
import torch
from PIL import Image

from tests.experiment.scripts import CHECKPOINT, load_script

IGNORE = 11


def load():
    return load_script("frame_weight_sweep")


def test_the_weighted_score_is_max_softmax_times_the_frames_mean_to_the_gamma():
    p = torch.tensor([[0.9, 0.5], [0.7, 0.3]], dtype=torch.float64)
    torch.testing.assert_close(load().frame_weighted(p, 2.0), 1 - p * 0.6 ** 2)
    torch.testing.assert_close(load().frame_weighted(p, 0.0), 1 - p)


def test_the_table_matches_the_scorers_of_the_library_on_the_network_outputs(tmp_path, monkeypatch, capsys):
    from selseg.evaluation.scores import SCORERS
    from selseg.evaluation.selective import coverage_curve, miou_at
    from selseg.model.checkpoint import load_checkpoint

    model, meta = load_checkpoint(CHECKPOINT)
    k = len(meta.class_table.class_names)
    folder = tmp_path / "val-shifted"
    (folder / "images").mkdir(parents=True)
    (folder / "labels").mkdir()
    rng = np.random.default_rng(0)
    expected = {"max_softmax": [], "frame_max_softmax": []}
    preds, trues = [], []
    for stem in ("a", "b", "c"):
        image = rng.integers(0, 256, (32, 48, 3), dtype=np.uint8)
        if stem == "b":
            image = (image * 0.2).astype(np.uint8)  # a darker frame: another mean confidence
        label = rng.integers(0, k, (32, 48)).astype(np.uint8)
        label[:4] = IGNORE
        Image.fromarray(image).save(folder / "images" / f"{stem}.png")
        Image.fromarray(label).save(folder / "labels" / f"{stem}.png")
        with torch.no_grad():
            out = model(torch.from_numpy(image).permute(2, 0, 1)[None])
        keep = torch.from_numpy(label != IGNORE)
        for name in expected:
            expected[name].append(SCORERS[name](out)[0][keep].double())
        preds.append(out["seg_logits"].argmax(1)[0][keep])
        trues.append(torch.from_numpy(label.astype(np.int64))[keep])
    (folder / "manifest.json").write_text(json.dumps({"ignore_id": IGNORE, "frames": {}}))
    monkeypatch.setattr(sys, "argv", ["frame_weight_sweep.py", str(CHECKPOINT), str(folder), "--gammas", "0", "1",
                                      "--coverage", "0.6"])
    load().main()
    lines = [l.split(" | ") for l in capsys.readouterr().out.splitlines() if l.startswith("| ") and l[2].isdigit()]
    assert [l[0] for l in lines] == ["| 0", "| 1"]
    pred, true = torch.cat(preds), torch.cat(trues)
    for (_, miou, aurc), name in zip(lines, ("max_softmax", "frame_max_softmax")):
        want = coverage_curve(torch.cat(expected[name]), pred, true, k, coverages=(0.6,))
        assert float(miou) == pytest.approx(miou_at(want["curve"], 0.6), abs=6e-4)
        assert float(aurc.rstrip(" |")) == pytest.approx(want["aurc"], abs=6e-4)


def test_bad_input_is_one_line(tmp_path, monkeypatch, capsys):
    folder = tmp_path / "nothing"
    folder.mkdir()
    for argv, message in (([str(CHECKPOINT), str(folder)], "not a built test set's manifest"),
                          ([str(CHECKPOINT), str(folder), "--coverage", "1.5"], "not in (0, 1]"),
                          ([str(CHECKPOINT), str(folder), "--gammas", "-1"], "a weight is >= 0")):
        monkeypatch.setattr(sys, "argv", ["frame_weight_sweep.py", *argv])
        with pytest.raises(SystemExit) as stop:
            load().main()
        assert stop.value.code == 2 and message in capsys.readouterr().err
    (folder / "manifest.json").write_text(json.dumps({"ignore_id": IGNORE}))
    (folder / "images").mkdir()
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(folder / "images" / "a.png")
    monkeypatch.setattr(sys, "argv", ["frame_weight_sweep.py", str(CHECKPOINT), str(folder)])
    with pytest.raises(SystemExit):
        load().main()
    assert "a.png: missing" in capsys.readouterr().err
