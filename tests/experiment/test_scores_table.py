"""experiments/scores_table.py: every scorer of a published evaluation, against max-softmax."""

import json
from pathlib import Path

import pytest

from tests.experiment.scripts import load_script

ROOT = Path(__file__).parents[2]
PUBLISHED = ROOT / "docs" / "results-imagenet" / "baseline" / "seed0" / "coverage-shifted.json"


def load():
    return load_script("scores_table")


def published(tmp_path, edit=None):
    data = json.loads(PUBLISHED.read_text())
    if edit:
        edit(data)
    folder = tmp_path / "pub"
    (folder / "baseline" / "seed0").mkdir(parents=True)
    (folder / "baseline" / "seed0" / "coverage-shifted.json").write_text(json.dumps(data))
    return folder, data


def line(lines, score):
    return next(l for l in lines if f"| {score} |" in l).split(" | ")


def test_each_scorer_shows_its_published_numbers_and_its_gain_over_max_softmax(tmp_path):
    folder, data = published(tmp_path)
    lines = load().rows(folder, "baseline", ["coverage-shifted", "coverage"])  # no coverage.json: no lines
    assert len(lines) == 2 + 7  # the 7 of the script's scorers this evaluation has (no native or ensemble ones)
    for score in ["max_softmax", "energy"]:
        block = data["scorers"][score]["coverage"] if score != data["score"] else data["coverage"]
        low, high = data["bootstrap"]["coverage"][score]["miou@0.6"]
        cells = line(lines, score)
        assert cells[3] == f"{block['miou_at']['0.6']:.3f} [{low:.3f}, {high:.3f}]"
        assert cells[4] == f"{block['aurc']:.3f}"
    ref = data["coverage"]["miou_at"]["0.6"]
    gain = data["scorers"]["energy"]["coverage"]["miou_at"]["0.6"] - ref
    assert line(lines, "energy")[5] == f"{gain:+.3f}"
    assert line(lines, "energy")[6] == "no |"  # published: [0.409, 0.452] against [0.381, 0.413]


def test_intervals_are_called_disjoint_only_when_they_do_not_meet(tmp_path):
    def apart(data):
        data["bootstrap"]["coverage"]["energy"]["miou@0.6"] = [0.414, 0.45]  # above max-softmax's 0.413

    folder, _ = published(tmp_path, apart)
    assert line(load().rows(folder, "baseline", ["coverage-shifted"]), "energy")[6] == "yes |"


def test_a_folder_without_the_rows_evaluations_exits_2_with_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("sys.argv", ["scores_table.py", str(tmp_path), "--row", "baseline"])
    with pytest.raises(SystemExit) as stop:
        load().main()
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(tmp_path / "baseline") in err
