"""experiments/validation_choice.py: the score picked on validation, shown on test."""

import json
from pathlib import Path

import pytest

from tests.experiment.scripts import load_script

ROOT = Path(__file__).parents[2]
PUBLISHED = ROOT / "docs" / "results-imagenet" / "baseline" / "seed0" / "coverage-shifted.json"


def coverage_block(data, scorer):
    return data["scorers"][scorer]["coverage"]  # (the headline's top-level "coverage" is a copy)


def folders(tmp_path, validation_values: dict, rows=("baseline", "other"), seeds=(0,)):
    """A published test folder (the real baseline evaluation, its numbers shifted per row) and
    a validation folder whose mIoU@60% per (row, scorer) are ``validation_values``."""
    data = json.loads(PUBLISHED.read_text())
    for i, row in enumerate(rows):
        for seed in seeds:
            test = json.loads(json.dumps(data))
            for scorer in test["scorers"]:
                coverage_block(test, scorer)["miou_at"]["0.6"] += 0.01 * i + 0.001 * seed
            path = tmp_path / "test" / row / f"seed{seed}" / "coverage-shifted.json"
            path.parent.mkdir(parents=True)
            path.write_text(json.dumps(test))
            val = json.loads(json.dumps(data))
            for scorer in val["scorers"]:
                coverage_block(val, scorer)["miou_at"]["0.6"] = validation_values.get((row, scorer), 0.1)
            path = tmp_path / "val" / row / f"seed{seed}" / "metrics.json"
            path.parent.mkdir(parents=True)
            path.write_text(json.dumps(val))
    return tmp_path / "val", tmp_path / "test", data


def test_the_score_best_on_validation_is_chosen_and_shown_on_test_against_the_reference(tmp_path):
    val, test, data = folders(tmp_path, {("other", "energy"): 0.5, ("baseline", "max_logit"): 0.4,
                                         ("baseline", "max_softmax"): 0.3}, seeds=(0, 1))
    lines = load_script("validation_choice").report(val, test, "coverage-shifted")
    split = next(i for i, line in enumerate(lines) if line.startswith("Chosen"))
    ranked = [line.split(" | ") for line in lines[2:split] if line.startswith("| ")][:3]
    assert [(r[1], r[2]) for r in ranked] == [("other", "energy"), ("baseline", "max_logit"),
                                              ("baseline", "max_softmax")]
    energy = coverage_block(data, "energy")["miou_at"]["0.6"] + 0.01  # row "other" is shifted by 0.01
    low, high = data["bootstrap"]["coverage"]["energy"]["miou@0.6"]
    assert ranked[0][3] == "0.500" and ranked[0][4] == f"{energy:.3f} [{low:.3f}, {high:.3f}] |"
    assert "Chosen on validation (seed 0): other energy; on test, against baseline max_softmax:" in lines
    reference = coverage_block(data, "max_softmax")["miou_at"]["0.6"]
    per_seed = [line.split(" | ") for line in lines[split + 4:]]
    assert [cells[0] for cells in per_seed] == ["| 0", "| 1"]
    for seed, cells in enumerate(per_seed):
        assert float(cells[3]) == pytest.approx(energy - reference, abs=6e-4)  # printed to 3 decimals
    ref_low, ref_high = data["bootstrap"]["coverage"]["max_softmax"]["miou@0.6"]
    expected = "yes" if low > ref_high or high < ref_low else "no"  # (the intervals are not shifted)
    assert per_seed[0][4] == f"{expected} |"


def test_a_run_missing_from_the_test_folder_is_not_a_candidate(tmp_path):
    val, test, _ = folders(tmp_path, {("other", "energy"): 0.9, ("baseline", "energy"): 0.5})
    (test / "other" / "seed0" / "coverage-shifted.json").unlink()
    lines = load_script("validation_choice").report(val, test, "coverage-shifted")
    assert "Chosen on validation (seed 0): baseline energy; on test, against baseline max_softmax:" in lines
    assert not any("| other |" in line for line in lines)


@pytest.mark.parametrize("argv, message", [
    (["VAL", "TEST"], "no run of seed 0 is in both"),
    (["VAL", "TEST", "--coverage", "0.5"], "no mIoU at coverage 0.5"),
    (["VAL", "TEST", "--reference", "baseline"], "ROW:SCORER"),
    (["VAL", "TEST", "--reference", "baseline:nope"], "no scorer 'nope'"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys, argv, message):
    val, test, _ = folders(tmp_path, {})
    if argv[:2] == ["VAL", "TEST"] and message.startswith("no run"):
        val = tmp_path / "empty"
        val.mkdir()
    args = [str(val), str(test), *argv[2:]]
    monkeypatch.setattr("sys.argv", ["validation_choice.py", *args])
    with pytest.raises(SystemExit) as stop:
        load_script("validation_choice").main()
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("validation_choice: ") and message in err and "\n" not in err


def test_intervals_are_disjoint_only_when_they_do_not_meet():
    disjoint = load_script("validation_choice")._disjoint
    assert disjoint([0.50, 0.60], [0.30, 0.49]) == "yes" and disjoint([0.30, 0.49], [0.50, 0.60]) == "yes"
    assert disjoint([0.49, 0.60], [0.30, 0.49]) == "no"  # touching
    assert disjoint(None, [0.3, 0.4]) == "n/a"
