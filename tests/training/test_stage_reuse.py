"""stages.NAME.weights_from: a stage trained by one run loaded by another instead of trained
again, and refused when the runs differ in what that stage's weights depend on."""

import json

import pytest
import torch

from selseg.config import ConfigError
from tests.training.test_training import load_state, tiny_cfg, trees  # noqa: F401 (fixture)


def test_a_reused_stage_is_loaded_not_trained(tmp_path, trees):  # noqa: F811
    from selseg.training.runner import train

    first = train(tiny_cfg(tmp_path / "a", trees))
    stage1 = first.run.stage_checkpoint("stage1")
    second = train(tiny_cfg(tmp_path / "b", trees, extra=[f"stages.stage1.weights_from={stage1}",
                                                          "stages.stage2.losses.failure=1.0"]))
    assert not second.run.stage_dir("stage1").exists() and not second.run.stage_checkpoint("stage1").exists()
    assert json.loads(second.run.status_path.read_text())["stages_done"] == ["stage1", "stage2"]
    s1, s2 = load_state(stage1), load_state(second.run.stage_checkpoint("stage2"))
    # stage 2 trains only the OoD decoder: everything else is the other run's stage 1, bit for bit
    assert all(torch.equal(s1[k], s2[k]) for k in s1 if not k.startswith("model.ood_decoder."))
    assert any(not torch.equal(s1[k], s2[k]) for k in s1 if k.startswith("model.ood_decoder."))
    # ... and the stage-2 weights differ from the first run's (another objective)
    other = load_state(first.run.stage_checkpoint("stage2"))
    assert any(not torch.equal(other[k], s2[k]) for k in s2 if k.startswith("model.ood_decoder."))


def test_reuse_is_refused_when_the_runs_differ(tmp_path, trees):  # noqa: F811
    from selseg.training.runner import train

    first = train(tiny_cfg(tmp_path / "a", trees, steps=(2, 1)))
    stage1, stage2 = first.run.stage_checkpoint("stage1"), first.run.stage_checkpoint("stage2")
    for extra, message in (
            (["loss.temperature=0.3"], "loss.temperature: 0.1 there, 0.3 here"),
            (["seed=7"], "seed"),
            (["stages.stage1.lr=0.01"], "stages.stage1.lr"),
            ([], "stages.stage1.max_steps: 2 there, 3 here")):
        with pytest.raises(ConfigError, match=message):
            train(tiny_cfg(tmp_path / "b", trees, extra=[f"stages.stage1.weights_from={stage1}", *extra]))
        assert not (tmp_path / "b" / "run" / "status.json").exists()  # refused before the folder is claimed
    with pytest.raises(ConfigError, match="checkpoint of stage 'stage2'"):
        train(tiny_cfg(tmp_path / "c", trees, steps=(2, 1), extra=[f"stages.stage1.weights_from={stage2}"]))
    with pytest.raises(FileNotFoundError, match="nope.ckpt"):
        train(tiny_cfg(tmp_path / "d", trees, steps=(2, 1), extra=[f"stages.stage1.weights_from={tmp_path}/nope.ckpt"]))


def test_a_corrupting_stage_2_corrupts_its_own_batches_only(tmp_path, trees, monkeypatch):  # noqa: F811
    """stages.stage2.corruption: every stage-2 training frame is corrupted (probability 1), no
    stage-1 frame and no validation frame; the reused stage 1 is still accepted."""
    import selseg.augmentation.frame_corruption as fc
    from selseg.training.runner import train

    first = train(tiny_cfg(tmp_path / "a", trees, steps=(2, 1)))
    calls = []
    real = fc.corrupt
    monkeypatch.setattr(fc, "corrupt", lambda frame, *a: calls.append(frame.shape) or real(frame, *a))
    second = train(tiny_cfg(tmp_path / "b", trees, steps=(2, 3), extra=[
        f"stages.stage1.weights_from={first.run.stage_checkpoint('stage1')}",
        "stages.stage2.corruption.probability=1.0", "stages.stage2.losses.failure=1.0"]))
    assert len(calls) == 3 * 4 and set(calls) == {(32, 32, 3)}  # 3 steps of batch 4, training crops only
    assert second.run.stage_checkpoint("stage2").is_file()
    # both stages trained here: stage 1's 2 steps see no corruption, stage 2's 1 step all 4 frames
    calls.clear()
    train(tiny_cfg(tmp_path / "c", trees, steps=(2, 1), extra=["stages.stage2.corruption.probability=1.0"]))
    assert len(calls) == 1 * 4


def test_a_checkpoint_older_than_a_schema_key_is_reused_when_the_key_is_at_its_default(tmp_path, trees):  # noqa: F811
    """A run written before ``stages.NAME.corruption`` existed: its config lacks the key, which
    reads as the default (off); a stage 1 that corrupts is refused against it."""
    from selseg.training.runner import train

    first = train(tiny_cfg(tmp_path / "a", trees, steps=(2, 1)))
    checkpoint = torch.load(first.run.stage_checkpoint("stage1"), map_location="cpu", weights_only=True)
    for stage in checkpoint["selseg"]["config"]["stages"].values():
        del stage["corruption"]
    old = tmp_path / "old.ckpt"
    torch.save(checkpoint, old)
    train(tiny_cfg(tmp_path / "b", trees, steps=(2, 1), extra=[f"stages.stage1.weights_from={old}"]))
    with pytest.raises(ConfigError, match="stages.stage1.corruption.probability: 0.0 there, 0.5 here"):
        train(tiny_cfg(tmp_path / "c", trees, steps=(2, 1), extra=[f"stages.stage1.weights_from={old}",
                                                                     "stages.stage1.corruption.probability=0.5"]))
