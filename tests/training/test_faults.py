"""Fault injection on real training processes (tests/training/fault_driver.py): SIGKILL at
chosen steps and in the middle of a checkpoint write, SIGTERM, a second process in the same
folder. Tiny generated data, two stages of 6 + 2 steps, checkpoints every 2 steps."""

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from tests.fakedata import write_ood_folder, write_segnet_tree

ROOT = Path(__file__).parents[2]


@pytest.fixture(scope="module")
def trees(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fault-data")
    return write_segnet_tree(tmp / "id"), write_ood_folder(tmp / "ood")


def drive(run: Path, trees, *flags, wait: bool = True):
    cmd = [sys.executable, "-m", "tests.training.fault_driver", str(run), str(trees[0]), str(trees[1]), *flags]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT / "src") + os.pathsep + str(ROOT)})
    if not wait:
        return proc
    out, err = proc.communicate(timeout=300)
    return proc.returncode, err


def weights(path: Path) -> dict:
    return {k: v for k, v in torch.load(path, map_location="cpu", weights_only=True)["state_dict"].items()
            if k.startswith("model.")}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory, trees):
    run = tmp_path_factory.mktemp("fault-ref") / "run"
    code, err = drive(run, trees)
    assert code == 0, err[-2000:]
    return run


def assert_same_weights(a: Path, b: Path) -> None:
    wa, wb = weights(a), weights(b)
    assert wa.keys() == wb.keys()
    different = [k for k in wa if not torch.equal(wa[k], wb[k])]
    assert different == [], f"{len(different)} tensors differ, e.g. {different[:3]}"


# a kill at any step resumes from the checkpoint before it (every 2 steps; 2 steps make an epoch
# of the 8 frames) and repeats the steps after it: the same data order and augmentation draws,
# since the checkpoint stores the random streams, so the same weights bit for bit on the CPU
@pytest.mark.slow
@pytest.mark.parametrize("kill_at", sorted(random.Random(17).sample(range(1, 6), 2)))
def test_a_killed_run_resumes_to_the_weights_of_an_uninterrupted_one(tmp_path, trees, uninterrupted, kill_at):
    run = tmp_path / "run"
    code, _ = drive(run, trees, "--kill-at-step", str(kill_at))
    assert code == -signal.SIGKILL
    status = json.loads((run / "status.json").read_text())
    assert status["state"] == "running"  # the process had no chance to say otherwise
    from selseg.training.run_folder import RunFolder

    assert RunFolder(run).status()["state"] == "interrupted"  # ... but its pid is gone
    code, err = drive(run, trees)  # a fresh start into the folder is refused, naming the state
    assert code == 2 or "already holds a run (state: interrupted)" in err
    code, err = drive(run, trees, "--resume")
    assert code == 0, err[-2000:]
    assert json.loads((run / "status.json").read_text())["state"] == "finished"
    for stage in ("stage1", "stage2"):
        assert_same_weights(run / "checkpoints" / f"{stage}.ckpt", uninterrupted / "checkpoints" / f"{stage}.ckpt")


@pytest.fixture(scope="module")
def trees_of_3_step_epochs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fault-data-12")
    return write_segnet_tree(tmp / "id", {"train": 12, "val": 3, "test": 3}), write_ood_folder(tmp / "ood")


@pytest.fixture(scope="module")
def uninterrupted_3_step_epochs(tmp_path_factory, trees_of_3_step_epochs):
    run = tmp_path_factory.mktemp("fault-ref-12") / "run"
    code, err = drive(run, trees_of_3_step_epochs)
    assert code == 0, err[-2000:]
    return run


# 12 frames in batches of 4 make epochs of 3 steps: the step-4 checkpoint falls inside the second
# epoch, where a loader without a state would start the epoch again with a new shuffle (every
# CamVid checkpoint is of this kind: 45 steps an epoch, a checkpoint every 100)
@pytest.mark.slow
def test_a_run_killed_after_a_checkpoint_inside_an_epoch_resumes_to_the_uninterrupted_weights(
        tmp_path, trees_of_3_step_epochs, uninterrupted_3_step_epochs):
    run = tmp_path / "run"
    code, _ = drive(run, trees_of_3_step_epochs, "--kill-at-step", "5")
    assert code == -signal.SIGKILL
    code, err = drive(run, trees_of_3_step_epochs, "--resume")
    assert code == 0, err[-2000:]
    assert "dataloader is not resumable" not in err
    for stage in ("stage1", "stage2"):
        assert_same_weights(run / "checkpoints" / f"{stage}.ckpt",
                            uninterrupted_3_step_epochs / "checkpoints" / f"{stage}.ckpt")


@pytest.mark.slow
def test_a_kill_inside_a_checkpoint_write_leaves_the_previous_checkpoint(tmp_path, trees, uninterrupted):
    run = tmp_path / "run"
    code, _ = drive(run, trees, "--kill-in-save", "2")  # the step-4 rolling checkpoint
    assert code == -signal.SIGKILL
    stage_dir = run / "checkpoints" / "stage1"
    assert (stage_dir / "step2.ckpt").is_file() and not (stage_dir / "step4.ckpt").exists()
    assert list(stage_dir.glob(".step4.ckpt.tmp-*"))  # the half-written file never took a real name
    code, err = drive(run, trees, "--resume")
    assert code == 0, err[-2000:]
    assert not list(stage_dir.parent.rglob("*.tmp-*"))
    assert_same_weights(run / "checkpoints" / "stage2.ckpt", uninterrupted / "checkpoints" / "stage2.ckpt")


@pytest.mark.slow
def test_last_pointing_at_a_deleted_checkpoint_resumes_from_the_newest_valid_one(tmp_path, trees, uninterrupted):
    run = tmp_path / "run"
    code, _ = drive(run, trees, "--kill-at-step", "5")
    assert code == -signal.SIGKILL
    stage_dir = run / "checkpoints" / "stage1"
    # as after a kill between writing step4.ckpt and moving last.ckpt: last points at a deleted file
    (stage_dir / "last.ckpt").unlink()
    (stage_dir / "last.ckpt").symlink_to("step2.ckpt")
    code, err = drive(run, trees, "--resume")
    assert code == 0, err[-2000:]
    assert "resuming from the newest checkpoint that loads, step4.ckpt" in err
    assert_same_weights(run / "checkpoints" / "stage2.ckpt", uninterrupted / "checkpoints" / "stage2.ckpt")


@pytest.mark.slow
def test_sigterm_saves_the_step_and_marks_the_run_interrupted(tmp_path, trees):
    run = tmp_path / "run"
    code, err = drive(run, trees, "--sigterm-at-step", "3")
    assert code == 128 + signal.SIGTERM, err[-2000:]
    status = json.loads((run / "status.json").read_text())
    assert status["state"] == "interrupted" and status["stage"] == "stage1" and status["step"] == 4
    saved = run / "checkpoints" / "stage1" / "interrupted-step4.ckpt"
    assert torch.load(saved, map_location="cpu", weights_only=True)["global_step"] == 4
    assert "stopped at step 4 of 6 by signal 15" in err
    code, err = drive(run, trees, "--resume")
    assert code == 0, err[-2000:]
    assert not saved.exists()  # selseg's own interrupt checkpoint is gone once the stage ends


@pytest.mark.slow
def test_a_second_process_cannot_train_into_a_running_folder(tmp_path, trees):
    run = tmp_path / "run"
    go = tmp_path / "go"
    # the first process holds its training at step 2 until the second has tried (on a loaded
    # machine it could otherwise finish first)
    first = drive(run, trees, "--wait-at-step", "2", "--go", str(go), wait=False)
    deadline = time.time() + 300
    while not (run / ".lock").exists() and time.time() < deadline:
        time.sleep(0.2)
    try:
        code, err = drive(run, trees, "--resume")
        assert code != 0 and "another selseg process" in err and f"pid {first.pid}" in err
    finally:
        go.touch()
        first.communicate(timeout=300)
    assert first.returncode == 0 and not (run / ".lock").exists()
