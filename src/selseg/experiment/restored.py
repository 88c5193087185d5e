"""Published evaluations put back into run folders (``selseg experiment --restore``): the
``restored-from`` mark each such task folder gets, and what the runner and the summary do with
it. A restored evaluation belongs to an earlier training of its run, never to one the run holds."""

from __future__ import annotations

import json
from pathlib import Path

from selseg.config import ConfigError

RESTORED_MARK = "restored-from"


def read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"{path}: not valid JSON ({err})") from None


def is_restored(task_folder: Path) -> bool:
    """Whether a run's ``eval/TASK`` folder holds published numbers put back by :func:`selseg.experiment.run.restore`."""
    return (task_folder / RESTORED_MARK).is_file()


def drop_restored(run_path: Path) -> None:
    """Removes every restored evaluation of a run (its metrics, calibration and mark): they
    belong to an earlier training, never to the one this run holds or is about to."""
    for mark in sorted(run_path.glob(f"eval/*/{RESTORED_MARK}")):
        drop_restored_task(mark.parent)


def drop_restored_task(task_folder: Path) -> None:
    """Removes one restored evaluation (``eval/TASK``: its metrics, calibration and mark; the
    mark last, so that an interrupted removal never leaves published numbers unmarked)."""
    for name in ("metrics.json", "calibration.json", RESTORED_MARK):
        (task_folder / name).unlink(missing_ok=True)


def restored_wall_time(run_path: Path) -> float | None:
    """The training time a restored run's published summary recorded (its run folder holds none)."""
    for mark in sorted(run_path.glob(f"eval/*/{RESTORED_MARK}")):
        wall = (read_json(mark) or {}).get("wall_time_s")
        if wall is not None:
            return wall
    return None
