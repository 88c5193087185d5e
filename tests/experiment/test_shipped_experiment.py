"""The shipped experiment file: under every schedule, every trained row's run config loads and
carries the schedule's settings and step factor."""

from __future__ import annotations

import pytest

from selseg.config import load_config
from selseg.experiment.run import row_runs
from selseg.experiment.spec import load_experiment

SPEC = load_experiment("experiments/camvid_table1.yaml")


@pytest.fixture(scope="module")
def plain():
    """Every trained row's config without a schedule: the steps each schedule scales (loaded
    once for all schedules, not at collection)."""
    return {r.name: load_config(r.config, r.set) for r in SPEC.rows if r.config}


@pytest.mark.parametrize("schedule", list(SPEC.schedules))
def test_every_row_config_loads_under_every_schedule(schedule, plain):
    sched = SPEC.schedules[schedule]
    for row in SPEC.rows:
        if not row.config:
            continue
        for run in row_runs(SPEC, row, schedule)[:1]:  # the seeds differ in seed and run_dir only
            cfg = load_config(row.config, run.overrides)
            assert cfg.seed == run.seed and cfg.run_dir == str(run.path)
            for name, stage in cfg.stages.items():
                assert stage.max_steps == max(1, round(plain[row.name].stages[name].max_steps * sched.step_factor))


def test_the_long_imagenet_schedule_is_the_recipe_docs_performance_measured():
    run = row_runs(SPEC, next(r for r in SPEC.rows if r.name == "baseline"), "cpu-imagenet-long")[0]
    cfg = load_config("configs/camvid/baseline.yaml", run.overrides)
    assert (cfg.model.backbone, cfg.model.pretrained, cfg.model.output_stride) == ("tf_efficientnet_lite0", True, 8)
    assert tuple(cfg.data.resize) == (360, 480) and tuple(cfg.data.random_scale) == (0.5, 1.5)
    assert cfg.stages.stage1.lr == 2e-3 and cfg.stages.stage1.max_steps == 1200
    assert tuple(cfg.data.crop_size) == (128, 128) and cfg.data.batch_size == 8
    assert tuple(SPEC.schedules["cpu-imagenet-long"].resize) == (360, 480)
