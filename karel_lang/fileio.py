"""Atomic file writes: a file is either its old content or its complete new content, never half."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

from karel_lang.errors import KarelError

__all__ = ["atomic_write_bytes", "atomic_write_json", "atomic_write_text"]


def _mode_for(target: Path) -> int:
    """The existing file's permissions, or the usual ones for a new file (mkstemp's are 0600)."""
    try:
        return target.stat().st_mode & 0o777
    except OSError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask


def _write_in_place(target: Path, data: bytes) -> None:
    """Write into a path that is not a regular file (a device such as /dev/stdout, a pipe):
    renaming over it would replace the device, so it is opened and written as it is."""
    try:
        with open(target, "wb") as handle:
            handle.write(data)
            handle.flush()
    except OSError as error:
        raise KarelError(f"{target}: cannot write: {error.strerror}") from None


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, *, parents: bool = True) -> None:
    """Write `data` to a temporary file beside `path`, fsync it, then rename it over `path`.

    `parents=True` creates missing folders (a run's own output folder); `parents=False` is for
    a file the user named, whose folder must already exist. Raises KarelError (naming the file)
    when the folder or the file cannot be written.
    """
    target = Path(path)
    if target.is_dir():
        raise KarelError(f"{target}: is a folder; give a file name")
    if target.is_symlink():
        # Renaming over a link would replace the link (as root even /dev/stdout): write to
        # the file it names instead, atomically when that is an ordinary file.
        real = Path(os.path.realpath(target))
        if not real.is_file() or real.parts[:2] == ("/", "proc"):
            _write_in_place(target, data)
            return
        target = real
    if target.exists() and not target.is_file():
        _write_in_place(target, data)
        return
    if not parents and not target.parent.is_dir():
        raise KarelError(f"{target}: cannot write: folder {target.parent} does not exist")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as error:
        raise KarelError(f"{target}: cannot write: {error.strerror}") from None
    try:
        os.fchmod(fd, _mode_for(target))
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except BaseException as error:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(error, OSError):
            raise KarelError(f"{target}: cannot write: {error.strerror}") from None
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str, *, parents: bool = True) -> None:
    atomic_write_bytes(path, text.encode("utf-8"), parents=parents)


def atomic_write_json(path: str | os.PathLike[str], value: Any, *, parents: bool = True) -> None:
    atomic_write_text(path, json.dumps(value, indent=2) + "\n", parents=parents)
