"""Files written so that a kill at any moment leaves either the old file or the new one: a
temporary file beside the target, fsync, rename over it, fsync of the folder."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

TMP_MARK = ".tmp-"


@contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """Yields a temporary path beside ``path`` for a writer that wants a file name (an ONNX
    exporter, a video encoder); when the block ends without an error the file is synced and
    moved over ``path``, durably; on an error it is removed and ``path`` left as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}{TMP_MARK}{os.getpid()}")
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> Path:
    """Calls ``write(file)`` on a temporary file, then moves it over ``path``, durably."""
    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        write(f)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda f: f.write(text.encode()))


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def read_json(path: str | Path, what: str = "JSON file"):
    """The parsed JSON of ``path``; a binary file, text that is not UTF-8 or invalid JSON is an
    :class:`~selseg.errors.InputFileError` naming the file (not a UnicodeDecodeError)."""
    from selseg.errors import InputFileError

    path = Path(path)
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise InputFileError(f"{path}: binary data, not a {what}") from None
    except json.JSONDecodeError as err:
        raise InputFileError(f"{path}: not a valid {what} ({err})") from None
