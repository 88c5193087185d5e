"""``selseg --help``, ``selseg CMD --help`` and argument errors answer without importing torch or
Lightning (the time they take is measured in docs/performance.md, not here)."""

import subprocess
import sys

import pytest

PROBE = """
import sys
from selseg.cli.main import build_parser, main
try:
    main(sys.argv[1:])
except SystemExit as exit:
    code = exit.code
heavy = sorted(m for m in ("torch", "lightning", "torchvision", "timm", "omegaconf", "numpy") if m in sys.modules)
print("HEAVY", ",".join(heavy), "CODE", code)
"""


def _commands() -> list[str]:
    from selseg.cli.main import build_parser

    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    return sorted(sub.choices)


@pytest.mark.parametrize("argv", [["--help"], *[[c, "--help"] for c in _commands()], ["evaluate"], ["nope"]])
def test_help_and_argument_errors_import_no_heavy_library(argv):
    done = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, timeout=120)
    line = next(x for x in done.stdout.splitlines() if x.startswith("HEAVY"))
    heavy, code = line.split(" CODE ")
    assert heavy.removeprefix("HEAVY").strip() == "", f"{argv} imported {heavy}"
    assert code == ("0" if "--help" in argv else "2")
