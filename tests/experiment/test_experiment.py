"""The experiment command on tiny fake data: trains each row once, evaluates every task,
reuses finished work, refuses a changed config, and summarises what metrics.json holds."""

import contextlib
import json
import os
from importlib import resources
from pathlib import Path

import pytest
import yaml

from selseg.cli.main import main
from selseg.config import ConfigError
from selseg.errors import ArgumentError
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


def _assert_refused(experiment, cases) -> None:
    """Each (change of the file's YAML, message) is refused by load_experiment with that message."""
    raw = yaml.safe_load(experiment.read_text())
    for change, message in cases:
        bad = yaml.safe_load(experiment.read_text())
        change(bad)
        experiment.write_text(yaml.safe_dump(bad))
        with pytest.raises(ConfigError, match=message):
            load_experiment(experiment)
        experiment.write_text(yaml.safe_dump(raw))


def test_bad_experiment_files_name_the_problem(experiment):
    _assert_refused(experiment, (
            (lambda r: r["rows"].append({"name": "x", "scores_of": "nope"}), "scores_of 'nope'"),
            (lambda r: r["rows"].append({"name": "seg-only", "config": DEMO}), "unique names"),
            (lambda r: r["tasks"]["shapes"].update(test="missing"), "test set 'missing'"),
            (lambda r: r["rows"][0].update(score="softmaxx"), "score 'softmaxx'"),
            (lambda r: r["rows"][0]["set"].append("loss.temprature=1"), "temprature"),
            (lambda r: r["test_sets"]["test-shapes"]["shapes"].update(part="train"), "may train on"),
            (lambda r: r["rows"][2].update(seeds=[3]), "takes no set or seeds")))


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
    assert not list((seed1.path / "eval").rglob("examples_*.png"))  # example figures: the first seed's only
    assert main(["experiment", str(experiment), "--rows", "two-stage", "--seeds", "0", "--examples", "1", "--quiet"]) == 0
    assert list((seed0.path / "eval" / "shapes").glob("examples_*.png"))
    assert main(["experiment", str(experiment), "--seeds", "7", "--quiet"]) == 2  # no run has seed 7


def test_tasks_evaluate_only_the_named_tasks(experiment, tmp_path):
    spec = load_experiment(experiment)
    assert main(["experiment", str(experiment), "--rows", "seg-only", "--tasks", "coverage", "--quiet"]) == 0
    run = row_runs(spec, spec.rows[0])[0]
    assert (run.path / "eval" / "coverage" / "metrics.json").is_file()
    assert not (run.path / "eval" / "shapes").exists()
    summary = json.loads((tmp_path / "exp" / "summary.json").read_text())
    assert "seg-only" in summary["coverage"] and "seg-only" not in summary.get("shapes", {})
    # a summary alone (here published) starts none of the tasks the run lacks
    assert main(["experiment", str(experiment), "--rows", "seg-only", "--summary-only", "--quiet",
                 "--publish", str(tmp_path / "pub")]) == 0
    assert not (run.path / "eval" / "shapes").exists()
    assert json.loads((tmp_path / "pub" / "summary.json").read_text()) == summary
    assert (tmp_path / "pub" / "seg-only" / "seed0" / "coverage.json").is_file()
    for conflicting in (["--tasks", "shapes"], ["--reevaluate"], ["--examples", "1"], ["--no-train"]):
        with pytest.raises(SystemExit) if conflicting == ["--no-train"] else contextlib.nullcontext():
            assert main(["experiment", str(experiment), "--summary-only", *conflicting, "--quiet"]) == 2
    assert not (run.path / "eval" / "shapes").exists()
    # ... nor summarises a finished run whose row's config changed since it was trained
    changed = yaml.safe_load(experiment.read_text())
    changed["rows"][0]["set"] = [*changed["rows"][0]["set"], "loss.temperature=0.3"]
    (tmp_path / "changed.yaml").write_text(yaml.safe_dump(changed))
    assert main(["experiment", str(tmp_path / "changed.yaml"), "--summary-only", "--quiet"]) == 2
    with pytest.raises(ConfigError, match="train=False"):
        run_experiment(spec, evaluate=False)
    # the rest later, from the finished run
    assert main(["experiment", str(experiment), "--rows", "seg-only", "--no-train", "--tasks", "shapes", "--quiet"]) == 0
    assert (run.path / "eval" / "shapes" / "metrics.json").is_file()
    assert main(["experiment", str(experiment), "--tasks", "nope", "--quiet"]) == 2


def test_restore_brings_published_rows_back_and_a_later_training_reevaluates(experiment, tmp_path):
    spec = load_experiment(experiment)
    assert main(["experiment", str(experiment), "--rows", "seg-only", "--quiet", "--publish", str(tmp_path / "pub")]) == 0
    summary = json.loads((tmp_path / "exp" / "summary.json").read_text())
    import shutil

    shutil.rmtree(tmp_path / "exp")  # the run folders are lost; the published folder is all that is left
    # a typo in the selection is refused before anything is restored
    for typo in (["--rows", "nope"], ["--tasks", "nope"], ["--schedule", "nope"]):
        assert main(["experiment", str(experiment), *typo, "--quiet", "--restore", str(tmp_path / "pub")]) == 2
        assert not (tmp_path / "exp").exists()
    # a row changed since it was published is not restored: its numbers are another config's
    changed = yaml.safe_load(experiment.read_text())
    changed["rows"][0]["set"] = [*changed["rows"][0]["set"], "loss.temperature=0.3"]
    (tmp_path / "changed.yaml").write_text(yaml.safe_dump(changed))
    from selseg.experiment.run import restore

    lines = []
    assert restore(load_experiment(tmp_path / "changed.yaml"), tmp_path / "pub", log=lines.append) == []
    assert len(lines) == 1 and "not restored: seg-only seed 0" in lines[0] and "loss.temperature" in lines[0]
    # a new row is added beside the restored one: the summary shows both, the restored numbers unchanged
    assert main(["experiment", str(experiment), "--rows", "two-stage", "--seeds", "0", "--tasks", "coverage", "--quiet",
                 "--restore", str(tmp_path / "pub")]) == 0
    after = json.loads((tmp_path / "exp" / "summary.json").read_text())
    assert after["coverage"]["seg-only"] == summary["coverage"]["seg-only"]
    assert after["shapes"]["seg-only"] == summary["shapes"]["seg-only"]
    assert "two-stage" in after["coverage"]
    seg_only = row_runs(spec, spec.rows[0])[0]
    assert not seg_only.folder.config_path.is_file() and (seg_only.path / "eval" / "coverage" / "restored-from").is_file()
    # a run that holds a training is never overwritten: the two-stage run's own evaluation stays
    two_stage = row_runs(spec, spec.rows[1])[0].path / "eval" / "coverage" / "metrics.json"
    stamp = two_stage.stat().st_mtime_ns
    (tmp_path / "pub" / "two-stage" / "seed0").mkdir(parents=True)
    for name in ("coverage.json", "coverage.calibration.json", "shapes.json"):
        shutil.copy2(tmp_path / "pub" / "seg-only" / "seed0" / name, tmp_path / "pub" / "two-stage" / "seed0" / name)
    assert not [f for f in restore(spec, tmp_path / "pub") if "two-stage" in str(f)]
    assert two_stage.stat().st_mtime_ns == stamp
    assert not (two_stage.parent.parent / "shapes").exists()  # not even the tasks it has not evaluated
    shutil.rmtree(tmp_path / "pub" / "two-stage")
    # training the restored row later redoes its evaluation (the published numbers are another training's)
    metrics = seg_only.path / "eval" / "coverage" / "metrics.json"
    marked = json.loads(metrics.read_text())
    marked["seg"]["miou"] = -1.0  # were it kept, the summary would show this
    metrics.write_text(json.dumps(marked))
    assert main(["experiment", str(experiment), "--rows", "seg-only", "--tasks", "coverage", "--quiet"]) == 0
    assert not (seg_only.path / "eval" / "coverage" / "restored-from").exists()
    assert 0 <= json.loads(metrics.read_text())["seg"]["miou"] <= 1
    # ... and the tasks it did not evaluate lose theirs too: no old numbers beside the new training
    assert not list((seg_only.path / "eval" / "shapes").glob("*"))
    assert "seg-only" not in json.loads((tmp_path / "exp" / "summary.json").read_text()).get("shapes", {})
    # a file that is not an evaluation is refused, naming it
    bad = tmp_path / "pub" / "two-stage" / "seed1"
    bad.mkdir(parents=True)
    (bad / "coverage.json").write_text("{}")
    with pytest.raises(Exception, match="coverage.json"):
        restore(spec, tmp_path / "pub")
    with pytest.raises(ConfigError, match="schedule 'nope'"):
        restore(spec, tmp_path / "pub", "nope")
    assert main(["experiment", str(experiment), "--restore", str(tmp_path / "nope"), "--quiet"]) == 2


def test_a_classwise_row_scores_an_existing_run_and_old_calibrations_gain_it(experiment, tmp_path):
    data = yaml.safe_load(experiment.read_text())
    data["rows"].append({"name": "seg-only+classwise", "scores_of": "seg-only", "score": "max_softmax_classwise"})
    experiment.write_text(yaml.safe_dump(data))
    spec = load_experiment(experiment)
    assert main(["experiment", str(experiment), "--rows", "seg-only", "--tasks", "coverage", "--quiet"]) == 0
    run = row_runs(spec, spec.rows[0])[0]
    folder = run.path / "eval" / "coverage"
    metrics = json.loads((folder / "metrics.json").read_text())
    summary = json.loads((tmp_path / "exp" / "summary.json").read_text())["coverage"]
    assert summary["seg-only+classwise"]["per_seed"]["miou@0.6"][0] == pytest.approx(
        metrics["scorers"]["max_softmax_classwise"]["coverage"]["miou_at"]["0.6"])
    assert summary["seg-only"]["per_seed"]["miou@0.6"][0] == pytest.approx(
        metrics["scorers"]["max_softmax"]["coverage"]["miou_at"]["0.6"])
    # a calibration written before the classwise scorers existed is redone, and so is its evaluation
    cal = json.loads((folder / "calibration.json").read_text())
    cal["scorers"] = {k: v for k, v in cal["scorers"].items() if not k.endswith("_classwise")}
    (folder / "calibration.json").write_text(json.dumps(cal))
    old = dict(metrics)
    old["scorers"] = {k: v for k, v in metrics["scorers"].items() if not k.endswith("_classwise")}
    (folder / "metrics.json").write_text(json.dumps(old))
    assert main(["experiment", str(experiment), "--rows", "seg-only", "--no-train", "--tasks", "coverage", "--quiet"]) == 0
    again = json.loads((folder / "metrics.json").read_text())
    assert "max_softmax_classwise" in again["scorers"]
    assert "max_softmax_classwise" in json.loads((folder / "calibration.json").read_text())["scorers"]
    # an evaluation without the row's scorer is left out of the summary with a line naming it
    (folder / "metrics.json").write_text(json.dumps(old))
    lines = []
    run_experiment(spec, train=False, evaluate=False, log=lines.append)
    summary = json.loads((tmp_path / "exp" / "summary.json").read_text())["coverage"]
    assert "seg-only+classwise" not in summary and "seg-only" in summary
    left = [line for line in lines if "left out of the summary" in line]
    assert len(left) == 1 and "seg-only+classwise seed 0 coverage" in left[0]
    assert "'max_softmax_classwise'" in left[0] and "--rows seg-only --seeds 0 --tasks coverage" in left[0]
    md = (tmp_path / "exp" / "summary.md").read_text()
    assert "## Left out" in md and str(folder / "metrics.json") in md
    (folder / "metrics.json").write_text(json.dumps(again))
    # published calibrations leave the per-class counts out (K x 4096 numbers each)
    from selseg.experiment.run import publish

    publish(spec, tmp_path / "exp", tmp_path / "pub")
    published = json.loads((tmp_path / "pub" / "seg-only" / "seed0" / "coverage.calibration.json").read_text())
    entry = published["scorers"]["max_softmax_classwise"]
    assert "class_counts" not in entry and entry["coverage_thresholds"]


def test_shifted_and_hardest_test_sets_with_a_grouped_task(experiment, tmp_path):
    raw = yaml.safe_load(experiment.read_text())
    raw["test_sets"].update({
        "val-shifted": {"source": "val-clean", "shift": {"corruptions": ["noise", "colour"], "severities": [2, 5],
                                                         "copies": 3, "seed": 1}},
        "test-shifted": {"source": "test-clean", "shift": {"corruptions": ["noise", "colour"], "severities": [2, 5],
                                                           "copies": 3}},
        "test-hardest": {"source": "test-shifted", "hardest": {"row": "seg-only", "count": 4}}})
    raw["tasks"] = {"shifted": {"test": "test-shifted", "calibrate": "val-shifted", "kind": "coverage",
                                "group_by": "family"},
                    "hardest": {"test": "test-hardest", "calibrate": "val-shifted", "kind": "coverage"}}
    raw["rows"] = raw["rows"][:1]
    experiment.write_text(yaml.safe_dump(raw))
    spec = load_experiment(experiment)
    assert spec.test_sets["test-hardest"].ignore_id == 5  # inherited from test-clean through test-shifted
    run_experiment(spec)
    out = tmp_path / "exp"
    pool = json.loads((out / "test_sets" / "test-shifted" / "manifest.json").read_text())
    assert len(pool["frames"]) == 9 and pool["ignore_id"] == 5 and pool["class_table"]["name"] == "synthetic_streets"
    # the hardest 4: the frames the row's checkpoint segments worst, by its own per-image mIoU
    selection = json.loads((out / "test_sets" / "test-hardest" / "selection.json").read_text())
    assert selection["count"] == 4 and selection["of"] == 9
    assert sorted(p.stem for p in (out / "test_sets" / "test-hardest" / "images").iterdir()) == sorted(
        r["name"] for r in selection["images"])
    assert [r["miou"] for r in selection["images"]] == sorted(r["miou"] for r in selection["images"])
    run = row_runs(spec, spec.rows[0])[0]
    metrics = json.loads((run.path / "eval" / "shifted" / "metrics.json").read_text())
    assert set(metrics["groups"]) == {"noise", "colour"}
    summary = json.loads((out / "summary.json").read_text())
    for family in ("noise", "colour"):
        assert summary[f"shifted/{family}"]["seg-only"]["numbers"]["miou"] == pytest.approx(
            metrics["groups"][family]["seg"]["miou"])
        assert (out / f"coverage_shifted_{family}.png").is_file()
    text = (out / "summary.md").read_text()
    assert "## shifted/noise: coverage on the family 'noise' frames of test-shifted" in text
    # built once: a second run reuses the sets; a changed recipe is refused
    stamp = (out / "test_sets" / "test-shifted" / "manifest.json").stat().st_mtime_ns
    run_experiment(spec, train=False)
    assert (out / "test_sets" / "test-shifted" / "manifest.json").stat().st_mtime_ns == stamp
    # an evaluation made on another build of its test set (another listing) is redone
    hardest = run.path / "eval" / "hardest" / "metrics.json"
    listing = json.loads(hardest.read_text())["manifest"]["listing_sha256"]
    from selseg.api.evaluation import test_set_checksum

    assert listing == test_set_checksum(out / "test_sets" / "test-hardest" / "images",
                                        out / "test_sets" / "test-hardest" / "labels")
    other = json.loads(hardest.read_text())
    other["manifest"]["listing_sha256"] = "0" * 64
    hardest.write_text(json.dumps(other))
    run_experiment(spec, train=False)
    assert json.loads(hardest.read_text())["manifest"]["listing_sha256"] == listing
    # ... and a restored one is left out of the summary, with a line: it has no checkpoint to redo it
    from selseg.experiment.run import TestSets, drop_restored_of_other_builds

    for task, listed in (("hardest", "0" * 64), ("shifted", None)):
        folder = run.path / "eval" / task
        (folder / "restored-from").write_text(json.dumps({"from": "pub", "wall_time_s": None}))
        if listed is not None:
            other = json.loads((folder / "metrics.json").read_text())
            other["manifest"]["listing_sha256"] = listed
            (folder / "metrics.json").write_text(json.dumps(other))
    lines = []
    dropped = drop_restored_of_other_builds(spec, TestSets(spec, out, None), [run], lines.append)
    assert dropped == [run.path / "eval" / "hardest"] and not list(dropped[0].glob("*"))
    assert len(lines) == 1 and "restored seg-only seed 0 hardest left out" in lines[0] and "'test-hardest'" in lines[0]
    assert (run.path / "eval" / "shifted" / "metrics.json").is_file()  # same listing: kept
    (run.path / "eval" / "shifted" / "restored-from").unlink()
    # the selection records the selecting checkpoint's bytes, not only its path: a retrained
    # row (same path, other weights) is refused until the set is rebuilt
    from selseg.files import file_sha256

    recorded = json.loads((out / "test_sets" / "test-hardest" / "spec.json").read_text())
    checkpoint = Path(recorded["selected_by"])
    assert recorded["selected_by_sha256"] == file_sha256(checkpoint)
    # a set selected before the digest was recorded gains it when the checkpoint is older
    # than the selection, and is refused when the checkpoint was written after it
    legacy = {k: v for k, v in recorded.items() if k != "selected_by_sha256"}
    (out / "test_sets" / "test-hardest" / "spec.json").write_text(json.dumps(legacy))
    run_experiment(spec, train=False)
    assert json.loads((out / "test_sets" / "test-hardest" / "spec.json").read_text()) == recorded
    (out / "test_sets" / "test-hardest" / "spec.json").write_text(json.dumps(legacy))
    later = (out / "test_sets" / "test-hardest" / "spec.json").stat().st_mtime + 60
    os.utime(checkpoint, (later, later))
    with pytest.raises(ConfigError, match="test set 'test-hardest'.*delete the folder"):
        run_experiment(spec, train=False)
    (out / "test_sets" / "test-hardest" / "spec.json").write_text(json.dumps(recorded))
    with checkpoint.open("ab") as f:
        f.write(b"another training")
    with pytest.raises(ConfigError, match="test set 'test-hardest'.*delete the folder"):
        run_experiment(spec, train=False)
    raw["test_sets"]["test-shifted"]["shift"]["seed"] = 9
    experiment.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match="test set 'test-shifted'.*delete the folder"):
        run_experiment(load_experiment(experiment), train=False)


def test_bad_derived_test_sets_are_refused(experiment):
    _assert_refused(experiment, (
            (lambda r: r["test_sets"].update(x={"source": "nope", "shift": {}}), "source 'nope'"),
            (lambda r: r["test_sets"].update(x={"source": "test-clean"}), "source \\+ one of shift / hardest"),
            (lambda r: r["test_sets"].update(x={"source": "test-clean", "shift": {"corruptions": ["rain"]}}), "rain"),
            (lambda r: r["test_sets"].update(x={"source": "test-clean", "hardest": {"row": "nope", "count": 2}}),
             "hardest.row 'nope'"),
            (lambda r: r["test_sets"].update(x={"source": "y", "shift": {}}, y={"source": "x", "shift": {}}), "cycle"),
            (lambda r: r["tasks"]["coverage"].update(group_by="family"), "group_by 'family' needs a shifted")))


def test_a_row_takes_its_stage1_from_another_row(experiment, tmp_path):
    raw = yaml.safe_load(experiment.read_text())
    two_stage = raw["rows"][1]
    raw["rows"].append({"name": "failure", "config": two_stage["config"], "seeds": [0], "stages_of": {"stage1": "two-stage"},
                        "set": two_stage["set"] + ["stages.stage2.losses.failure=1.0"]})
    experiment.write_text(yaml.safe_dump(raw))
    spec = load_experiment(experiment)
    with pytest.raises(ConfigError, match="takes its stage1 from row 'two-stage' seed 0.*run that row first"):
        run_experiment(spec, rows=["failure"])
    run_experiment(spec, rows=["two-stage", "failure"], seeds=[0])
    run = row_runs(spec, spec.rows[-1])[0]
    source = row_runs(spec, spec.rows[1])[0]
    assert run.folder.is_finished() and not run.folder.stage_dir("stage1").exists()
    assert f"stages.stage1.weights_from={source.folder.stage_checkpoint('stage1')}" in run.overrides
    assert (run.path / "eval" / "coverage" / "metrics.json").is_file()
    _assert_refused(experiment, ((lambda r: r["rows"][-1].update(stages_of={"stage1": "nope"}), "not another trained row"),
                                 (lambda r: r["rows"][-1].update(seeds=[0, 5]), "no seeds \\[5\\]")))


@pytest.mark.slow
def test_experiment_under_ddp_trains_on_two_ranks_and_evaluates_on_rank_zero(experiment, tmp_path):
    """Lightning re-runs `selseg experiment` for rank 1: it trains in step with rank 0, then
    leaves the evaluation (and the test sets, the summary) to rank 0."""
    import subprocess
    import sys

    raw = yaml.safe_load(experiment.read_text())
    raw["rows"] = raw["rows"][:2]
    raw["rows"][1]["seeds"] = [0]
    raw["rows"][1]["set"] = [o for o in raw["rows"][1]["set"] if not o.startswith("data.batch_size")] + [
        "data.batch_size=2", "trainer.devices=2", "trainer.strategy=ddp", "trainer.accelerator=cpu"]
    experiment.write_text(yaml.safe_dump(raw))
    done = subprocess.run([sys.executable, "-m", "selseg.cli.main", "experiment", str(experiment), "--quiet"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "starts at step 0 of 2" in done.stderr and ", on 2 processes (DDPStrategy)" in done.stderr  # both ranks ran
    spec = load_experiment(experiment)
    for row in spec.rows:
        run = row_runs(spec, row)[0]
        assert run.folder.is_finished() and (run.path / "eval" / "coverage" / "metrics.json").is_file()
    assert done.stdout.count("two-stage seed 0 evaluated") == 1  # rank 0 alone evaluated
    assert (tmp_path / "exp" / "summary.md").is_file()


def test_an_ensemble_row_evaluates_its_members_as_one_network_and_is_published_and_restored(experiment, tmp_path):
    import shutil

    from selseg.api import evaluate_checkpoint
    from selseg.experiment.run import publish, restore

    raw = yaml.safe_load(experiment.read_text())
    raw["rows"].append({"name": "two-stage-ensemble", "ensemble_of": "two-stage", "seeds": [0, 1],
                        "score": "mutual_information"})
    raw["rows"].append({"name": "two-stage-ensemble+entropy", "scores_of": "two-stage-ensemble", "score": "entropy"})
    experiment.write_text(yaml.safe_dump(raw))
    spec = load_experiment(experiment)
    lines = []
    run_experiment(spec, rows=["two-stage-ensemble"], train=False, tasks=["coverage"], log=lines.append)
    assert any("ensemble two-stage-ensemble waits for two-stage seeds [0, 1]" in line for line in lines)
    # naming the ensemble trains its members (the row it averages) and then evaluates it
    run_experiment(spec, rows=["two-stage-ensemble+entropy"], tasks=["coverage"], log=lambda *_: None)
    (ensemble,) = row_runs(spec, spec.rows[-2])
    assert [r.path for r in row_runs(spec, spec.rows[-1])] == [ensemble.path]  # another score of the same run
    assert ensemble.path == tmp_path / "exp" / "two-stage-ensemble" / "ensemble"
    members = [str(m.folder.stage_checkpoint("stage2")) for m in ensemble.members]
    metrics = json.loads((ensemble.path / "eval" / "coverage" / "metrics.json").read_text())
    assert metrics["manifest"]["checkpoint"] == members and metrics["score"] == "mutual_information"
    # the same numbers as evaluating the two checkpoints as one network by hand
    by_hand = evaluate_checkpoint(members, images=tmp_path / "id" / "test", labels=tmp_path / "id" / "testannot",
                                  ignore_id=5, calibration=ensemble.path / "eval" / "coverage" / "calibration.json")
    assert metrics["seg"]["miou"] == pytest.approx(by_hand.seg["miou"], abs=1e-12)
    assert (metrics["scorers"]["mutual_information"]["coverage"]["aurc"]
            == pytest.approx(by_hand.scorers["mutual_information"]["coverage"]["aurc"], abs=1e-12))
    summary = json.loads((tmp_path / "exp" / "summary.json").read_text())
    assert summary["coverage"]["two-stage-ensemble"]["score"] == "mutual_information"
    assert summary["coverage"]["two-stage-ensemble"]["numbers"]["miou"] == pytest.approx(metrics["seg"]["miou"])
    assert summary["coverage"]["two-stage-ensemble"]["members"] == [0, 1]
    assert "| two-stage-ensemble | mutual_information | ensemble of 2 |" in (tmp_path / "exp" / "summary.md").read_text()
    assert summary["coverage"]["two-stage-ensemble+entropy"]["score"] == "entropy"
    written = publish(spec, tmp_path / "exp", tmp_path / "pub")
    assert tmp_path / "pub" / "two-stage-ensemble" / "ensemble" / "coverage.json" in written
    shutil.rmtree(tmp_path / "exp")
    restored = restore(spec, tmp_path / "pub")
    assert ensemble.path / "eval" / "coverage" / "metrics.json" in restored
    assert json.loads((ensemble.path / "eval" / "coverage" / "metrics.json").read_text())["seg"] == metrics["seg"]


def test_a_tta_row_evaluates_each_seed_with_its_views_and_redoes_them_when_they_change(experiment, tmp_path):
    import shutil

    from selseg.api import evaluate_checkpoint
    from selseg.experiment.run import publish, restore

    raw = yaml.safe_load(experiment.read_text())
    raw["rows"].append({"name": "two-stage-tta", "tta_of": "two-stage", "tta": {"flip": True}, "seeds": [1],
                        "score": "max_softmax"})
    raw["rows"].append({"name": "two-stage-tta+mi", "scores_of": "two-stage-tta", "score": "mutual_information"})
    experiment.write_text(yaml.safe_dump(raw))
    spec = load_experiment(experiment)
    lines = []
    run_experiment(spec, rows=["two-stage-tta"], train=False, tasks=["coverage"], log=lines.append)
    assert any("tta row two-stage-tta waits for two-stage seeds [1]" in line for line in lines)
    run_experiment(spec, rows=["two-stage-tta+mi"], tasks=["coverage"], log=lines.append)  # trains two-stage
    (run,) = row_runs(spec, spec.rows[-2])
    assert run.path == tmp_path / "exp" / "two-stage-tta" / "seed1" and run.seed == 1
    assert [r.path for r in row_runs(spec, spec.rows[-1])] == [run.path]
    ckpt = str(run.members[0].folder.stage_checkpoint("stage2"))
    assert run.members[0].path == tmp_path / "exp" / "two-stage" / "seed1"
    folder = run.path / "eval" / "coverage"
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["manifest"]["checkpoint"] == ckpt and metrics["manifest"]["tta"] == {"scales": [1.0], "flip": True}
    assert json.loads((folder / "calibration.json").read_text())["tta"] == {"scales": [1.0], "flip": True}
    # the numbers of the flip-averaged network evaluated by hand at the same thresholds
    kwargs = dict(images=tmp_path / "id" / "test", labels=tmp_path / "id" / "testannot", ignore_id=5,
                  calibration=folder / "calibration.json")
    by_hand = evaluate_checkpoint(ckpt, tta_flip=True, **kwargs)
    assert metrics["seg"]["miou"] == pytest.approx(by_hand.seg["miou"], abs=1e-12)
    for name in ("max_softmax", "mutual_information"):
        assert metrics["scorers"][name]["coverage"]["aurc"] == pytest.approx(by_hand.scorers[name]["coverage"]["aurc"],
                                                                          abs=1e-12)
        at = by_hand.scorers[name]["calibrated"]["coverage"]["0.6"]
        assert metrics["scorers"][name]["calibrated"]["coverage"]["0.6"] == pytest.approx(at, abs=1e-12)
    # the calibration holds for those views only
    with pytest.raises(ArgumentError, match=r"test-time augmentation \{'scales': \[1.0\], 'flip': True\}"):
        evaluate_checkpoint(ckpt, **kwargs)
    summary = json.loads((tmp_path / "exp" / "summary.json").read_text())
    assert summary["coverage"]["two-stage-tta"]["tta"] == {"scales": [1.0], "flip": True}
    assert summary["coverage"]["two-stage-tta"]["members"] is None
    assert summary["coverage"]["two-stage-tta+mi"]["numbers"]["aurc"] == pytest.approx(
        metrics["scorers"]["mutual_information"]["coverage"]["aurc"])
    assert "| two-stage-tta | max_softmax | 1 seed, TTA flip |" in (tmp_path / "exp" / "summary.md").read_text()
    assert any(line.startswith("selseg experiment: two-stage-tta (two-stage seed 1, TTA flip) evaluated") for line in lines)
    # other views: calibration and evaluation redone
    raw["rows"][-2]["tta"] = {"flip": True, "scales": [1.0, 0.5]}
    experiment.write_text(yaml.safe_dump(raw))
    spec = load_experiment(experiment)
    run_experiment(spec, rows=["two-stage-tta"], tasks=["coverage"], log=lines.append)
    assert json.loads((folder / "metrics.json").read_text())["manifest"]["tta"] == {"scales": [1.0, 0.5], "flip": True}
    assert json.loads((folder / "calibration.json").read_text())["tta"] == {"scales": [1.0, 0.5], "flip": True}
    assert "| two-stage-tta | max_softmax | 1 seed, TTA flip x 2 scales |" in (tmp_path / "exp" / "summary.md").read_text()
    assert "selseg experiment: two-stage-tta (two-stage seed 1, TTA flip x 2 scales) evaluated" in lines[-1]
    written = publish(spec, tmp_path / "exp", tmp_path / "pub")
    assert tmp_path / "pub" / "two-stage-tta" / "seed1" / "coverage.json" in written
    shutil.rmtree(tmp_path / "exp")
    assert folder / "metrics.json" in restore(spec, tmp_path / "pub")


def test_bad_tta_rows_are_refused(experiment):
    def add(row):
        return lambda r: r["rows"].append({"name": "tta", **row})

    _assert_refused(experiment, (
        (add({"tta_of": "nope", "tta": {"flip": True}}), "tta_of 'nope' is not a trained row"),
        (add({"tta_of": "two-stage+combined", "tta": {"flip": True}}), "is not a trained row"),
        (add({"tta_of": "two-stage"}), "tta_of needs tta"),
        (add({"tta_of": "two-stage", "tta": {"flip": True}, "seeds": [5]}), "must be distinct seeds of 'two-stage'"),
        (add({"tta_of": "two-stage", "tta": {"flip": False}}), "alone is one view"),
        (add({"tta_of": "two-stage", "tta": {"scales": [1.0, 9.0]}}), "must be distinct factors in"),
        (add({"tta_of": "two-stage", "tta": {"flip": True}, "set": ["seed=3"]}), "takes no set or stages_of"),
        (add({"config": DEMO, "tta": {"flip": True}}), "tta belongs to a tta_of or ensemble_of row"),
        (add({"tta_of": "two-stage", "ensemble_of": "two-stage", "seeds": [0, 1], "tta": {"flip": True}}),
         "exactly one of config / scores_of / ensemble_of / tta_of")))


def test_bad_ensemble_rows_are_refused(experiment):
    def add(row):
        return lambda r: r["rows"].append({"name": "ens", **row})

    _assert_refused(experiment, (
        (add({"ensemble_of": "nope", "seeds": [0, 1]}), "ensemble_of 'nope' is not a trained row"),
        (add({"scores_of": "two-stage", "score": "mutual_information"}), "score 'mutual_information'"),
        (add({"ensemble_of": "two-stage", "seeds": [0]}), "two or more distinct seeds"),
        (add({"ensemble_of": "two-stage", "seeds": [0, 5]}), "two or more distinct seeds"),
        (add({"ensemble_of": "two-stage", "seeds": [0, 1], "set": ["seed=3"]}), "takes no set or stages_of"),
        (add({"ensemble_of": "two-stage", "config": DEMO}), "exactly one of config / scores_of / ensemble_of"),
        (lambda r: r["rows"][1].update(score="mutual_information"), "score 'mutual_information'")))
