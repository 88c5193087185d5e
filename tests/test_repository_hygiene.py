"""The house kept tidy as it grows (issue 50): no source file over 600 lines, and no path of one
machine (its run folders, its temporary folders) in what the repository ships."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
MACHINE_PATH = re.compile(r"(?<![\w.~$/-])/(?:work|tmp|home|root|Users)/[\w.-]")
MAX_LINES = 600


def _tracked() -> list[Path]:
    try:
        listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [ROOT / line for line in listed.splitlines() if line]


def test_no_source_file_is_over_600_lines():
    long = {str(p.relative_to(ROOT)): n for p in (ROOT / "src").rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}


def test_no_machine_path_is_in_the_repository():
    """Run folders and temporary folders are named relative to the repository (``runs/...``) or
    as placeholders (``ARCHIVE/``, ``TMP/``); tests may name example paths for what they check."""
    found = []
    for path in _tracked():
        if path.is_relative_to(ROOT / "tests") or not path.is_file():
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue  # binary: images, checkpoints
        found += [f"{path.relative_to(ROOT)}: {m.group(0)}" for m in MACHINE_PATH.finditer(text)]
    assert found == []


def test_the_machine_path_pattern_finds_what_it_should():
    assert MACHINE_PATH.search("tar -x -C /work/run25") and MACHINE_PATH.search('"/tmp/arch-1/x"')
    assert not MACHINE_PATH.search("runs/experiments/x") and not MACHINE_PATH.search("../shared/data/camvid")
