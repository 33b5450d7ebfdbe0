"""Where a result came from: the code's git commit, package versions and the machine."""

from __future__ import annotations

import datetime
import os
import platform
import socket
import subprocess
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["file_commit", "git_commit", "now", "provenance"]

_PACKAGES = ("karel-prl", "numpy", "numba", "torch", "gymnasium", "stable-baselines3")
_ROOT = Path(__file__).resolve().parent.parent.parent


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(
            ["git", "-C", str(_ROOT), *args], capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@cache
def git_commit() -> dict[str, Any]:
    """The checkout's commit and whether tracked files differ from it (None outside git)."""
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {"git_commit": commit, "git_dirty": None if status is None else bool(status)}


def file_commit(path: str | Path) -> dict[str, Any]:
    """The commit that last changed a file, and its date (for imported results)."""
    line = _git("log", "-1", "--format=%H %cI", "--", str(path))
    if not line:
        return {"git_commit": None, "committed": None}
    commit, date = line.split(" ", 1)
    return {"git_commit": commit, "committed": date}


@cache
def _versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def provenance(started: str, wall_time: float, backend: str) -> dict[str, Any]:
    """The provenance block of a cell run on this machine."""
    return {
        **git_commit(),
        "packages": _versions(),
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "pid": os.getpid(),
        "backend": backend,
        "started": started,
        "finished": now(),
        "wall_time": wall_time,
    }
