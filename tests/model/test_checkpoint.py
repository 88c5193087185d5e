"""The one checkpoint loader: today's checkpoints, those of selseg's first format, and files
that are not checkpoints at all."""

from pathlib import Path

import pytest
import torch

from selseg.evaluation.scores import SCORERS
from selseg.model.checkpoint import CheckpointError, load_checkpoint, migrate_state_dict, read_checkpoint
from selseg.model.preprocessing import IMAGENET_MEAN, IMAGENET_STD

LEGACY = Path(__file__).parents[1] / "fixtures" / "legacy_v1"


def test_a_format_1_checkpoint_loads_and_predicts_what_it_predicted():
    """Written by commit 4fe00ff (tests/fixtures/make_legacy_checkpoint.py): its network took
    ImageNet-normalised input, although its test_resnet backbone's own config says 0.5 / 0.5."""
    model, meta = load_checkpoint(LEGACY / "stage2.ckpt")
    expected = torch.load(LEGACY / "expected_outputs.pt", weights_only=True)
    assert meta.version == 1 and meta.class_table.name == "synthetic_streets" and meta.stage == "stage2"
    assert meta.config["model"]["backbone"] == "test_resnet"
    assert torch.allclose(model.normalize.mean.flatten(), torch.tensor(IMAGENET_MEAN))
    assert torch.allclose(model.normalize.std.flatten(), torch.tensor(IMAGENET_STD))
    with torch.no_grad():
        out = model(expected["input"])
        out_uint8 = model((expected["input"] * 255).round().to(torch.uint8))
    torch.testing.assert_close(out["seg_logits"], expected["seg_logits"], rtol=0, atol=1e-6)
    torch.testing.assert_close(out["ood_logits"], expected["ood_logits"], rtol=0, atol=1e-6)
    assert set(expected["scores"]) <= set(SCORERS)  # scorers added after the fixture have no record
    for name, want in expected["scores"].items():
        torch.testing.assert_close(SCORERS[name](out), want, rtol=0, atol=1e-6)
    # uint8 input is the same image to within its quantisation
    assert (out_uint8["seg_logits"].argmax(1) == out["seg_logits"].argmax(1)).float().mean() > 0.95


def test_resuming_a_format_1_checkpoint_migrates_its_state_dict():
    """Lightning's resume path goes through SelSegModule.on_load_checkpoint."""
    from selseg.training.module import SelSegModule

    checkpoint = read_checkpoint(LEGACY / "stage2.ckpt")
    assert not any(k.startswith("model.normalize.") for k in checkpoint["state_dict"])
    model, meta = load_checkpoint(LEGACY / "stage2.ckpt")
    module = SelSegModule.__new__(SelSegModule)  # the hook needs no state
    SelSegModule.on_load_checkpoint(module, checkpoint)
    fresh = type(model)(model.encoder, model.seg_decoder, model.ood_decoder, model.projection_head)
    torch.nn.init.constant_(fresh.normalize.mean, 0.0)
    fresh.load_state_dict({k[len("model."):]: v for k, v in checkpoint["state_dict"].items()
                           if k.startswith("model.")})  # strict: every key of today's network is there
    assert torch.equal(fresh.normalize.mean, model.normalize.mean)


def test_migration_keeps_what_a_newer_checkpoint_holds():
    state = {"model.normalize.mean": torch.full((1, 3, 1, 1), 0.5)}
    assert torch.equal(migrate_state_dict(state, 1)["model.normalize.mean"], state["model.normalize.mean"])
    assert "model.normalize.std" not in migrate_state_dict({}, 2)


@pytest.mark.parametrize("content, reason", [
    (b"", "not a readable checkpoint (the file is empty)"),
    (b"not a zip, not a pickle", "neither a zip archive nor a pickle: not a PyTorch checkpoint file"),
    ("truncated", "not a readable checkpoint"),
    ({"state_dict": {}}, "not a selseg checkpoint (no 'selseg' metadata)"),
    ([1, 2, 3], "not a selseg checkpoint (holds a list"),
    ({"selseg": {"class_table": {}}, "state_dict": {}}, "incomplete selseg checkpoint"),
])
def test_what_is_not_a_checkpoint_is_named_in_one_line(tmp_path, content, reason):
    path = tmp_path / "bad.ckpt"
    if content == "truncated":
        path.write_bytes((LEGACY / "stage2.ckpt").read_bytes()[:100_000])
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        torch.save(content, path)
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(path)
    message = str(err.value)
    assert message.startswith(f"{path}: ") and reason in message and "\n" not in message
    assert "weights_only=False" not in message  # torch's advice would run the file's code


def test_a_folder_given_as_a_checkpoint_is_called_a_folder(tmp_path):
    with pytest.raises(CheckpointError, match="a folder, not a checkpoint file"):
        load_checkpoint(tmp_path)


def test_weights_that_do_not_fit_their_config_are_named(tmp_path):
    checkpoint = read_checkpoint(LEGACY / "stage2.ckpt")
    checkpoint["selseg"]["config"]["model"]["ood_hidden"] = [16, 16, 16]
    torch.save(checkpoint, tmp_path / "other.ckpt")
    with pytest.raises(CheckpointError, match="do not fit the network its config describes"):
        load_checkpoint(tmp_path / "other.ckpt")
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        load_checkpoint(tmp_path / "missing.ckpt")
