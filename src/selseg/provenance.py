"""Where a result came from: the code's git commit, the command line, and the machine (a
latency figure holds on the CPU that measured it, not on another)."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path


def git_commit() -> str | None:
    """HEAD of the git checkout selseg runs from, or None outside one."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).parent)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def command_line() -> str:
    return " ".join(sys.argv)


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; elsewhere the platform's processor string)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine(threads: int | None = None) -> dict:
    """The machine a timing ran on: CPU model, the cores this process may use, and the threads
    the timed code was given (when known)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 0
    return {"cpu": cpu_model(), "cores": cores, "threads": threads}


def describe_machine(m: dict) -> str:
    return f"{m['cpu']}, {m['cores']} cores" + (f", {m['threads']} threads" if m.get("threads") else "")
