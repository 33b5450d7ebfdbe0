"""Atomic writes: whole files or nothing, links and devices kept, clear errors."""

from __future__ import annotations

import os
import stat

import pytest

from karel_lang.errors import KarelError
from karel_lang.fileio import atomic_write_bytes, atomic_write_text


def test_a_write_replaces_the_whole_file_and_keeps_its_mode(tmp_path) -> None:
    path = tmp_path / "a.txt"
    path.write_text("old")
    path.chmod(0o640)
    atomic_write_text(path, "new")
    assert path.read_text() == "new" and stat.S_IMODE(path.stat().st_mode) == 0o640
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]  # no temporary file left


def test_a_link_stays_a_link_and_its_file_gets_the_text(tmp_path) -> None:
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    atomic_write_text(link, "new")
    assert link.is_symlink() and real.read_text() == "new"


def test_folders_are_made_only_when_asked(tmp_path) -> None:
    nested = tmp_path / "a" / "b" / "c.txt"
    with pytest.raises(KarelError, match=r"folder .* does not exist"):
        atomic_write_text(nested, "x", parents=False)
    assert not (tmp_path / "a").exists()
    atomic_write_text(nested, "x")
    assert nested.read_text() == "x"


def test_devices_are_written_through_not_replaced() -> None:
    atomic_write_bytes(os.devnull, b"discarded")
    assert not os.path.isfile(os.devnull)
    with pytest.raises(KarelError, match="/dev/full: cannot write: No space left on device"):
        atomic_write_bytes("/dev/full", b"x" * 10)
    assert not os.path.isfile("/dev/full")


def test_a_folder_is_not_a_file(tmp_path) -> None:
    with pytest.raises(KarelError, match="is a folder"):
        atomic_write_text(tmp_path, "x")
