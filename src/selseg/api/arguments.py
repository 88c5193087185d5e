"""Checks of the Python API's arguments; their errors name the argument, not a command-line flag."""

from __future__ import annotations

from selseg.evaluation.scores import SCORERS


class ArgumentError(ValueError):
    """An argument of a selseg API function is invalid; the message names it."""


def check_scorer(score: str, name: str = "score") -> str:
    if score not in SCORERS:
        raise ArgumentError(f"{name}={score!r} is not a scorer; known: {sorted(SCORERS)}")
    return score


def check_resize(resize, name: str = "resize") -> tuple[int, int] | None:
    if resize is None:
        return None
    size = tuple(int(v) for v in resize)
    if len(size) != 2 or min(size) < 1:
        raise ArgumentError(f"{name}={list(resize)} must be two positive sizes (H, W)")
    return size


def check_positive(value: int, name: str) -> int:
    if int(value) < 1:
        raise ArgumentError(f"{name}={value} must be >= 1")
    return int(value)
