"""The experiment command on tiny fake data: trains each row once, evaluates every task,
reuses finished work, refuses a changed config, and summarises what metrics.json holds."""

import json
from importlib import resources

import pytest
import yaml

from selseg.cli.main import main
from selseg.config import ConfigError
from selseg.experiment.run import row_runs, run_experiment
from selseg.experiment.spec import load_experiment
from selseg.training.run_folder import RunFolderError
from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree

DEMO = str(resources.files("selseg") / "configs" / "demo.yaml")


@pytest.fixture
def experiment(tmp_path):
    id_root = write_segnet_tree(tmp_path / "id", {"train": 8, "val": 2, "test": 3})
    ood_root = write_ood_folder(tmp_path / "ood", count=12)
    common = tiny_overrides(tmp_path, id_root, ood_root, (2, 2)) + [
        "data.resize=null", "data.num_workers=0", "data.ood.part=train", "data.ood.holdout_fraction=0.5"]
    (tmp_path / "seg_only.yaml").write_text(yaml.safe_dump({
        "_base_": DEMO, "data": {"ood": {"part": "none"}, "void_is_ood": False}, "augmentation": {"name": "none"},
        "stages": {"stage1": {"trainable": ["encoder", "seg_decoder"], "losses": {"ce": 1.0}, "max_steps": 2}}}))
    spec = {
        "name": "tiny", "out": str(tmp_path / "exp"), "in_dist": {"root": str(id_root), "class_table": "synthetic_streets"},
        "bootstrap": 20, "component_sizes": [4, 2],
        "test_sets": {
            "val-shapes": {"split": "val", "shapes": {"root": str(ood_root), "part": "holdout", "holdout_fraction": 0.5},
                           "seed": 1, "height": [0.3, 0.6]},
            "test-shapes": {"split": "test", "shapes": {"root": str(ood_root), "part": "holdout", "holdout_fraction": 0.5},
                            "seed": 0, "height": [0.3, 0.6]},
            "val-clean": {"images": str(id_root / "val"), "labels": str(id_root / "valannot"), "ignore_id": 5},
            "test-clean": {"images": str(id_root / "test"), "labels": str(id_root / "testannot"), "ignore_id": 5}},
        "tasks": {"shapes": {"test": "test-shapes", "calibrate": "val-shapes", "kind": "ood"},
                  "coverage": {"test": "test-clean", "calibrate": "val-clean", "kind": "coverage"}},
        "rows": [
            {"name": "seg-only", "config": str(tmp_path / "seg_only.yaml"), "score": "max_softmax",
             "set": [o for o in common if not o.startswith(("stages.stage2", "data.ood.part", "data.ood.holdout"))]},
            {"name": "two-stage", "config": DEMO, "set": common, "seeds": [0, 1]},
            {"name": "two-stage+combined", "scores_of": "two-stage", "score": "combined"}]}
    path = tmp_path / "exp.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def test_experiment_trains_evaluates_resumes_and_summarises(experiment, tmp_path):
    assert main(["experiment", str(experiment)]) == 0
    spec = load_experiment(experiment)
    out = tmp_path / "exp"
    runs = {row.name: row_runs(spec, row) for row in spec.rows}
    assert [r.path for r in runs["two-stage"]] == [out / "two-stage" / "seed0", out / "two-stage" / "seed1"]
    for name in ("seg-only", "two-stage"):
        for run in runs[name]:
            assert run.folder.is_finished()
            for task in ("shapes", "coverage"):
                metrics = json.loads((run.path / "eval" / task / "metrics.json").read_text())
                assert (run.path / "eval" / task / "calibration.json").is_file()
                assert metrics["manifest"]["seed"] == run.seed
    summary = json.loads((out / "summary.json").read_text())
    shapes = summary["shapes"]
    assert set(shapes) == {"seg-only", "two-stage", "two-stage+combined"}
    for row, score in (("two-stage", "ood_decoder"), ("two-stage+combined", "combined"), ("seg-only", "max_softmax")):
        per_seed = []
        for run in runs[row]:
            m = json.loads((run.path / "eval" / "shapes" / "metrics.json").read_text())
            per_seed.append(m["scorers"][score]["ood"]["auroc"])
        assert shapes[row]["per_seed"]["auroc"] == pytest.approx(per_seed)
        assert shapes[row]["per_seed"]["mean_f1"][0] == pytest.approx(
            json.loads((runs[row][0].path / "eval" / "shapes" / "metrics.json").read_text())
            ["scorers"][score]["ood"]["components"]["mean_f1"], nan_ok=True)
        assert shapes[row]["numbers"]["auroc"] == pytest.approx(sum(per_seed) / len(per_seed))
    m0 = json.loads((runs["two-stage"][0].path / "eval" / "coverage" / "metrics.json").read_text())
    assert summary["coverage"]["two-stage"]["per_seed"]["miou@0.6"][0] == pytest.approx(
        m0["scorers"]["ood_decoder"]["coverage"]["miou_at"]["0.6"])
    assert summary["coverage"]["two-stage"]["per_seed"]["miou"][0] == pytest.approx(m0["seg"]["miou"])
    text = (out / "summary.md").read_text()
    assert "| two-stage+combined | combined | 2 |" in text and (out / "coverage_coverage.png").is_file()

    # publishing copies the summary and every run's metrics under stable names
    from selseg.experiment.run import publish

    files = publish(spec, out, tmp_path / "docs")
    assert (tmp_path / "docs" / "summary.md").read_text() == text
    assert json.loads((tmp_path / "docs" / "two-stage" / "seed1" / "shapes.json").read_text()) == json.loads(
        (runs["two-stage"][1].path / "eval" / "shapes" / "metrics.json").read_text())
    assert len([f for f in files if f.suffix == ".json"]) == 1 + 3 * 2 * 2  # summary + 3 runs x 2 tasks x 2 files
    # the validation-set numbers come from each task's calibration (for choosing rows without the test set)
    cal = json.loads((tmp_path / "docs" / "two-stage" / "seed1" / "shapes.calibration.json").read_text())
    val = cal["scorers"]["ood_decoder"]["validation"]
    assert summary["shapes"]["two-stage"]["per_seed"]["validation.best_iou"][1] == pytest.approx(val["best_iou"])
    assert 0 <= val["best_iou"] <= 1 and 0 <= val["ap"] <= 1
    assert summary["coverage"]["seg-only"]["per_seed"]["validation.aurc"][0] == pytest.approx(json.loads(
        (runs["seg-only"][0].path / "eval" / "coverage" / "calibration.json").read_text())
        ["scorers"]["max_softmax"]["validation"]["aurc"])

    # a second call trains nothing and keeps the evaluations
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*.ckpt")} | {p: p.stat().st_mtime_ns for p in out.rglob("metrics.json")}
    run_experiment(spec)
    assert stamps == {p: p.stat().st_mtime_ns for p in stamps}

    # a calibration written before it kept the validation numbers is redone; the test evaluation
    # is kept when the thresholds do not change (the evaluation is deterministic)
    cal_path = runs["seg-only"][0].path / "eval" / "shapes" / "calibration.json"
    old_cal = json.loads(cal_path.read_text())
    for entry in old_cal["scorers"].values():
        del entry["validation"]
    cal_path.write_text(json.dumps(old_cal))
    run_experiment(spec, rows=["seg-only"], train=False)
    assert "validation" in json.loads(cal_path.read_text())["scorers"]["max_softmax"]
    assert stamps == {p: p.stat().st_mtime_ns for p in stamps}
    # ... and redone when they do (here: an old file whose thresholds differ from a fresh calibration)
    for entry in old_cal["scorers"].values():
        entry["tpr_threshold"] = 0.5
    cal_path.write_text(json.dumps(old_cal))
    metrics_path = cal_path.parent / "metrics.json"
    metrics_path.write_text(json.dumps({**json.loads(metrics_path.read_text()), "marker": 1}))
    run_experiment(spec, rows=["seg-only"], train=False)
    assert "marker" not in json.loads(metrics_path.read_text())
    assert json.loads(metrics_path.read_text())["calibrated"]["ood_at_tpr"]["threshold"] == pytest.approx(
        json.loads(cal_path.read_text())["scorers"]["max_softmax"]["tpr_threshold"])
    stamps[metrics_path] = metrics_path.stat().st_mtime_ns

    # a test set whose recipe changed is refused, not silently reused
    raw = yaml.safe_load(experiment.read_text())
    raw["test_sets"]["test-shapes"]["seed"] = 5
    experiment.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match="test set 'test-shapes'.*delete the folder"):
        run_experiment(load_experiment(experiment))
    raw["test_sets"]["test-shapes"]["seed"] = 0
    # an evaluation made under other settings is redone: here the bootstrap size
    raw["bootstrap"] = 10
    experiment.write_text(yaml.safe_dump(raw))
    run_experiment(load_experiment(experiment), rows=["two-stage+combined"], train=False)
    redone = json.loads((runs["two-stage"][0].path / "eval" / "shapes" / "metrics.json").read_text())
    assert redone["bootstrap"]["resamples"] == 10
    kept = json.loads((runs["seg-only"][0].path / "eval" / "shapes" / "metrics.json").read_text())
    assert kept["bootstrap"]["resamples"] == 20  # rows not selected are left alone

    # a changed row config is refused, naming the key
    raw = yaml.safe_load(experiment.read_text())
    raw["rows"][1]["set"] = raw["rows"][1]["set"] + ["loss.temperature=0.5"]
    experiment.write_text(yaml.safe_dump(raw))
    with pytest.raises(RunFolderError, match="loss.temperature"):
        run_experiment(load_experiment(experiment))


def test_bad_experiment_files_name_the_problem(experiment):
    raw = yaml.safe_load(experiment.read_text())
    for change, message in (
            (lambda r: r["rows"].append({"name": "x", "scores_of": "nope"}), "scores_of 'nope'"),
            (lambda r: r["rows"].append({"name": "seg-only", "config": DEMO}), "unique names"),
            (lambda r: r["tasks"]["shapes"].update(test="missing"), "test set 'missing'"),
            (lambda r: r["rows"][0].update(score="softmaxx"), "score 'softmaxx'"),
            (lambda r: r["rows"][0]["set"].append("loss.temprature=1"), "temprature"),
            (lambda r: r["test_sets"]["test-shapes"]["shapes"].update(part="train"), "may train on"),
            (lambda r: r["rows"][2].update(seeds=[3]), "takes no set or seeds")):
        bad = yaml.safe_load(experiment.read_text())
        change(bad)
        experiment.write_text(yaml.safe_dump(bad))
        with pytest.raises(ConfigError, match=message):
            load_experiment(experiment)
        experiment.write_text(yaml.safe_dump(raw))


def test_schedules_scale_steps_and_keep_their_own_folder(experiment, tmp_path):
    raw = yaml.safe_load(experiment.read_text())
    raw["schedules"] = {"cpu": {}, "big": {"set": ["loss.temperature=0.3"], "step_factor": 3, "resize": [64, 64]}}
    experiment.write_text(yaml.safe_dump(raw, sort_keys=False))  # the first schedule listed is the default
    spec = load_experiment(experiment)
    from selseg.config import load_config
    from selseg.experiment.run import output_folder

    assert output_folder(spec, "cpu") == tmp_path / "exp" and output_folder(spec, "big") == tmp_path / "exp-big"
    run = row_runs(spec, spec.rows[1], "big")[0]
    cfg = load_config(spec.rows[1].config, run.overrides)
    assert run.path == tmp_path / "exp-big" / "two-stage" / "seed0" and cfg.run_dir == str(run.path)
    assert (cfg.stages.stage1.max_steps, cfg.stages.stage2.max_steps, cfg.loss.temperature) == (6, 6, 0.3)
    assert cfg.stages.stage1.checkpoint_every_n_steps == 6
    with pytest.raises(ConfigError, match="schedule 'gpu'"):
        run_experiment(spec, schedule="gpu")


def test_seeds_select_the_runs_of_those_seeds_only(experiment, tmp_path):
    spec = load_experiment(experiment)
    assert main(["experiment", str(experiment), "--rows", "two-stage", "--seeds", "1", "--quiet"]) == 0
    seed0, seed1 = row_runs(spec, spec.rows[1])
    assert seed1.folder.is_finished() and (seed1.path / "eval" / "coverage" / "metrics.json").is_file()
    assert not seed0.path.exists()
    assert not row_runs(spec, spec.rows[0])[0].path.exists()  # rows not named stay untouched
