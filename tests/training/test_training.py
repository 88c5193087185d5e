import json
from importlib import resources

import lightning as L
import pytest
import torch

from selseg import build_model
from selseg.augmentation import CutMix
from selseg.config import load_config
from selseg.data.datamodule import SelSegDataModule
from selseg.losses import Criterion
from selseg.training.module import initial_ood_target
from selseg.training.runner import train
from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree

DEMO = resources.files("selseg") / "configs" / "demo.yaml"


@pytest.fixture
def trees(tmp_path):
    return write_segnet_tree(tmp_path / "id"), write_ood_folder(tmp_path / "ood")


def tiny_cfg(tmp_path, trees, steps=(3, 3), extra=()):
    return load_config(DEMO, tiny_overrides(tmp_path, *trees, steps) + list(extra))


def load_state(path):
    return torch.load(path, map_location="cpu", weights_only=True)["state_dict"]


def test_stage2_changes_only_the_ood_decoder(tmp_path, trees):
    result = train(tiny_cfg(tmp_path, trees))
    s1 = load_state(result.run.stage_checkpoint("stage1"))
    s2 = load_state(result.run.stage_checkpoint("stage2"))
    assert s1.keys() == s2.keys()
    changed = {k for k in s1 if not torch.equal(s1[k], s2[k])}
    ood_keys = {k for k in s1 if k.startswith("model.ood_decoder.")}
    # BatchNorm running statistics of the frozen parts are unchanged too (eval mode)
    assert changed and changed <= ood_keys
    assert any("running_mean" in k for k in changed)  # the OoD decoder's own BN does train
    status = json.loads(result.run.status_path.read_text())
    assert status["state"] == "finished" and status["stages_done"] == ["stage1", "stage2"]


def test_a_few_steps_lower_the_loss(trees):
    torch.manual_seed(0)
    from selseg.data.segnet_layout import SegNetLayoutDataset
    from selseg.data.class_table import SYNTHETIC_STREETS
    from selseg.data.image_folder import UnlabelledImageFolder
    from selseg.data.transforms import OoDImageTransform, PairedTransform

    ds = SegNetLayoutDataset(trees[0], "train", SYNTHETIC_STREETS, PairedTransform(crop=(32, 32)))
    ood = UnlabelledImageFolder(trees[1], transform=OoDImageTransform((32, 32)))
    items = [ds[i] for i in range(4)]
    batch = {"image": torch.stack([i["image"] for i in items]), "seg": torch.stack([i["seg"] for i in items]),
             "ood_image": torch.stack([ood[i] for i in range(4)])}
    batch["ood_target"] = initial_ood_target(batch["seg"], True)
    batch = CutMix(probability=1.0)(batch, torch.Generator().manual_seed(0))
    model = build_model(5).train()
    criterion = Criterion({"ce": 1.0, "oodcon": 1.0}, max_vectors=None)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    x = batch["image"]  # uint8 RGB: the network normalises its input
    losses = []
    for _ in range(12):
        terms = criterion(model(x), batch["seg"], batch["ood_target"])
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
        losses.append({k: v.item() for k, v in terms.items()})
    assert losses[-1]["loss"] < 0.7 * losses[0]["loss"]
    assert losses[-1]["ce"] < losses[0]["ce"] and losses[-1]["oodcon"] < losses[0]["oodcon"]


class StopAt(L.Callback):
    def __init__(self, step):
        self.step = step

    def on_train_batch_end(self, trainer, *args):
        if trainer.global_step >= self.step:
            trainer.should_stop = True


def test_resume_continues_an_interrupted_stage(tmp_path, trees):
    cfg = tiny_cfg(tmp_path, trees, steps=(6, 2))
    with pytest.raises(KeyboardInterrupt, match="stopped at step 3 of 6"):
        train(cfg, callbacks=[StopAt(3)])
    run = tmp_path / "run"
    assert json.loads((run / "status.json").read_text())["state"] == "interrupted"
    assert (run / "checkpoints" / "stage1" / "last.ckpt").is_file()
    assert not (run / "checkpoints" / "stage1.ckpt").exists()
    with pytest.raises(Exception, match="already holds a run"):
        train(cfg)
    result = train(cfg, resume=True)
    final = torch.load(result.run.stage_checkpoint("stage1"), map_location="cpu", weights_only=True)
    assert final["global_step"] == 6
    # the resumed stage started from the step-2 checkpoint, not from scratch
    from selseg.evaluation.plots import read_metrics_csvs

    csvs = result.run.metrics_csvs("stage1")
    assert [p.parent.name for p in csvs] == ["attempt0", "attempt1"]
    steps = [step for step, _ in read_metrics_csvs(csvs)["train/loss"]]
    assert steps[0] == 0 and steps[-1] >= 5 and steps == sorted(set(steps))
    assert min(step for step, _ in read_metrics_csvs(csvs[1:])["train/loss"]) >= 2
    assert json.loads((run / "status.json").read_text())["state"] == "finished"


class CrashAt(L.Callback):
    """An error inside training (not a kill: tests/training/test_faults.py kills real processes)."""

    def __init__(self, step):
        self.step = step

    def on_train_batch_end(self, trainer, *args):
        if trainer.global_step >= self.step:
            raise RuntimeError("crashed")


def test_a_crashed_run_is_marked_failed_with_its_error_and_resumes(tmp_path, trees):
    cfg = tiny_cfg(tmp_path, trees, steps=(6, 2))
    with pytest.raises(RuntimeError, match="crashed"):
        train(cfg, callbacks=[CrashAt(3)])
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    assert status["state"] == "failed" and status["error"] == "RuntimeError: crashed"
    assert status["step"] == 3 and status["wall_time_s"] > 0
    assert not (tmp_path / "run" / ".lock").exists()  # released: the next command may train here
    result = train(cfg, resume=True)
    final = json.loads(result.run.status_path.read_text())
    assert final["state"] == "finished" and final["wall_time_s"] > status["wall_time_s"]
    assert result.wall_time_s == final["wall_time_s"]


def test_the_result_reports_the_wall_time_written_in_the_status(tmp_path, trees, monkeypatch):
    """A clock that moves 0.5 s per reading: a second reading after the status write would differ."""
    import itertools
    import types

    from selseg.training import runner

    ticks = itertools.count()
    monkeypatch.setattr(runner, "time", types.SimpleNamespace(time=lambda: 0.5 * next(ticks)))
    result = train(tiny_cfg(tmp_path, trees, steps=(2, 1)))
    assert result.wall_time_s == json.loads(result.run.status_path.read_text())["wall_time_s"]


def test_resume_refuses_a_different_config(tmp_path, trees):
    train(tiny_cfg(tmp_path, trees, steps=(2, 2)))
    with pytest.raises(Exception, match=r"differs .* at \['seed'\]"):
        train(tiny_cfg(tmp_path, trees, steps=(2, 2), extra=["seed=5"]), resume=True)


def test_resume_takes_other_loader_workers_and_frame_caching(tmp_path, trees):
    from selseg.training.run_folder import RunFolder

    cfg = tiny_cfg(tmp_path, trees, steps=(2, 2))
    train(cfg)
    # how frames are read is not what the run computes: a run folder of an earlier version
    # (2 workers, no cache) resumes under today's configs
    RunFolder(cfg.run_dir).check_config(tiny_cfg(tmp_path, trees, steps=(2, 2),
                                                 extra=["data.num_workers=2", "data.cache_frames=false"]))
    with pytest.raises(Exception, match=r"at \['data.batch_size'\]"):
        RunFolder(cfg.run_dir).check_config(tiny_cfg(tmp_path, trees, steps=(2, 2), extra=["data.batch_size=3"]))


def test_dataset_errors_come_before_the_run_folder(tmp_path, trees):
    (trees[0] / "trainannot" / "f0000.png").unlink()
    with pytest.raises(Exception, match="images without labels"):
        train(tiny_cfg(tmp_path, trees))
    assert not (tmp_path / "run").exists()


def test_class_weights_come_from_training_labels(trees, tmp_path):
    dm = SelSegDataModule(tiny_cfg(tmp_path, trees).data)
    assert dm.class_pixel_counts.sum() > 0 and dm.class_pixel_counts.shape == (5,)


def test_the_initial_weights_follow_the_seed(tmp_path, trees):
    class FirstWeights(L.Callback):
        def __init__(self):
            self.weights = None

        def on_fit_start(self, trainer, pl_module):
            if self.weights is None:
                self.weights = torch.cat([p.detach().flatten().clone() for p in pl_module.parameters()])

    def initial(seed, name):
        grab = FirstWeights()
        train(tiny_cfg(tmp_path / name, trees, (1, 1), [f"seed={seed}"]), callbacks=[grab])
        return grab.weights

    a, b, c = initial(0, "a"), initial(0, "b"), initial(1, "c")
    assert torch.equal(a, b) and not torch.equal(a, c)
