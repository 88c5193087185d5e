import pytest

from selseg.config import ConfigError, load_config

MINIMAL = """
data: {in_dist: {root: /x}, ood: {root: /y}}
stages:
  s1: {losses: {ce: 1.0}, trainable: [encoder, seg_decoder]}
"""


def write(tmp_path, text, name="c.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_unknown_key_names_key_and_file(tmp_path):
    path = write(tmp_path, MINIMAL + "trainer: {max_epoch: 3}\n")
    with pytest.raises(ConfigError, match=r"c.yaml: invalid config key 'trainer.max_epoch'"):
        load_config(path)


def test_wrong_type(tmp_path):
    with pytest.raises(ConfigError, match=r"'data.batch_size'.*could not be converted"):
        load_config(write(tmp_path, MINIMAL), ["data.batch_size=eight"])


def test_stage_losses_replace_not_merge(tmp_path):
    cfg = load_config(write(tmp_path, MINIMAL + "  s2: {losses: {bce: 1.0}, trainable: [ood_decoder]}\n"))
    assert dict(cfg.stages.s1.losses) == {"ce": 1.0} and dict(cfg.stages.s2.losses) == {"bce": 1.0}
    assert list(cfg.stages) == ["s1", "s2"]


def test_base_chain_and_overrides(tmp_path):
    write(tmp_path, MINIMAL + "seed: 3\nname: parent\n", "base.yaml")
    child = write(tmp_path, "_base_: base.yaml\nname: child\n", "child.yaml")
    cfg = load_config(child, ["seed=7"])
    assert cfg.name == "child" and cfg.seed == 7 and cfg.run_dir == "runs/child"


@pytest.mark.parametrize("override, message", [
    ("stages.s1.losses.focal=1.0", "losses must be terms of"),
    ("stages.s1.trainable=[decoder]", "trainable must be a non-empty subset"),
    ("data.crop_size=[500,500]", "exceeds data.resize"),
    ("augmentation.name=mosaic", "augmentation.name"),
    ("augmentation.hue_value_method=mean", "hue_value_method must be 'shift' or 'chroma_gamma'"),
    ("data.batch_size=1", "batch_size must be >= 2"),
    ("loss.rejection_ratio=1.5", "rejection_ratio"),
])
def test_semantic_errors(tmp_path, override, message):
    with pytest.raises(ConfigError, match=message):
        load_config(write(tmp_path, MINIMAL), [override])


def test_missing_roots_and_stages(tmp_path):
    with pytest.raises(ConfigError, match="data.in_dist.root must be set"):
        load_config(write(tmp_path, "stages: {s: {losses: {ce: 1}}}\n"))
    with pytest.raises(ConfigError, match="stages"):
        load_config(write(tmp_path, "data: {in_dist: {root: /x}, ood: {root: /y}}\n"))
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="key=value"):
        load_config(write(tmp_path, MINIMAL), ["seed"])


def test_shipped_configs_load():
    from tests.training.test_shipped_configs import CONFIGS

    assert len(CONFIGS) >= 8
    for path in CONFIGS:
        # a fine-tuning config names its start network (model.init_checkpoint) when it is used
        cfg = load_config(path, ["data.in_dist.root=/x", "data.ood.root=/y", "model.init_checkpoint=/z.ckpt"])
        assert cfg.stages


def test_base_list_merges_in_order(tmp_path):
    (tmp_path / "a.yaml").write_text("seed: 1\nloss: {temperature: 0.5}\n")
    (tmp_path / "b.yaml").write_text("seed: 2\n")
    (tmp_path / "c.yaml").write_text("_base_: [a.yaml, b.yaml]\nname: c\n")
    cfg = load_config(tmp_path / "c.yaml", ["data.in_dist.root=/x", "data.ood.root=/y", "stages.s.losses.ce=1"])
    assert (cfg.seed, cfg.loss.temperature, cfg.name) == (2, 0.5, "c")


def test_no_ood_part_needs_no_paste_augmentation():
    with pytest.raises(ConfigError, match="augmentation.name=none"):
        load_config(None, ["data.in_dist.root=/x", "data.ood.root=/y", "stages.s.losses.ce=1", "data.ood.part=none"])
