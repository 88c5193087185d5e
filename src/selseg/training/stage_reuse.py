"""A stage trained once, used by several runs: ``stages.NAME.weights_from`` names another run's
finished checkpoint of that stage, whose weights are loaded instead of training the stage again
(e.g. rows that differ only in their stage-2 objective share their stage 1). Refused unless the
two runs agree on everything that stage's weights depend on."""

from __future__ import annotations

from pathlib import Path

from selseg.config import ConfigError, with_schema_defaults
from selseg.model.checkpoint import checkpoint_meta, read_checkpoint

# what a stage's weights depend on besides the stages before it and the stage itself
_SHARED = ("seed", "model", "data", "augmentation", "loss")
# stage keys that change when and how often the stage is looked at, not its weights
_BOOKKEEPING = ("weights_from", "val_every_n_steps", "checkpoint_every_n_steps")


def _differences(a, b, prefix: str) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b)):
            out += _differences(a.get(key), b.get(key), f"{prefix}.{key}")
        return out
    return [] if a == b else [f"{prefix}: {b!r} there, {a!r} here"]


def _stage_settings(stage: dict) -> dict:
    return {k: v for k, v in stage.items() if k not in _BOOKKEEPING}


def check_reusable(config: dict, stage_name: str, path: str | Path) -> None:
    """Raises ConfigError unless ``path`` is a final checkpoint of stage ``stage_name`` written by
    a run whose settings (seed, model, data, augmentation, loss, and every stage up to this one)
    equal ``config``'s (the resolved config as a dict). The message names each key that differs."""
    meta = checkpoint_meta(read_checkpoint(path), path)
    if meta.stage != stage_name:
        raise ConfigError(f"stages.{stage_name}.weights_from={path}: it is a checkpoint of stage {meta.stage!r}")
    # keys added to the schema since that run was written take their defaults there
    theirs, ours = with_schema_defaults(meta.config, str(path)), config
    differences = []
    for key in _SHARED:
        differences += _differences(ours.get(key), theirs.get(key), key)
    names = list(ours["stages"])
    for name in names[:names.index(stage_name) + 1]:
        their_stage = (theirs.get("stages") or {}).get(name)
        if their_stage is None:
            differences.append(f"stages.{name}: missing there")
            continue
        differences += _differences(_stage_settings(ours["stages"][name]), _stage_settings(their_stage),
                                    f"stages.{name}")
    if differences:
        raise ConfigError(f"stages.{stage_name}.weights_from={path}: that run was trained otherwise, so its "
                          f"weights are not this run's stage {stage_name!r}: " + "; ".join(differences[:8]))
