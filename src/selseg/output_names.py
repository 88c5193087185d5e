"""Names that become part of an output path, checked so that what a command writes stays
under the folder the user named.

A name taken from an option (the SMIYC ``--method``), from an input file (a frame's, a
benchmark suite's, an experiment row's, a test set's or a task's name) or from a bag's topic
becomes a folder or file name under an output folder. Every writer that joins such a name
passes it through :func:`check_name` (one path component) or :func:`confined_path` (a
relative path of several components, such as a frame's folder and name), so that ``..``, an
absolute path, a NUL, a path separator where one component is expected, or an empty name is
an :class:`~selseg.errors.ArgumentError` naming the option, raised before any work.
"""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath, PureWindowsPath

from selseg.errors import ArgumentError

_SEPARATORS = ("/", "\\")


def _problem(name: str) -> str | None:
    if not isinstance(name, str):
        return f"is a {type(name).__name__}, not a name"
    if not name.strip():
        return "is empty"
    if "\0" in name:
        return "holds a NUL character"
    if PurePosixPath(name).is_absolute() or PureWindowsPath(name).is_absolute() or PureWindowsPath(name).drive:
        return "is an absolute path"
    parts = name.replace("\\", "/").split("/")
    if any(part in (".", "..") for part in parts):
        return "climbs out of its folder ('.' or '..')"
    return None


def check_name(name: str, option: str) -> str:
    """``name`` as one component of an output path (a folder or file name); an
    :class:`ArgumentError` naming ``option`` when it is empty, absolute, ``.`` / ``..``, holds
    a NUL or a path separator."""
    problem = _problem(name)
    if problem is None and any(s in name for s in _SEPARATORS):
        problem = "holds a path separator (one folder or file name is expected)"
    if problem is not None:
        raise ArgumentError(f"{option}={name!r} {problem}: it names a folder or file under the output folder")
    return name


def check_relative(name: str, option: str) -> str:
    """``name`` as a relative path of one or more components under an output folder; an
    :class:`ArgumentError` naming ``option`` when it is empty, absolute, holds ``..`` or a NUL."""
    problem = _problem(name)
    if problem is not None:
        raise ArgumentError(f"{option}={name!r} {problem}: it names a path under the output folder")
    return name


def confined_path(root: str | Path, relative: str | Path, option: str) -> Path:
    """``root / relative`` for a ``relative`` path of one or more components that must stay
    under ``root`` (a frame's name with its sub-folder, say); an :class:`ArgumentError` naming
    ``option`` when ``relative`` is empty, absolute, holds ``..`` or a NUL, or when a symbolic
    link already inside ``root`` leads the result out of it."""
    relative = check_relative(str(relative), option)
    root = Path(root)
    path = root.joinpath(*relative.replace("\\", "/").split("/"))
    real_root = Path(os.path.realpath(root))
    real = Path(os.path.realpath(path))
    if real != real_root and real_root not in real.parents:
        raise ArgumentError(f"{option}={relative!r}: {path} leads out of {root} (a symbolic link inside it "
                            f"points to {real})")
    return path
