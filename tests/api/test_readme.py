"""The first Python example of docs/api.md (the README links to it), run as it is written
there, on the data it generates."""

import re
from pathlib import Path

import pytest

README = Path(__file__).parents[2] / "docs" / "api.md"


def python_blocks(section: str) -> list[str]:
    text = README.read_text()
    body = text[text.index(f"## {section}"):]
    body = body[:body.index("\n## ", 3)]
    return re.findall(r"```python\n(.*?)```", body, flags=re.S)


@pytest.mark.slow
def test_the_readme_example_trains_evaluates_and_predicts(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    example = python_blocks("A first example")[0]
    assert "selseg.train(" in example and "selseg.evaluate_checkpoint(" in example and "selseg.predict(" in example
    exec(compile(example, str(README), "exec"), {})
    printed = capsys.readouterr().out
    ap, miou, at60 = map(float, re.search(r"OoD AP ([\d.]+), mIoU ([\d.]+), mIoU@60% ([\d.]+)", printed).groups())
    assert 0 < ap <= 1 and 0 < miou <= 1 and 0 < at60 <= 1
    from selseg.evaluation.result import EvaluationResult

    result = EvaluationResult.read(tmp_path / "runs/api/eval")
    assert result.miou == pytest.approx(miou, abs=5e-4) and result.calibrated is not None
    rejected = sorted((tmp_path / "runs/api/pred").glob("*_rejected.png"))
    assert len(rejected) == 8 == len(list((tmp_path / "runs/api/test-ood/images").iterdir()))


def test_the_second_readme_block_runs(tmp_path, monkeypatch):
    """The network block, with the checkpoint path of the first example replaced by a fresh one."""
    import torch

    from selseg.model.checkpoint import load_checkpoint

    block = python_blocks("A first example")[1]
    legacy = Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt"
    code = block.replace('"runs/api/checkpoints/stage2.ckpt"', repr(str(legacy)))
    assert code != block
    scope = {}
    exec(compile(code, str(README), "exec"), scope)
    assert scope["out"]["seg_logits"].shape == (2, 11, 128, 128) and scope["loss"].ndim == 0
    assert isinstance(scope["network"], torch.nn.Module) and scope["meta"].class_table.name == "synthetic_streets"
    assert load_checkpoint(legacy)[1].version == 1
