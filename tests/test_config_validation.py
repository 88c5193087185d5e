"""One validation of every number of the config schema, before a run folder is claimed: each bad
value a one-line ConfigError naming the key and where it came from; malformed ``--set`` values
too; valid extremes accepted. A property test throws random values at random numeric keys."""

from __future__ import annotations

import dataclasses
import re
import typing
from importlib import resources
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from selseg.config import ConfigError, ExperimentConfig, load_config
from tests.fakedata import tiny_overrides, write_ood_folder, write_segnet_tree

DEMO = Path(str(resources.files("selseg") / "configs" / "demo.yaml"))
ROOTS = ["data.in_dist.root=/x", "data.ood.root=/y"]

# (override, the key the error must name) for every numeric key of the schema
BAD = [
    ("seed=-1", "seed"), ("seed=4294967296", "seed"),
    ("data.in_dist.weight=0", "data.in_dist.weight"), ("data.in_dist.weight=nan", "data.in_dist.weight"),
    ("data.in_dist.resize=[0,10]", "data.in_dist.resize"), ("data.in_dist.resize=[20,20]", "data.in_dist.resize"),
    ("data.ood.holdout_fraction=0", "data.ood.holdout_fraction"), ("data.ood.holdout_fraction=1", "data.ood.holdout_fraction"),
    ("data.ood.scale=[0,1]", "data.ood.scale"), ("data.ood.scale=[0.6,0.5]", "data.ood.scale"),
    ("data.ood.scale=[0.5,1.5]", "data.ood.scale"),
    ("data.resize=[0,0]", "data.resize"), ("data.resize=[-5,100]", "data.resize"), ("data.resize=[64,64]", "data.resize"),
    ("data.crop_size=[0,96]", "data.crop_size"), ("data.crop_size=[96,[96]]", "data.crop_size"),
    ("data.random_scale=[0,1]", "data.random_scale"), ("data.random_scale=[1.5,0.5]", "data.random_scale"),
    ("data.random_scale=[0.5]", "data.random_scale"),
    ("data.batch_size=1", "data.batch_size"), ("data.val_batch_size=0", "data.val_batch_size"),
    ("data.num_workers=-1", "data.num_workers"),
    ("augmentation.probability=1.5", "augmentation.probability"),
    ("augmentation.max_crops=0", "augmentation.max_crops"),
    ("augmentation.crop_area=[0,0.5]", "augmentation.crop_area"), ("augmentation.crop_area=[0.5,0.2]", "augmentation.crop_area"),
    ("augmentation.crop_aspect=[0,2]", "augmentation.crop_aspect"), ("augmentation.crop_aspect=[2,1]", "augmentation.crop_aspect"),
    ("augmentation.crop_aspect=[1,inf]", "augmentation.crop_aspect"),
    ("augmentation.ood_background_probability=-0.1", "augmentation.ood_background_probability"),
    ("augmentation.same_dataset_probability=2", "augmentation.same_dataset_probability"),
    ("augmentation.blend_sigma=[-1,1]", "augmentation.blend_sigma"), ("augmentation.blend_sigma=[3,1]", "augmentation.blend_sigma"),
    ("augmentation.jitter=[0.2,1.5,0.2,0.05]", "augmentation.jitter"), ("augmentation.jitter=[0.2,0.2,0.2,0.7]", "augmentation.jitter"),
    ("augmentation.jitter=[-0.1,0.2,0.2,0.05]", "augmentation.jitter"),
    ("augmentation.border_band=[0.5,0.5]", "augmentation.border_band"), ("augmentation.border_band=[0,1.2]", "augmentation.border_band"),
    ("model.output_stride=4", "model.output_stride"), ("model.decoder_channels=0", "model.decoder_channels"),
    ("model.ood_hidden=[256,0,256]", "model.ood_hidden"), ("model.projection_hidden=[-1,256]", "model.projection_hidden"),
    ("model.projection_dim=0", "model.projection_dim"),
    ("model.input_mean=[0.5,nan,0.5]", "model.input_mean"), ("model.input_std=[0.5,0,0.5]", "model.input_std"),
    ("model.input_std=[0.5,-1,0.5]", "model.input_std"),
    ("loss.temperature=0", "loss.temperature"), ("loss.temperature=-0.1", "loss.temperature"),
    ("loss.temperature=nan", "loss.temperature"), ("loss.temperature=inf", "loss.temperature"),
    ("loss.rejection_ratio=1", "loss.rejection_ratio"), ("loss.rejection_ratio=-0.1", "loss.rejection_ratio"),
    ("loss.max_vectors=1", "loss.max_vectors"),
    ("stages.stage1.max_steps=0", "stages.stage1.max_steps"), ("stages.stage1.lr=0", "stages.stage1.lr"),
    ("stages.stage1.lr=inf", "stages.stage1.lr"), ("stages.stage1.encoder_lr_factor=-1", "stages.stage1.encoder_lr_factor"),
    ("stages.stage2.weight_decay=-1e-4", "stages.stage2.weight_decay"),
    ("stages.stage1.val_every_n_steps=0", "stages.stage1.val_every_n_steps"),
    ("stages.stage2.checkpoint_every_n_steps=0", "stages.stage2.checkpoint_every_n_steps"),
    ("stages.stage1.losses.ce=-1", "stages.stage1.losses"), ("stages.stage1.losses.ce=nan", "stages.stage1.losses"),
    ("stages.stage2.corruption.probability=1.5", "stages.stage2.corruption.probability"),
    ("stages.stage2.corruption.severities=[0,5]", "stages.stage2.corruption.severities"),
    ("trainer.log_every_n_steps=0", "trainer.log_every_n_steps"),
    ("trainer.num_nodes=0", "trainer.num_nodes"),
    ("trainer.progress_every_n_steps=0", "trainer.progress_every_n_steps"),
    ("trainer.progress_every_s=0", "trainer.progress_every_s"), ("trainer.progress_every_s=-1", "trainer.progress_every_s"),
    ("trainer.devices=0", "trainer.devices"), ("trainer.devices=[]", "trainer.devices"),
    ("trainer.devices=many", "trainer.devices"),
    ("trainer.limit_val_batches=1.5", "trainer.limit_val_batches"), ("trainer.limit_val_batches=-2", "trainer.limit_val_batches"),
    ("evaluation.pasted_ood_seed=-1", "evaluation.pasted_ood_seed"),
    ("evaluation.num_examples=0", "evaluation.num_examples"), ("evaluation.batch_size=0", "evaluation.batch_size"),
]

# values at the ends of the ranges: accepted
EDGES = ["data.resize=[96,96]", "data.resize=null", "data.in_dist.resize=[96,200]", "data.crop_size=[1,1]",
         "data.random_scale=[1,1]", "data.random_scale=[1e-3,10]", "data.random_scale=null",
         "data.ood.scale=[1,1]", "data.ood.holdout_fraction=0.999", "data.batch_size=2", "data.val_batch_size=1",
         "data.num_workers=0", "augmentation.probability=0", "augmentation.crop_area=[1,1]",
         "augmentation.crop_aspect=[0.01,0.01]", "augmentation.blend_sigma=[0,0]", "augmentation.jitter=[0,1,1,0.5]",
         "augmentation.border_band=[0,1]", "model.output_stride=16", "model.ood_hidden=[1,1,1]",
         "model.decoder_channels=1",
         "model.input_mean=[0,0,0]", "model.input_std=[1e-6,1,1]", "loss.temperature=1e-9", "loss.rejection_ratio=0",
         "loss.rejection_ratio=0.999", "loss.max_vectors=2", "loss.max_vectors=null", "stages.stage1.lr=1e-12",
         "stages.stage1.encoder_lr_factor=0", "stages.stage1.weight_decay=0", "stages.stage1.val_every_n_steps=null",
         "stages.stage1.losses.ce=0", "stages.stage2.corruption.probability=1",
         "stages.stage2.corruption.severities=[5,5]", "trainer.devices=-1", "trainer.devices=auto", "trainer.devices=[0,1]",
         "trainer.limit_val_batches=0", "trainer.limit_val_batches=5", "trainer.progress_every_n_steps=1",
         "trainer.progress_every_s=1e-3", "seed=0", "seed=4294967295",
         "evaluation.num_examples=1"]


def _numeric_keys(cls=ExperimentConfig, prefix: str = "") -> list[str]:
    """Every int / float field of the schema (plain, optional, tuples of them, Any), as dotted
    keys; stages and loss weights as the demo names them."""
    keys = []
    for f in dataclasses.fields(cls):
        t = typing.get_type_hints(cls)[f.name]
        key = f"{prefix}{f.name}"
        args = [a for a in typing.get_args(t) if a is not type(None)]
        if dataclasses.is_dataclass(t):
            keys += _numeric_keys(t, key + ".")
        elif f.name == "stages":
            for stage in ("stage1", "stage2"):
                keys += _numeric_keys(typing.get_args(t)[1], f"{key}.{stage}.")
        elif f.name == "losses":
            keys += [f"{key}.ce", f"{key}.bce"]
        elif t in (int, float, typing.Any) or any(a in (int, float) for a in args) or \
                any(a in (int, float) for x in [t, *args] for a in typing.get_args(x)):
            keys.append(key)
    return keys


NUMERIC_KEYS = _numeric_keys()


def _names_key(message: str, key: str) -> bool:
    return key in message or (".losses." in key and key.rsplit(".", 1)[0] in message)


def test_every_numeric_key_has_a_bad_value_case():
    def field(key: str) -> str:  # any stage's field, the loss weights as one
        return re.sub(r"\.losses\..*$", ".losses", re.sub(r"^stages\.[^.]+\.", "stages.*.", key))

    assert len(NUMERIC_KEYS) > 40
    assert {field(k) for k in NUMERIC_KEYS} - {field(key) for _, key in BAD} == set()


@pytest.mark.parametrize("override, key", BAD, ids=[o for o, _ in BAD])
def test_bad_number_names_key_and_override(override, key):
    with pytest.raises(ConfigError) as err:
        load_config(DEMO, [*ROOTS, override])
    message = str(err.value)
    assert "\n" not in message and key in message and message.startswith(f"override {override!r}: ")


def test_bad_value_in_a_file_names_the_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(f"_base_: {DEMO}\nloss: {{temperature: -1}}\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: loss.temperature must be > 0, got -1.0$"):
        load_config(path, ROOTS)
    path.write_text(f"_base_: {DEMO}\ndata: {{crop_size: [200, 200], extra_in_dist: [{{root: /z, resize: [100, 300]}}]}}\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: data.crop_size \[200, 200\] exceeds data.extra_in_dist\[0\].resize"):
        load_config(path, ROOTS)


def test_relation_blames_the_override_that_set_either_key():
    with pytest.raises(ConfigError, match=r"^override 'data.resize=\[50,50\]': data.crop_size \[96, 96\] exceeds data.resize"):
        load_config(DEMO, [*ROOTS, "data.resize=[50,50]"])
    with pytest.raises(ConfigError, match=r"^override 'data.crop_size=\[90,200\]': data.crop_size .* exceeds data.resize"):
        load_config(DEMO, [*ROOTS, "data.resize=[100,100]", "data.crop_size=[90,200]"])


@pytest.mark.parametrize("override", EDGES)
def test_values_at_the_ends_of_the_ranges_load(override):
    load_config(DEMO, [*ROOTS, override])


@pytest.mark.parametrize("override", [
    "data.crop_size=[1,2", "data.crop_size={a", "x=a: b: c", "seed=[]]", "seed=*alias", "seed=%directive",
    "seed=@x", "seed=!!python/object:os.system", "seed=${", "seed=${nowhere}", "name=${oc.env:SELSEG_NO_SUCH_VARIABLE}",
    "data.extra_in_dist.0.root=/z", "data.crop_size=[1]", "data=5", "stages.stage1=5", "=5", "seed=\ttab",
    "loss.temperature=\"0.1\nline\"",
])
def test_malformed_overrides_are_one_line_config_errors(override):
    with pytest.raises(ConfigError) as err:
        load_config(DEMO, [*ROOTS, override])
    assert "\n" not in str(err.value) and str(err.value).startswith(f"override {override!r}")


def test_every_shipped_config_and_the_demo_still_load():
    from tests.training.test_shipped_configs import CONFIGS

    bases = sorted((Path(__file__).parents[1] / "configs").rglob("base.yaml"))
    for path in [*CONFIGS, *bases]:
        assert load_config(path, [*ROOTS, "stages.extra.losses.ce=1", "model.init_checkpoint=/z.ckpt"]).stages, path
    assert DEMO in CONFIGS


# --- the property: any value at any numeric key loads or is a one-line ConfigError naming it

_numbers = st.one_of(st.integers(-3, 3), st.integers(), st.integers(-10**30, 10**30),
                     st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0, 0.0, -0.0, 1, 1.0, 0.5, 1e-300]))
_leaf = st.one_of(_numbers.map(repr), st.sampled_from(["null", "true", "nan", "-inf", ".inf", "''", "[]", "{}", "~"]),
                  st.text(max_size=12))
_value = st.one_of(_leaf, st.lists(st.one_of(_numbers.map(repr), st.lists(_numbers.map(repr), max_size=2).map(
    lambda xs: f"[{','.join(xs)}]")), max_size=5).map(lambda xs: f"[{','.join(xs)}]"))


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tiny")
    return tiny_overrides(tmp, write_segnet_tree(tmp / "id"), write_ood_folder(tmp / "ood"))


@settings(max_examples=80, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(items=st.lists(st.tuples(st.sampled_from(NUMERIC_KEYS), _value), min_size=1, max_size=3))
def test_random_values_load_or_name_the_key(tiny_data, items):
    overrides = [f"{key}={value}" for key, value in items]
    try:
        load_config(DEMO, [*tiny_data, *overrides])
    except ConfigError as err:
        message = str(err)
        assert "\n" not in message
        assert any(_names_key(message, key) for key, _ in items), message


@pytest.mark.parametrize("base", ["5", "[5]", "{a: 1}"])
def test_base_must_name_files(tmp_path, base):
    (tmp_path / "c.yaml").write_text(f"_base_: {base}\n")
    with pytest.raises(ConfigError, match=r"c.yaml: _base_ must be a file name or a list of them"):
        load_config(tmp_path / "c.yaml")


@pytest.mark.parametrize("override, key, listed", [
    ("trainer.precision=bogus", "trainer.precision", "'bf16-mixed'"),
    ("trainer.accelerator=quantum", "trainer.accelerator", "'gpu'"),
    ("model.backbone=notabackbone", "model.backbone", "timm.list_models()"),
])
def test_values_a_dependency_would_reject_are_refused_with_the_valid_ones(override, key, listed):
    with pytest.raises(ConfigError) as err:
        load_config(DEMO, [*ROOTS, override])
    message = str(err.value)
    assert "\n" not in message and key in message and listed in message
