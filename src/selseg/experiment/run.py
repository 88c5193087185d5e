"""``selseg experiment FILE``: trains every row of an experiment (one run folder per row and
seed), evaluates each on every task with validation-calibrated operating points, and writes
the summary. Resumable: a finished run, an existing calibration or metrics file is kept (a
run whose config changed is refused, naming the keys); an interrupted run is resumed."""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from selseg.api.evaluation import calibrate, evaluate_checkpoint, test_set_checksum
from selseg.api.training import train as train_config
from selseg.config import ConfigError, load_config
from selseg.data.formats import format_class_table
from selseg.evaluation.calibration import Calibration, tta_label, tta_record
from selseg.evaluation.result import EvaluationResult
from selseg.experiment.restored import RESTORED_MARK, drop_restored, drop_restored_task, is_restored, read_json
from selseg.experiment.spec import ExperimentSpec, RowSpec, TestSetSpec
from selseg.files import file_sha256
from selseg.progress import ProgressCallback
from selseg.training.run_folder import RunFolder, config_differences
from selseg.training.runner import is_global_zero


@dataclass
class RowRun:
    row: RowSpec
    seed: int
    path: Path
    overrides: list[str]
    reused: dict[str, Path] = field(default_factory=dict)  # stage -> the other row's checkpoint it loads
    # an ensemble row's: the runs it averages (two or more); a tta_of row's: the one run it views
    members: list["RowRun"] = field(default_factory=list)
    tta: tuple[tuple[float, ...], bool] | None = None  # (scales, flip) of test-time augmentation

    @property
    def folder(self) -> RunFolder:
        return RunFolder(self.path)

    def is_ready(self) -> bool:
        """Trained: a run's folder is finished, an ensemble's (or a tta row's) every member's."""
        return all(m.folder.is_finished() for m in self.members) if self.members else self.folder.is_finished()


def _scaled_steps(config: str, overrides: list[str], factor: float) -> list[str]:
    if factor == 1.0:
        return []
    cfg = load_config(config, overrides)
    out = []
    for name, stage in cfg.stages.items():
        out.append(f"stages.{name}.max_steps={max(1, round(stage.max_steps * factor))}")
        out.append(f"stages.{name}.checkpoint_every_n_steps={max(1, round(stage.checkpoint_every_n_steps * factor))}")
        if stage.val_every_n_steps:
            out.append(f"stages.{name}.val_every_n_steps={max(1, round(stage.val_every_n_steps * factor))}")
    return out


def output_folder(spec: ExperimentSpec, schedule: str | None) -> Path:
    """The experiment's folder: ``out``, or ``OUT-SCHEDULE`` for a schedule other than the
    first one listed (so CPU and GPU runs never share a run folder)."""
    if schedule is None or not spec.schedules or schedule == next(iter(spec.schedules)):
        return Path(spec.out)
    return Path(f"{spec.out}-{schedule}")


def row_runs(spec: ExperimentSpec, row: RowSpec, schedule: str | None = None) -> list[RowRun]:
    """The runs of a row, one per seed: ``OUT/ROW/seedS`` with ``run_dir`` and ``seed`` set; an
    ensemble row's one run ``OUT/ROW/ensemble`` (its seed the first member's) over its members';
    a tta_of row's ``OUT/ROW/seedS``, each over the viewed row's run of that seed."""
    scored = next((r for r in spec.rows if r.name == row.scores_of), None)
    if scored is not None and (scored.ensemble_of or scored.tta_of):  # the evaluated runs, another score
        return [dataclasses.replace(run, row=row) for run in row_runs(spec, scored, schedule)]
    tta = None if row.tta is None else (tuple(float(x) for x in row.tta.scales), bool(row.tta.flip))
    if row.ensemble_of:
        source = next(r for r in spec.rows if r.name == row.ensemble_of)
        members = [run for run in row_runs(spec, source, schedule) if run.seed in row.seeds]
        return [RowRun(row, row.seeds[0], output_folder(spec, schedule) / row.name / "ensemble", [], members=members,
                       tta=tta)]
    if row.tta_of:
        source = {run.seed: run for run in row_runs(spec, next(r for r in spec.rows if r.name == row.tta_of), schedule)}
        return [RowRun(row, seed, output_folder(spec, schedule) / row.name / f"seed{seed}", [], members=[source[seed]],
                       tta=tta) for seed in row.seeds]
    trained = row if row.config else next(r for r in spec.rows if r.name == row.scores_of)
    sched = spec.schedules[schedule] if schedule else None
    base = [*(sched.set if sched else []), *trained.set]
    runs = []
    for seed in trained.seeds:
        path = output_folder(spec, schedule) / trained.name / f"seed{seed}"
        overrides = [*base, f"run_dir={path}", f"seed={seed}"]
        reused = {stage: RunFolder(output_folder(spec, schedule) / other / f"seed{seed}").stage_checkpoint(stage)
                  for stage, other in trained.stages_of.items()}
        overrides += [f"stages.{stage}.weights_from={ckpt}" for stage, ckpt in reused.items()]
        overrides += _scaled_steps(trained.config, overrides, sched.step_factor if sched else 1.0)
        runs.append(RowRun(row, seed, path, overrides, reused))
    return runs


def trained_row(spec: ExperimentSpec, name: str) -> str:
    """The trained row whose runs row ``name`` uses: itself, the row it scores, or the row whose
    seeds its ensemble or its test-time augmentation (or the one it scores) runs."""
    row = next(r for r in spec.rows if r.name == name)
    if row.scores_of:
        return trained_row(spec, row.scores_of)
    return row.ensemble_of or row.tta_of or row.name


def _spawns_ranks(run: RowRun) -> bool:
    """Whether the run's training starts more than one process (DDP over several devices or nodes)."""
    trainer = load_config(run.row.config, run.overrides).trainer
    return str(trainer.devices) not in ("1", "[0]") or trainer.num_nodes > 1


def train_run(run: RowRun, log=print) -> None:
    config = run.row.config
    folder = run.folder
    if folder.is_finished():
        folder.check_config(load_config(config, run.overrides))
        return
    for stage, checkpoint in run.reused.items():
        if not checkpoint.is_file():
            raise ConfigError(f"row {run.row.name!r} takes its {stage} from row {run.row.stages_of[stage]!r} seed "
                              f"{run.seed}, which has not finished it ({checkpoint}): run that row first")
    resume = folder.config_path.is_file()
    drop_restored(run.path)
    log(f"selseg experiment: {'resuming' if resume else 'training'} {run.row.name} seed {run.seed} -> {run.path}")
    train_config(config, overrides=run.overrides, resume=resume, evaluate=False)
    log(f"selseg experiment: run folder {run.path}")


def final_checkpoint(run: RowRun, cfg) -> Path:
    """The checkpoint of the run's last stage (``cfg``: the run's resolved config)."""
    return run.folder.stage_checkpoint(list(cfg.stages)[-1])


def build_test_set(spec: ExperimentSpec, name: str, ts: TestSetSpec, out: Path,
                   sets: "TestSets | None" = None) -> tuple[Path, Path]:
    """(images, labels) of a test set; a built one is written once under ``OUT/test_sets``
    (and refused when its recipe changed since). ``sets`` resolves a derived set's source."""
    if ts.images is not None:
        return Path(ts.images), Path(ts.labels)
    folder = out / "test_sets" / name
    wanted = json.loads(json.dumps(dataclasses.asdict(ts)))  # tuples as lists, as read back
    for key, unset in (("source", None), ("shift", None), ("hardest", None), ("feather", 0.0), ("dataset", None),
                       ("part", None)):
        if wanted[key] == unset:  # sets built before these keys existed record none of them
            del wanted[key]
    if wanted.get("hardest") and wanted["hardest"].get("label_map") is None:
        del wanted["hardest"]["label_map"]
    if ts.source is not None:
        wanted["built_from"] = [str(p) for p in sets[ts.source]]
        wanted["resize"] = list(sets.resize) if sets.resize else None
        if ts.hardest is not None:
            checkpoint = sets.hardest_checkpoint(ts.hardest)
            # the path alone stays the same when the selecting run is trained again
            wanted["selected_by"] = str(checkpoint)
            wanted["selected_by_sha256"] = sets.checkpoint_sha256(checkpoint)
    if (folder / "manifest.json").is_file():
        recorded = folder / "spec.json"
        built = json.loads(recorded.read_text()) if recorded.is_file() else None
        if (ts.hardest is not None and isinstance(built, dict) and "selected_by_sha256" not in built
                and {**built, "selected_by_sha256": wanted["selected_by_sha256"]} == wanted
                and checkpoint.stat().st_mtime <= recorded.stat().st_mtime):
            # selected before selections recorded the checkpoint's digest, by a checkpoint
            # written before the selection and untouched since: these weights; record them
            built = wanted
            recorded.write_text(json.dumps(wanted, indent=2))
        if built != wanted:
            raise ConfigError(f"test set {name!r} in {folder} was built from {built}, the experiment now says "
                              f"{wanted}: delete the folder (and the evaluations on it) to rebuild it")
        return folder / "images", folder / "labels"
    if folder.exists():  # a build that did not finish (no manifest yet): start it again
        shutil.rmtree(folder)
    if ts.shift is not None:
        from selseg.api.testsets import make_shifted_testset

        images, labels = sets[ts.source]
        make_shifted_testset(out=folder, images=images, labels=labels, corruptions=tuple(ts.shift.corruptions),
                             severities=tuple(ts.shift.severities), copies=ts.shift.copies, seed=ts.shift.seed,
                             resize=sets.resize, ood_id=ts.ood_id, ignore_id=ts.ignore_id, progress=sets.progress,
                             class_table=spec.in_dist.get("class_table"))  # None: the source manifest's
    elif ts.hardest is not None:
        from selseg.api.hardest import select_hardest

        images, labels = sets[ts.source]
        select_hardest(sets.hardest_checkpoint(ts.hardest), images=images, labels=labels, count=ts.hardest.count,
                       out=folder / "selection.json", by=ts.hardest.by, ood_id=ts.ood_id, ignore_id=ts.ignore_id,
                       resize=sets.resize, copy_to=folder, label_map=ts.hardest.label_map, progress=sets.progress)
    else:
        if ts.dataset is None and "root" not in spec.in_dist:
            raise ConfigError(f"test set {name!r} is built from in_dist.root, which the experiment does not set")
        from selseg.data.formats import labelled_dataset
        from selseg.data.object_sources import object_source
        from selseg.evaluation.ood_testset import make_ood_testset

        if ts.dataset is not None:
            frames = labelled_dataset(ts.dataset.format, ts.dataset.root, ts.split, ts.dataset.class_table)
        else:
            frames = labelled_dataset(spec.in_dist.get("format", "segnet"), spec.in_dist["root"], ts.split,
                                      spec.in_dist.get("class_table"))
        if ts.part is not None:
            frames = frames.part(ts.part)
        frames.scan()
        objects = object_source(ts.coco, ts.shapes, seed=ts.seed) if list(ts.objects) != [0, 0] else None
        make_ood_testset(frames, objects, folder, ts.seed, tuple(ts.objects), tuple(ts.height), ts.ood_id, ts.ignore_id,
                         in_dist_fraction=ts.in_dist_pastes, feather=ts.feather)
    (folder / "spec.json").write_text(json.dumps(wanted, indent=2))
    return folder / "images", folder / "labels"


class TestSets:
    """The experiment's test sets by name, each built when first asked for (a ``hardest``
    set needs its row trained first)."""

    def __init__(self, spec: ExperimentSpec, out: Path, schedule: str | None,
                 progress: ProgressCallback | None = None) -> None:
        self.spec, self.out, self.schedule, self.progress = spec, out, schedule, progress
        self.resize = evaluation_size(spec, schedule)
        self._built: dict[str, tuple[Path, Path]] = {}
        self._checksums: dict[str, str] = {}
        self._digests: dict[Path, str] = {}

    def __getitem__(self, name: str) -> tuple[Path, Path]:
        if name not in self._built:
            self._built[name] = build_test_set(self.spec, name, self.spec.test_sets[name], self.out, self)
        return self._built[name]

    def paths(self, name: str) -> tuple[Path, Path]:
        """Where test set ``name``'s images and labels are (or will be, once built)."""
        ts = self.spec.test_sets[name]
        if ts.images is not None:
            return Path(ts.images), Path(ts.labels)
        return self.out / "test_sets" / name / "images", self.out / "test_sets" / name / "labels"

    def is_built(self, name: str) -> bool:
        """Whether test set ``name`` is there to read (given, or built under ``OUT/test_sets``)."""
        return self.spec.test_sets[name].images is not None or (self.paths(name)[0].parent / "manifest.json").is_file()

    def checksum(self, name: str) -> str:
        """The listing checksum an evaluation on the built test set ``name`` records (read
        from its folders as they are: a set whose selecting run is gone still has one)."""
        if name not in self._checksums:
            self._checksums[name] = test_set_checksum(*self.paths(name))
        return self._checksums[name]

    def checkpoint_sha256(self, checkpoint: Path) -> str:
        if checkpoint not in self._digests:
            self._digests[checkpoint] = file_sha256(checkpoint)
        return self._digests[checkpoint]

    def hardest_checkpoint(self, hardest) -> Path:
        row = next(r for r in self.spec.rows if r.name == hardest.row)
        run = next(r for r in row_runs(self.spec, row, self.schedule) if r.seed == hardest.seed)
        if not run.folder.is_finished():
            raise ConfigError(f"a test set selects the frames row {row.name!r} seed {hardest.seed} segments worst, and "
                              f"that run ({run.path}) has not finished: run that row first")
        return final_checkpoint(run, load_config(run.folder.config_path))


def evaluation_size(spec: ExperimentSpec, schedule: str | None) -> tuple[int, int] | None:
    """(H, W) the experiment evaluates at under ``schedule`` (its own ``resize`` wins)."""
    sched = spec.schedules.get(schedule) if schedule else None
    size = sched.resize if sched is not None and sched.resize is not None else spec.resize
    return tuple(size) if size else None


def stale_settings(recorded: dict, expected: dict) -> list[str]:
    """The settings of ``expected`` whose recorded values differ, as ``key: old -> new``."""
    return [f"{key}: {recorded.get(key)!r} -> {value!r}" for key, value in expected.items() if recorded.get(key) != value]


def _calibration_to_use(spec, task, checkpoint, path: Path, images, labels, resize, reevaluate: bool,
                        progress, tta=None) -> tuple[bool, Calibration]:
    """The task's calibration (made anew when missing, stale or asked for); returns whether
    the test evaluation must be redone because the thresholds changed."""
    val_ts = spec.test_sets[task.calibrate]

    def make() -> Calibration:
        return calibrate(checkpoint, images=images, labels=labels, ood_id=val_ts.ood_id, ignore_id=val_ts.ignore_id,
                         resize=resize, out=path, label_map=task.label_map, progress=progress, overwrite=True,
                         tta_scales=tta[0] if tta else None, tta_flip=bool(tta and tta[1]))

    if reevaluate or not path.is_file():
        return True, make()
    recorded = Calibration.read(path)
    stale = stale_settings(recorded.settings(), {"resize": list(resize) if resize else None,
                                                 "validation_images": str(images), "tta": tta_record(tta)})
    if stale:
        print(f"selseg experiment: {path} is stale ({'; '.join(stale)}): recalibrating")
        return True, make()
    if not recorded.has_validation_numbers() or not recorded.has_classwise():
        # written before calibrations kept the validation numbers or the classwise scorers:
        # recalibrate; the test evaluation is kept when the thresholds come out the same
        fresh = make()
        changed = fresh.thresholds() != recorded.thresholds()
        print(f"selseg experiment: {path} gained its validation numbers and classwise scorers"
              + ("; its thresholds or scorers changed: re-evaluating" if changed else ""))
        return changed, fresh
    return False, recorded


def evaluate_run(spec: ExperimentSpec, run: RowRun, test_sets: TestSets, reevaluate: bool = False,
                 examples: int = 0, schedule: str | None = None, progress: ProgressCallback | None = None,
                 tasks: list[str] | None = None) -> dict[str, Path]:
    """Calibrates on each task's validation set (only ``tasks``, when given) and evaluates on
    its test set; returns {task: metrics.json}. A schedule's ``resize`` / ``component_sizes``
    replace the experiment's."""
    if run.members:  # an ensemble: its members' final checkpoints, one network (a tta row: its one run's)
        run_cfg = load_config(run.members[0].folder.config_path)
        checkpoint = [str(final_checkpoint(m, load_config(m.folder.config_path))) for m in run.members]
        checkpoint = checkpoint if len(checkpoint) > 1 else checkpoint[0]
    else:
        run_cfg = load_config(run.folder.config_path)
        checkpoint = final_checkpoint(run, run_cfg)
    sched = spec.schedules.get(schedule) if schedule else None
    component_sizes = tuple(sched.component_sizes if sched is not None and sched.component_sizes is not None
                            else spec.component_sizes)
    resize = evaluation_size(spec, schedule)
    table = format_class_table(run_cfg.data.in_dist.format, run_cfg.data.in_dist.class_table).name
    out = {}
    drop_restored(run.path)  # (train_run did, unless the run was trained before they were restored)
    for task_name, task in spec.tasks.items():
        if tasks is not None and task_name not in tasks:
            continue
        folder = run.path / "eval" / task_name
        folder.mkdir(parents=True, exist_ok=True)
        calibration, metrics = folder / "calibration.json", folder / "metrics.json"
        test_ts = spec.test_sets[task.test]
        images, labels = test_sets[task.test]
        redo, _ = _calibration_to_use(spec, task, checkpoint, calibration, *test_sets[task.calibrate], resize,
                                      reevaluate, progress, run.tta)
        if not redo and metrics.is_file():  # an evaluation made under other settings is redone, not reused
            recorded = EvaluationResult.read(metrics).settings()
            expected = {"score": run.row.score, "resize": list(resize) if resize else None, "images": str(images),
                        "calibration": str(calibration), "bootstrap": spec.bootstrap if spec.bootstrap else None,
                        "tta": tta_record(run.tta)}
            if recorded["listing_sha256"] is not None:  # a test set rebuilt since (another selection)
                expected["listing_sha256"] = test_sets.checksum(task.test)
            if task.group_by is not None:
                expected["group_by"] = task.group_by
            if task.kind == "ood" and recorded["component_sizes"] is not None:
                expected["component_sizes"] = list(component_sizes)
            stale = stale_settings(recorded, expected)
            if stale:
                print(f"selseg experiment: {metrics} is stale ({'; '.join(stale)}): re-evaluating")
                redo = True
        if redo and metrics.is_file():  # gone until redone: a crash in between cannot leave a stale one
            metrics.unlink()
        if redo or not metrics.is_file():
            evaluate_checkpoint(checkpoint, images=images, labels=labels, out=folder, ood_id=test_ts.ood_id, overwrite=True,
                                ignore_id=test_ts.ignore_id, resize=resize, score=run.row.score,
                                class_table=task.label_map.split(":")[1] if task.label_map else table,
                                label_map=task.label_map,
                                calibration=calibration, bootstrap=spec.bootstrap,
                                examples=examples if task.kind == "ood" else 0, component_sizes=component_sizes,
                                group_by=task.group_by, tta_scales=run.tta[0] if run.tta else None,
                                tta_flip=bool(run.tta and run.tta[1]), progress=progress)
        out[task_name] = metrics
    return out


def drop_restored_of_other_builds(spec: ExperimentSpec, test_sets: TestSets, runs: list[RowRun], log=print) -> list[Path]:
    """Removes the restored evaluations made on another build of their test set than the one
    here (another listing: e.g. a hardest selection made again by a retrained row), with a line
    to ``log`` each: their numbers are not comparable with the evaluations on this build. A
    test set not built yet is not built for this. Returns the task folders emptied."""
    dropped = []
    for run in runs:
        for task_name, task in spec.tasks.items():
            folder = run.path / "eval" / task_name
            if not is_restored(folder) or not test_sets.is_built(task.test):
                continue
            recorded = EvaluationResult.read(folder / "metrics.json").manifest.get("listing_sha256")
            if recorded is not None and recorded != test_sets.checksum(task.test):
                drop_restored_task(folder)
                log(f"selseg experiment: restored {run.row.name} seed {run.seed} {task_name} left out: it was "
                    f"evaluated on another build of test set {task.test!r} than the one in {test_sets.paths(task.test)[0]} "
                    f"(their image or label files differ in name or size); its numbers would not compare")
                dropped.append(folder)
    return dropped


def check_selection(spec: ExperimentSpec, schedule: str | None = None, rows: list[str] | None = None,
                    tasks: list[str] | None = None) -> str | None:
    """Refuses a schedule, row or task the experiment does not have (before anything is
    written); returns the schedule to use (the file's first when none is named)."""
    if schedule is not None and schedule not in spec.schedules:
        raise ConfigError(f"schedule {schedule!r} is not one of {sorted(spec.schedules)}")
    unknown = sorted(set(rows or ()) - {r.name for r in spec.rows})
    if unknown:
        raise ConfigError(f"no rows named {unknown}; the experiment has {[r.name for r in spec.rows]}")
    unknown = sorted(set(tasks or ()) - set(spec.tasks))
    if unknown:
        raise ConfigError(f"no tasks named {unknown}; the experiment has {list(spec.tasks)}")
    return schedule or (next(iter(spec.schedules)) if spec.schedules else None)


def run_experiment(spec: ExperimentSpec, schedule: str | None = None, rows: list[str] | None = None,
                   train: bool = True, reevaluate: bool = False, examples: int = 0, log=print,
                   progress: ProgressCallback | None = None, seeds: list[int] | None = None,
                   tasks: list[str] | None = None, evaluate: bool = True) -> Path:
    """Every (selected) row: train, evaluate; then the summary of every row that has results.
    ``seeds``: only the runs of these seeds (of rows that list them; a row without any of them
    runs nothing, and none at all is an error). ``tasks``: evaluate only these tasks (the
    others' cells stay empty until evaluated). ``evaluate=False`` (which needs ``train=False``):
    neither train nor evaluate, only summarise what is evaluated already (e.g. to publish it
    without starting a run's missing tasks)."""
    from selseg.experiment.summary import write_summary

    if not evaluate and (train or reevaluate or examples or tasks):
        raise ConfigError("evaluate=False summarises only: pass train=False, and no reevaluate, examples or tasks")
    schedule = check_selection(spec, schedule, rows, tasks)
    out = output_folder(spec, schedule)
    out.mkdir(parents=True, exist_ok=True)
    test_sets = TestSets(spec, out, schedule, progress)
    # a scores_of row is run by running the row it scores; an ensemble row's members are that row's runs
    wanted = {trained_row(spec, n) for n in rows or ()}
    selected = [(row, run) for row in spec.rows if row.config and (not rows or row.name in wanted)
                for run in row_runs(spec, row, schedule) if seeds is None or run.seed in seeds]
    if seeds is not None and not selected:
        raise ConfigError(f"no selected row has a run of seeds {sorted(seeds)}")
    leader = is_global_zero()
    spawns = {run.path: _spawns_ranks(run) for _, run in selected}
    # Under DDP Lightning re-runs this command for every other rank, which then trains the same
    # runs in step with rank 0: so every run is trained first, and rank 0 alone evaluates after
    # (a rank waiting in a collective while rank 0 evaluated would time out).
    distributed = not leader or any(spawns.values())

    def evaluate_one(row, run) -> None:
        start = time.time()
        # the example figures of a row come from its first seed
        evaluate_run(spec, run, test_sets, reevaluate, examples if run.seed == row.seeds[0] else 0, schedule, progress,
                     tasks)
        log(f"selseg experiment: {row.name} seed {run.seed} evaluated ({time.time() - start:.0f} s)")

    for row, run in selected:
        if not leader and not spawns[run.path]:
            continue  # a one-process run is rank 0's alone
        if train:
            train_run(run, log if leader else (lambda *a: None))
        elif run.folder.is_finished():
            run.folder.check_config(load_config(row.config, run.overrides))
        if evaluate and not distributed and run.folder.is_finished():
            evaluate_one(row, run)
    if not leader:
        return out / "summary.md"
    if distributed and evaluate:
        for row, run in selected:
            if run.folder.is_finished():
                evaluate_one(row, run)
    if evaluate:
        for row in spec.rows:  # the ensembles and tta rows, once their members are trained (no training of their own)
            viewed = row.ensemble_of or row.tta_of
            named = {row.name, viewed} | {r.name for r in spec.rows if r.scores_of == row.name}
            if not viewed or (rows and not named & set(rows)):
                continue
            for run in row_runs(spec, row, schedule):
                if seeds is not None and not set(seeds) & {m.seed for m in run.members}:
                    continue
                if not run.is_ready():
                    waiting = [m.seed for m in run.members if not m.folder.is_finished()]
                    log(f"selseg experiment: {'ensemble' if row.ensemble_of else 'tta row'} {row.name} waits for "
                        f"{viewed} seeds {waiting}")
                    continue
                start = time.time()
                evaluate_run(spec, run, test_sets, reevaluate, 0, schedule, progress, tasks)
                what = (f"ensemble of {row.ensemble_of} seeds {list(row.seeds)}" if row.ensemble_of
                        else f"{row.tta_of} seed {run.seed}") + (f", TTA {tta_label(tta_record(run.tta))}" if run.tta else "")
                log(f"selseg experiment: {row.name} ({what}) evaluated ({time.time() - start:.0f} s)")
    drop_restored_of_other_builds(spec, test_sets, [run for r in spec.rows if r.config for run in row_runs(spec, r, schedule)],
                                  log)
    summary = write_summary(spec, out, {r.name: row_runs(spec, r, schedule) for r in spec.rows}, log)
    (out / "experiment.json").write_text(json.dumps({"schedule": schedule, "rows": [r.name for r in spec.rows]}, indent=2))
    return summary


def restore(spec: ExperimentSpec, published: Path, schedule: str | None = None, log=print) -> list[Path]:
    """The inverse of :func:`publish`: puts the evaluations published in ``published``
    (``ROW/seedS/TASK.json`` and its calibration) back into the run folders of the schedule's
    output folder, so that a summary written after the run folders were lost (a fresh clone, a
    cleaned disk) still shows those rows while new rows are added. Only runs that hold no
    training are filled (a run trained here is never overwritten by published numbers), and
    each restored task gets a ``restored-from`` mark: if the run is trained later, its
    evaluation is redone, never taken from the published files. A run whose published
    evaluations record another config than the row's (the row was changed since) is left out,
    with a line to ``log`` naming the keys. Returns the files written."""
    if not published.is_dir():
        raise ConfigError(f"{published} is not a folder of published results (see selseg experiment --publish)")
    schedule = check_selection(spec, schedule)
    resize = evaluation_size(spec, schedule)
    summary = read_json(published / "summary.json") if (published / "summary.json").is_file() else {}
    written = []
    for row in spec.rows:
        if not row.config and not row.ensemble_of and not row.tta_of:
            continue
        for run in row_runs(spec, row, schedule):
            source = published / row.name / run.path.name
            if not source.is_dir() or run.folder.config_path.is_file():
                continue
            # each published evaluation read once: its config for the comparison, its settings
            results = {task: EvaluationResult.read(source / f"{task}.json") for task in spec.tasks  # refuses a
                       if (source / f"{task}.json").is_file()}                                      # non-evaluation
            differing = _published_config_differences(results, source, run)
            if differing:
                log(f"selseg experiment: not restored: {row.name} seed {run.seed} ({source}) was trained with "
                    f"another config than the row's: {differing}")
                continue
            for task, result in results.items():
                metrics = source / f"{task}.json"
                folder = run.path / "eval" / task
                if (folder / "metrics.json").is_file():
                    continue
                recorded = result.settings()
                if recorded.get("resize") != (list(resize) if resize else None):
                    raise ConfigError(f"{metrics} was evaluated at resize {recorded.get('resize')}, the experiment's "
                                      f"schedule {schedule!r} evaluates at {list(resize) if resize else None}")
                folder.mkdir(parents=True, exist_ok=True)
                # the mark first: an interrupted restore never leaves published numbers unmarked
                (folder / RESTORED_MARK).write_text(json.dumps({"from": str(metrics),
                                                                "wall_time_s": _published_wall_time(summary, row, run)}))
                calibration = source / f"{task}.calibration.json"
                if calibration.is_file():
                    written.append(Path(shutil.copy2(calibration, folder / "calibration.json")))
                written.append(Path(shutil.copy2(metrics, folder / "metrics.json")))
    return written


def _published_config_differences(results: dict[str, EvaluationResult], source: Path, run: RowRun) -> list[str]:
    """Where the training config that the published evaluations of ``run`` (by task, read
    from ``source``) record differs from the row's (every task's evaluation of one run records
    the same training config)."""
    cfg = None
    differing: set[str] = set()
    for task, result in results.items():
        metrics = source / f"{task}.json"
        saved = result.manifest.get("config")
        if not isinstance(saved, dict):
            raise ConfigError(f"{metrics}: its manifest records no training config")
        trained = run.members[0] if run.members else run  # an ensemble's evaluations record its first member's
        cfg = cfg if cfg is not None else load_config(trained.row.config, trained.overrides)
        differing |= set(config_differences(saved, cfg, str(metrics)))
    return sorted(differing)


def _published_wall_time(summary: dict, row: RowSpec, run: RowRun) -> float | None:
    """The run's training time as the published summary gives it (any task's entry of the row)."""
    for table in summary.values():
        entry = table.get(row.name) if isinstance(table, dict) else None
        if isinstance(entry, dict) and run.seed in entry.get("seeds", []):
            walls = entry.get("wall_time_s") or []
            index = entry["seeds"].index(run.seed)
            if index < len(walls) and walls[index] is not None:
                return walls[index]
    return None


def publish(spec: ExperimentSpec, out: Path, target: Path, schedule: str | None = None) -> list[Path]:
    """Copies the summary (``summary.md``, ``summary.json``, the coverage plots) and every
    evaluated run's ``eval/TASK/metrics.json`` (as ``ROW/seedS/TASK.json``, compact JSON: the
    same content in about half the bytes) with its ``calibration.json`` (as
    ``ROW/seedS/TASK.calibration.json``: thresholds and validation-set numbers, without the
    classwise scorers' per-class counts) into
    ``target``, e.g. a docs folder to commit. The example figures stay in the run folders (about 4 MB a row)."""
    target.mkdir(parents=True, exist_ok=True)
    written = []
    for name in ("summary.md", "summary.json", *sorted(p.name for p in out.glob("coverage_*.png"))):
        if (out / name).is_file():
            written.append(Path(shutil.copy2(out / name, target / name)))
    for row in spec.rows:
        if not row.config and not row.ensemble_of and not row.tta_of:
            continue
        for run in row_runs(spec, row, schedule):
            for task in spec.tasks:
                folder = run.path / "eval" / task
                if not (folder / "metrics.json").is_file():
                    continue
                dest = target / row.name / run.path.name  # seedS, or an ensemble's "ensemble"
                dest.mkdir(parents=True, exist_ok=True)
                metrics = json.loads((folder / "metrics.json").read_text())
                (dest / f"{task}.json").write_text(json.dumps(metrics, separators=(",", ":")))
                written.append(dest / f"{task}.json")
                if (folder / "calibration.json").is_file():  # thresholds and validation-set numbers
                    cal = json.loads((folder / "calibration.json").read_text())
                    for entry in cal.get("scorers", {}).values():
                        entry.pop("class_counts", None)  # the classwise CDFs: K x 4096 counts, for evaluating only
                    written.append(dest / f"{task}.calibration.json")
                    written[-1].write_text(json.dumps(cal, indent=2))
    return written
