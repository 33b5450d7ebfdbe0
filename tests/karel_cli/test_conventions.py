"""Conventions every command shares: exit statuses, --version, usage errors, fmt --check/--write."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from karel_cli import main
from karel_cli.status import EXIT_BAD_INPUT, EXIT_CHECK_FAILED, EXIT_OK

BAD = "DEF run m( WHILE c( frontIsClear c) w( w) m)\n"


def test_the_same_bad_program_gives_the_same_status_everywhere(tmp_path: Path, capsys) -> None:
    program = tmp_path / "bad.karel"
    program.write_text(BAD)
    world = tmp_path / "w.kworld"
    assert main(["world", "random", "-o", str(world), "--seed", "0"]) == EXIT_OK
    capsys.readouterr()
    for argv in (
        ["parse", str(program)],
        ["fmt", str(program)],
        ["run", str(program), "--world", str(world)],
        ["eval", str(program), "--task", "Maze"],
        ["tokens", str(program), "--vocab", "hprl"],
    ):
        assert main(argv) == EXIT_BAD_INPUT, argv
        printed = capsys.readouterr()
        assert f"{program}:1:40: expected one of" in printed.out + printed.err, argv


def test_version_and_module_entry_point() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "karel_cli", "--version"], capture_output=True, text=True
    )
    assert done.returncode == 0 and done.stdout.startswith("karel ")


def test_unknown_flags_get_the_subcommands_usage(capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["eval", "p.karel", "--task", "Maze", "--bogus"])
    assert stop.value.code == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith("usage: karel eval") and "unrecognized arguments: --bogus" in err


def test_fmt_check_and_write_over_many_files(tmp_path: Path, capsys) -> None:
    messy = tmp_path / "messy.karel"
    messy.write_text("DEF   run m( move\n turnLeft m)")
    tidy = tmp_path / "tidy.karel"
    assert main(["fmt", str(messy)]) == EXIT_OK
    tidy.write_text(capsys.readouterr().out)
    assert main(["fmt", "--check", str(messy), str(tidy)]) == EXIT_CHECK_FAILED
    assert capsys.readouterr().out == f"would reformat {messy}\n"
    assert main(["fmt", "--check", str(tidy)]) == EXIT_OK
    assert main(["fmt", "--write", str(messy), str(tidy)]) == EXIT_OK
    assert capsys.readouterr().out == f"reformatted {messy}\n"
    assert messy.read_text() == tidy.read_text()
    assert main(["fmt", "--check", str(messy), str(tidy)]) == EXIT_OK
    bad = tmp_path / "bad.karel"
    bad.write_text(BAD)
    assert main(["fmt", "--write", str(bad)]) == EXIT_BAD_INPUT
    assert bad.read_text() == BAD
    assert main(["fmt", "--check", "--write", str(tidy)]) == EXIT_BAD_INPUT
