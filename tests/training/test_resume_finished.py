"""``train --resume`` on a finished run says so and changes nothing."""

from importlib import resources

from selseg.cli.main import main
from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree

DEMO = str(resources.files("selseg") / "configs" / "demo.yaml")


def test_resuming_a_finished_run_changes_nothing(tmp_path, capsys):
    seg, ood = write_segnet_tree(tmp_path / "id"), write_ood_folder(tmp_path / "ood")
    argv = ["train", "--config", DEMO, *sum((["--set", o] for o in tiny_overrides(tmp_path, seg, ood, (1, 1))), []),
            "--run-dir", str(tmp_path / "run"), "--no-eval"]
    assert main(argv) == 0
    run = tmp_path / "run"
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    capsys.readouterr()
    assert main([*argv, "--resume"]) == 0
    assert "is finished (every stage done): nothing to resume, nothing changed" in capsys.readouterr().out
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before
