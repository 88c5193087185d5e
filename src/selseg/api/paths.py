"""Checks of the paths a command is given, made before it does any work: an input exists and is
what it must be (a file, a folder, a file that is not empty), an output can be written (a
folder, or a file in a folder that can be made and written to) and does not lie inside an
input. Errors name the argument, as the other checks of :mod:`selseg.api.arguments` do."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from selseg.errors import ArgumentError


def _nearest_existing(path: Path) -> Path:
    for parent in (path, *path.parents):
        if parent.exists():
            return parent
    return Path(".")


def _check_writable_folder(folder: Path, name: str, given) -> None:
    """Creating (and removing) a file in ``folder`` is the only test that also holds on
    read-only mounts, network file systems and for root, where permission bits lie."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".selseg-probe-", dir=folder)
    except OSError as err:
        raise ArgumentError(f"{name}={given}: cannot write in {folder} ({err.strerror.lower()})") from None
    os.close(fd)
    os.unlink(probe)


def check_output_folder(path, name: str = "out") -> Path:
    """``path`` is a folder, or can be made as one, and can be written in; nothing is made."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ArgumentError(f"{name}={path} is a file; give a folder")
    base = _nearest_existing(p)
    if not base.is_dir():
        raise ArgumentError(f"{name}={path}: {base} is a file, so no folder can be made under it")
    _check_writable_folder(base, name, path)
    return p


def check_output_file(path, name: str = "out") -> Path:
    """``path`` names a file (not a folder) whose folder exists or can be made, and can be
    written in; nothing is made."""
    p = Path(path)
    if p.is_dir():
        raise ArgumentError(f"{name}={path} is a folder; give a file name")
    base = _nearest_existing(p.parent)
    if not base.is_dir():
        raise ArgumentError(f"{name}={path}: {base} is a file, so no folder can be made under it")
    _check_writable_folder(base, name, path)
    return p


def check_input_file(path, name: str, what: str = "file") -> Path:
    """``path`` is a readable, non-empty file (``what`` says what it should be, for the message)."""
    p = Path(path)
    if not p.exists():
        raise ArgumentError(f"{name}={path} does not exist")
    if p.is_dir():
        raise ArgumentError(f"{name}={path} is a folder, not a {what}")
    if not os.access(p, os.R_OK):
        raise ArgumentError(f"{name}={path} cannot be read")
    if p.stat().st_size == 0:
        raise ArgumentError(f"{name}={path} is empty, not a {what}")
    return p


def check_input_folder(path, name: str) -> Path:
    p = Path(path)
    if not p.exists():
        raise ArgumentError(f"{name}={path} does not exist")
    if not p.is_dir():
        raise ArgumentError(f"{name}={path} is a file, not a folder")
    return p


def check_outside_inputs(out, inputs, name: str = "out") -> None:
    """Refuses an output folder inside (or equal to) an input folder: the next run would read
    its own outputs as inputs."""
    o = Path(out).resolve()
    for given in inputs:
        i = Path(given).resolve()
        if i.is_dir() and (o == i or i in o.parents):
            raise ArgumentError(f"{name}={out} lies inside the input folder {given}: a later run would read the "
                                "outputs as inputs; write them elsewhere")


def check_not_an_input(outputs, inputs, name: str = "out") -> None:
    """Refuses an output file that is one of the input files (the checkpoint a command reads, a
    frame): writing it would destroy the input, even with ``overwrite``."""
    given = {Path(i).resolve(): i for i in inputs if Path(i).exists()}
    for out in outputs:
        o = Path(out).resolve()
        if o in given:
            raise ArgumentError(f"{name}={out} is the input {given[o]}: writing it would destroy the input; "
                                "choose another output")


def check_fresh_output_folder(path, name: str = "out", *, overwrite: bool = False, what: str = "a test set",
                              inputs=()) -> Path:
    """An output folder that is empty or absent; one that holds files is refused unless
    ``overwrite`` (then :func:`clear_output_folder` empties it when the work starts), so that
    evaluations made on what it held never silently describe other files. One that is or holds
    one of ``inputs`` is refused even with ``overwrite``: emptying it would delete the input."""
    p = check_output_folder(path, name)
    o = p.resolve()
    for given in inputs:
        if given is None or not Path(given).exists():
            continue
        i = Path(given).resolve()
        if i == o or o in i.parents:
            raise ArgumentError(f"{name}={path} holds the input {given}: replacing what it holds would delete the "
                                "input; choose another folder")
    if p.is_dir() and any(p.iterdir()) and not overwrite:
        held = "its manifest.json and " if (p / "manifest.json").is_file() else ""
        raise ArgumentError(f"{name}={path} already holds {held}{sum(1 for _ in p.iterdir())} entries ({what}?): "
                            "pass overwrite (--overwrite) to replace them, or choose another folder")
    return p


def clear_output_folder(path) -> None:
    """Removes what ``path`` holds (the folder itself stays)."""
    import shutil

    p = Path(path)
    if p.is_dir():
        for entry in p.iterdir():
            shutil.rmtree(entry) if entry.is_dir() and not entry.is_symlink() else entry.unlink()


def earlier_results(folder, patterns: tuple[str, ...]) -> list[Path]:
    """The files (or folders) directly in ``folder`` that match one of ``patterns`` (globs): what
    an earlier run of a writer left there, in the order of ``patterns``."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found: dict[Path, None] = {}
    for pattern in patterns:  # in the order of the patterns: the writer's main file first
        found.update(dict.fromkeys(sorted(folder.glob(pattern))))
    return list(found)


def refuse_earlier_result(found: list[Path], name: str = "out", *, overwrite: bool = False,
                          what: str | None = "an earlier result") -> list[Path]:
    """Refuses ``found`` (an earlier result of the writer) in one line unless ``overwrite``
    ("OUT holds WHAT", or "OUT exists" where ``what`` is None); returns it, for
    :func:`remove_results` to remove once the new result is ready to be written, so that the new
    replaces the old whole and never mixes with it."""
    if found and not overwrite:
        many = len(found) > 1
        more = f" and {len(found) - 1} more of its files" if many else ""
        verb = ("exist" if many else "exists") if what is None else f"{'hold' if many else 'holds'} {what}"
        raise ArgumentError(f"{name}: {found[0]}{more} {verb}; pass overwrite (--overwrite) to replace it, or "
                            "choose another output")
    return found


def remove_results(found: list[Path]) -> None:
    """Removes the files (and folders) of an earlier result."""
    import shutil

    for p in found:
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        elif p.exists() or p.is_symlink():
            p.unlink()
