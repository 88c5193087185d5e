"""The Python API on a small real checkpoint (tests/fixtures/legacy_v1): progress reports,
errors that name the argument, and the one metrics layout read back by compare."""

import io
import json
from pathlib import Path

import pytest

import selseg
from selseg.api import ArgumentError
from selseg.cli.progress import ProgressBar, progress_bar
from selseg.data.object_sources import ShapeSource
from selseg.evaluation.result import EvaluationResult
from tests.fakedata import write_ood_folder, write_segnet_tree

CHECKPOINT = Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt"


@pytest.fixture(scope="module")
def test_set(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("api")
    frames, photos = write_segnet_tree(tmp / "id", {"train": 2, "val": 2, "test": 5}), write_ood_folder(tmp / "ood")
    calls = []
    out = selseg.make_ood_testset(frames, out=tmp / "ood-test", class_table="synthetic_streets",
                                  shapes=ShapeSource(str(photos), part="all"),
                                  progress=lambda *call: calls.append(call))
    assert calls[0] == ("pasting objects", 0, 5) and calls[-1] == ("pasting objects", 5, 5) and len(calls) == 6
    return out


def test_evaluate_reports_progress_and_writes_the_one_layout(test_set, tmp_path):
    calls = []
    result = selseg.evaluate_checkpoint(CHECKPOINT, images=test_set / "images", labels=test_set / "labels",
                                        out=tmp_path / "eval", batch_size=2, progress=lambda *c: calls.append(c))
    passes = [c for c in calls if c[0] == "evaluating"]
    assert [c[1] for c in passes] == [0, 2, 4, 5] and {c[2] for c in passes} == {5}
    read = EvaluationResult.read(tmp_path / "eval")
    assert read.to_dict() == result.to_dict() and read.score == "ood_decoder" and read.ood == result.block()["ood"]
    on_disk = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert on_disk["layout"] == 2 and on_disk["ood"] == on_disk["scorers"]["ood_decoder"]["ood"]


def test_compare_reads_the_new_layout_beside_the_old_ones(test_set, tmp_path):
    selseg.evaluate_checkpoint(CHECKPOINT, images=test_set / "images", labels=test_set / "labels",
                               out=tmp_path / "new", score="max_softmax")
    old = {"ood": {"ood_decoder": {"best_iou": 0.4, "auroc": 0.9, "ap": 0.6, "fpr95": 0.3}},
           "coverage": {"ood_decoder": {"curve": [{"coverage": 1.0, "miou": 0.5}], "miou_at": {"0.6": 0.6}, "aurc": 0.1}}}
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "metrics.json").write_text(json.dumps(old))
    selseg.compare([tmp_path / "new", tmp_path / "old"], out=tmp_path / "cmp")
    table = (tmp_path / "cmp" / "table.md").read_text()
    new = EvaluationResult.read(tmp_path / "new")
    assert new.score == "max_softmax" and EvaluationResult.read(tmp_path / "old").score == "ood_decoder"
    assert f"| new | max_softmax | {new.block('max_softmax')['ood']['best_iou']:.3f} |" in table
    assert "| old | ood_decoder | 0.400 | 0.900 | 0.600 | 0.300 | 0.500 | 0.600 | 0.100 |" in table


@pytest.mark.parametrize("kwargs, message", [
    ({"score": "nope"}, "score='nope' is not a scorer"),
    ({"resize": (0, 10)}, "resize=[0, 10] must be two positive sizes"),
    ({"batch_size": 0}, "batch_size=0 must be >= 1"),
    ({"examples": 2}, "examples > 0 needs out"),
])
def test_api_errors_name_the_argument_not_a_flag(test_set, kwargs, message):
    with pytest.raises(ArgumentError, match=message.replace("[", r"\[").replace("]", r"\]")) as err:
        selseg.evaluate_checkpoint(CHECKPOINT, images=test_set / "images", labels=test_set / "labels", **kwargs)
    assert "--" not in str(err.value)


def test_predict_and_calibrate_through_the_api(test_set, tmp_path):
    import shutil

    ckpt = tmp_path / "model.ckpt"
    shutil.copy2(CHECKPOINT, ckpt)
    with pytest.raises(ArgumentError, match="run selseg calibrate"):
        selseg.predict(ckpt, [test_set / "images"], out=tmp_path / "p", coverage=0.8)
    cal = selseg.calibrate(ckpt, images=test_set / "images", labels=test_set / "labels")
    assert cal.path == Path(f"{ckpt}.calibration.json") and cal.path.is_file()
    run = selseg.predict(ckpt, [test_set / "images"], out=tmp_path / "p", coverage=0.8)
    assert run.threshold == cal.coverage_threshold("ood_decoder", 0.8) and len(run.images) == 5
    assert len(list((tmp_path / "p").glob("*_rejected.png"))) == 5
    # the calibration holds for its own resolution and class table only
    with pytest.raises(ArgumentError, match=r"calibrated at resize None, predicting at \[32, 32\]"):
        selseg.predict(ckpt, [test_set / "images"], out=tmp_path / "p2", coverage=0.8, resize=(32, 32))
    data = json.loads(cal.path.read_text())
    cal.path.write_text(json.dumps({**data, "class_table": "cityscapes"}))
    with pytest.raises(ArgumentError, match="calibrated for class table 'cityscapes'"):
        selseg.predict(ckpt, [test_set / "images"], out=tmp_path / "p2", coverage=0.8)
    assert not (tmp_path / "p2").exists()  # refused before anything is written


class FakeTerminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_progress_bar_draws_items_and_rate_on_a_terminal_only():
    terminal = FakeTerminal()
    with progress_bar(stream=terminal) as bar:
        assert isinstance(bar, ProgressBar)
        for done in range(4):
            bar("evaluating", done, 3 if done < 3 else 3)
    drawn = terminal.getvalue()
    assert "evaluating" in drawn and "3/3" in drawn and "/s" in drawn
    terminal = FakeTerminal()
    with progress_bar(stream=terminal) as bar:  # total 0: not known, the count without a total
        for done in range(3):
            bar("predicting", done, 0)
        assert bar.progress.tasks[0].total is None and bar.progress.tasks[0].completed == 2
    with progress_bar(quiet=True, stream=FakeTerminal()) as bar:
        assert bar is None
    with progress_bar(stream=io.StringIO()) as bar:  # not a terminal: no bar
        assert bar is None


def test_demo_never_deletes_a_folder_it_did_not_make(tmp_path):
    from selseg.training.run_folder import RunFolderError

    mine = tmp_path / "my-run"
    mine.mkdir()
    (mine / "config.yaml").write_text("name: mine\n")
    with pytest.raises(RunFolderError, match="was not written by selseg demo"):
        selseg.run_demo(mine)
    assert (mine / "config.yaml").read_text() == "name: mine\n"
