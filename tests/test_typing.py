"""The packages type-check: mypy with the project's configuration (pyproject.toml)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_mypy_finds_no_errors(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(ROOT)  # the configuration names the packages relative to the root
    api = pytest.importorskip("mypy.api", reason="mypy comes with the dev extra")
    # A fresh cache: a stale one left by an older checkout cannot hide an error.
    stdout, stderr, status = api.run(
        ["--config-file", str(ROOT / "pyproject.toml"), "--cache-dir", str(tmp_path / "cache")]
    )
    assert status == 0, stdout + stderr
