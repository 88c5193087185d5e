"""The scripts of ``experiments/`` as modules, for their tests."""

import importlib.util
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).parents[2]
# a small trained network of the synthetic class table (tests/fixtures/legacy_v1)
CHECKPOINT = ROOT / "tests" / "fixtures" / "legacy_v1" / "stage2.ckpt"


def load_script(name: str) -> ModuleType:
    """``experiments/NAME.py``, imported afresh (its module state is not shared between tests)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "experiments" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
