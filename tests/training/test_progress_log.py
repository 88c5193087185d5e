"""Where a run is, when nobody watches it: progress lines on a stderr that is not a terminal,
and the step and ETA in status.json."""

import io
import json
import logging
import re

import pytest

from selseg.api.training import train
from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree


def test_a_run_without_a_terminal_logs_its_progress_and_status(tmp_path, capsys):
    id_root, ood_root = write_segnet_tree(tmp_path / "id"), write_ood_folder(tmp_path / "ood")
    overrides = [o for o in tiny_overrides(tmp_path, id_root, ood_root, (4, 2)) if "enable_progress_bar" not in o] + [
        "trainer.progress_every_n_steps=2"]  # the bar left on, as a user's run has it
    from importlib import resources

    run = train(str(resources.files("selseg") / "configs" / "demo.yaml"), overrides=overrides, run_dir=tmp_path / "run",
                evaluate=False)
    captured = capsys.readouterr()  # pytest's capture is not a terminal
    err = captured.err
    # Lightning's bar stays off without a terminal (its redraws would fill the log)
    assert "Epoch" not in err + captured.out and "Validation" not in err + captured.out
    lines = [x for x in err.splitlines() if x.startswith("selseg train:")]
    assert any(re.fullmatch(r"selseg train: stage1 starts at step 0 of 4 \(.*\)", x) for x in lines)
    steps = [x for x in lines if " step " in x and "starts" not in x]
    assert [re.search(r"step (\d+)/(\d+)", x).groups() for x in steps if x.startswith("selseg train: stage1")] == [
        ("2", "4"), ("4", "4")]
    assert all(re.search(r"s/step, ETA [\d.]+ min, peak memory [\d.]+ GiB$", x) for x in steps)
    assert any(" stage2 step 2/2 " in x for x in lines)
    assert "Total FLOPs" not in err and "LeafSpec" not in err  # the model table and dependency notes are off
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    assert status["state"] == "finished" and status["steps"] == 2 and status["eta_s"] == 0.0
    assert status["seconds_per_step"] > 0
    assert run.run_dir == tmp_path / "run"


class _Records(logging.Handler):
    def __init__(self):
        super().__init__(logging.DEBUG)
        self.messages = []

    def emit(self, record):
        self.messages.append(record.getMessage())


@pytest.mark.parametrize("verbose", [False, True])
def test_lightnings_info_lines_only_when_asked_for(tmp_path, verbose):
    id_root, ood_root = write_segnet_tree(tmp_path / "id"), write_ood_folder(tmp_path / "ood")
    overrides = tiny_overrides(tmp_path, id_root, ood_root, (2, 1)) + [f"trainer.verbose={str(verbose).lower()}"]
    from importlib import resources

    records, logger = _Records(), logging.getLogger("lightning.pytorch")
    level = logger.level
    logger.addHandler(records)
    try:
        train(str(resources.files("selseg") / "configs" / "demo.yaml"), overrides=overrides, run_dir=tmp_path / "run",
              evaluate=False)
    finally:
        logger.removeHandler(records)
    said = "\n".join(records.messages)
    assert ("GPU available" in said) is verbose  # Trainer's INFO line, emitted while it is built
    assert logger.level == level  # the level is put back for whatever runs next


def test_lines_only_where_no_progress_bar_shows(tmp_path):
    from selseg.training.progress_log import ProgressLog

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    assert ProgressLog(None, "stage1", 10, stream=Terminal()).lines is False
    assert ProgressLog(None, "stage1", 10, stream=io.StringIO()).lines is True
