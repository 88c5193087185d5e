"""Checks of the Python API's arguments; their errors name the argument, not a command-line flag."""

from __future__ import annotations

import math
from numbers import Integral, Real

from selseg.evaluation.classwise import CLASSWISE_BASES, is_classwise
from selseg.errors import ArgumentError  # noqa: F401  (raised here, and re-exported)
from selseg.evaluation.scores import ALL_SCORERS, SCORERS
from selseg.limits import MAX_PIXELS, max_pixels  # noqa: F401  (re-exported)


def check_scorer(score: str, name: str = "score", classwise: bool = False, native: bool = True) -> str:
    """``score`` if it names a scorer (with ``classwise``, also ``NAME_classwise`` of a scorer
    that has a classwise form: the calibration ranks it within each predicted class; with
    ``native``, also the ``*_native`` scorers of a class-mapped network)."""
    known = ALL_SCORERS if native else SCORERS
    if score in known or (classwise and is_classwise(score)):
        return score
    more = f", or NAME_classwise for NAME in {list(CLASSWISE_BASES)}" if classwise else ""
    raise ArgumentError(f"{name}={score!r} is not a scorer{'' if native else ' here'}; known: {sorted(known)}{more}")


def _is_real(value) -> bool:
    """A finite number (int, float, numpy scalar), not a bool."""
    return (isinstance(value, Real) and not isinstance(value, bool)
            and (isinstance(value, Integral) or math.isfinite(value)))


def _is_whole(value) -> bool:
    return _is_real(value) and value % 1 == 0


def _integer(value, name: str, what: str) -> int:
    """``value`` as an int: an int, or a float without a fractional part (never a bool)."""
    if not _is_whole(value):
        raise ArgumentError(f"{name}={value!r} must be {what}")
    return int(value)


def check_frame_size(height: int, width: int, name: str) -> None:
    """Refuses a frame larger than :func:`max_pixels` before any work: a network's activations
    grow with the pixels (tens of GB above it), and a typo (20000 for 2000) would otherwise
    fill the machine's memory before failing."""
    limit = max_pixels()
    if height * width > limit:
        raise ArgumentError(f"{name}={height}x{width} is {height * width / 1e6:.1f} MPixel, above the "
                            f"{limit / 1e6:.1f} MPixel a network is run at (its activations would need tens of GB); "
                            "set SELSEG_MAX_PIXELS (pixels) to go past it")


def check_resize(resize, name: str = "resize") -> tuple[int, int] | None:
    if resize is None:
        return None
    what = "two positive sizes (H, W)"
    try:
        size = tuple(resize)
    except TypeError:
        raise ArgumentError(f"{name}={resize!r} must be {what}") from None
    if len(size) != 2 or not all(_is_whole(v) and v >= 1 for v in size):
        raise ArgumentError(f"{name}={list(size)} must be {what}")
    check_frame_size(int(size[0]), int(size[1]), name)
    return tuple(int(v) for v in size)


def check_positive(value: int, name: str) -> int:
    if _integer(value, name, "an integer >= 1") < 1:
        raise ArgumentError(f"{name}={value} must be >= 1")
    return int(value)


def check_non_negative(value: int, name: str) -> int:
    if _integer(value, name, "an integer >= 0") < 0:
        raise ArgumentError(f"{name}={value} must be >= 0")
    return int(value)


def check_non_negative_real(value: float, name: str) -> float:
    if not _is_real(value) or not value >= 0:
        raise ArgumentError(f"{name}={value!r} must be a number >= 0")
    return float(value)


def check_positive_real(value: float, name: str) -> float:
    if not _is_real(value) or not value > 0:
        raise ArgumentError(f"{name}={value!r} must be a number > 0")
    return float(value)


def check_fraction(value: float, name: str, *, zero: bool = True, one: bool = True) -> float:
    """A number in [0, 1]; ``zero`` / ``one`` False exclude that end."""
    interval = f"{'[' if zero else '('}0, 1{']' if one else ')'}"
    ok = _is_real(value) and (0 <= value if zero else 0 < value) and (value <= 1 if one else value < 1)
    if not ok:
        raise ArgumentError(f"{name}={value!r} must be in {interval}")
    return float(value)


def check_label_ids(ood_id: int, ignore_id: int, num_classes: int | None = None, ood_only: bool = False) -> None:
    """Label values of OoD and void pixels: distinct, in a label PNG's 0-255 and, with the
    classes (``num_classes``; ``ood_only``: labels carry 0 for in-distribution alone) known,
    above the class ids, so no class is read as OoD or void."""
    for name, value in (("ood_id", ood_id), ("ignore_id", ignore_id)):
        if not 0 <= _integer(value, name, "an integer label value in 0-255") <= 255:
            raise ArgumentError(f"{name}={value} must be a label value in 0-255")
    if ood_id == ignore_id:
        raise ArgumentError(f"ood_id={ood_id} and ignore_id={ignore_id} must differ")
    if num_classes is not None:
        top = 0 if ood_only else num_classes - 1
        for name, value in (("ood_id", ood_id), ("ignore_id", ignore_id)):
            if value <= top:
                what = "0 (in-distribution)" if ood_only else f"the class ids 0-{top}"
                raise ArgumentError(f"{name}={value} must be above {what}")
