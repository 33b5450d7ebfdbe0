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


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--max-tokens", "4"], "--max-tokens: must be >= 5, got 4"),
        (["--budget", "0"], "--budget: must be >= 1, got 0"),
        (["--budget", "-5"], "--budget: must be >= 1, got -5"),
        (["--k", "0"], "--k: must be >= 1, got 0"),
        (["--method", "shc", "--start-k", "0", "--end-k", "-4"], "--start-k: must be >= 1"),
        (["--method", "cem", "--sigma", "-1"], "--sigma: must be > 0, got -1"),
        (["--method", "cem", "--elite-fraction", "1.5"], "must be > 0 and <= 1, got 1.5"),
        (["--method", "best-sampled", "--samples", "0"], "--samples: must be >= 1, got 0"),
        (["--seeds", "1-2", "--workers", "0"], "--workers: must be >= 1, got 0"),
    ],
)
def test_numeric_options_out_of_range_are_usage_errors(flags, message, capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["search", "--task", "Maze", *flags])
    assert stop.value.code == EXIT_BAD_INPUT
    assert message in capsys.readouterr().err


def test_ranges_show_in_help_and_hold_outside_the_cli(capsys) -> None:
    from karel_lang.config import validate_config
    from karel_lang.errors import KarelValueError
    from synth.hill_climbing import HillClimbing
    from synth.neighbourhood import NeighbourhoodLimits

    with pytest.raises(SystemExit):
        main(["search", "--help"])
    assert "(default: 250; >= 1)" in capsys.readouterr().out
    with pytest.raises(KarelValueError, match="k must be >= 1, got 0"):
        validate_config(HillClimbing.Config(k=0))
    with pytest.raises(KarelValueError, match="max_tokens must be >= 5"):
        NeighbourhoodLimits(4, 6, 4)


def test_output_paths_that_cannot_be_written_are_one_line_errors(tmp_path: Path, capsys) -> None:
    program = tmp_path / "p.karel"
    program.write_text("DEF run m( move m)\n")
    world = tmp_path / "w.kworld"
    assert main(["world", "random", "-o", str(world)]) == EXIT_OK
    missing = tmp_path / "no" / "such" / "folder"
    cases = [
        (["world", "random", "-o", str(missing / "x.kworld")], "does not exist"),
        (["world", "random", "-o", str(tmp_path)], "is a folder"),
        (["world", "random", "-o", "/dev/full"], "No space left on device"),
        (["run", str(program), "--world", str(world), "--png", str(missing / "a.png")],
         "does not exist"),
        (["run", str(program), "--world", str(world), "--gif", str(tmp_path)], "is a folder"),
        (["show", "--task", "Maze", "--png", str(missing / "a.png")], "does not exist"),
        (["world", "show", str(world), "--png", "/dev/full"], "No space left on device"),
    ]  # fmt: skip
    capsys.readouterr()
    for argv, message in cases:
        assert main(argv) == EXIT_BAD_INPUT, argv
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, (argv, err)
    assert not (tmp_path / "no").exists()  # nothing created on the way
    assert Path("/dev/full").exists() and not Path("/dev/full").is_file()


def test_writing_to_a_device_writes_through_it(capfd) -> None:
    assert main(["world", "random", "-o", "/dev/stdout"]) == EXIT_OK
    assert "*" in capfd.readouterr().out


def test_fmt_check_and_write_leave_files_with_comments_alone(tmp_path: Path, capsys) -> None:
    path = tmp_path / "commented.karel"
    text = "DEF run m(   move  # forward\n m)\n"
    path.write_text(text)
    assert main(["fmt", str(path)]) == EXIT_OK
    assert "#" not in capsys.readouterr().out
    for flag in ("--check", "--write"):
        assert main(["fmt", flag, str(path)]) == EXIT_BAD_INPUT
        assert "has comments" in capsys.readouterr().err
    assert path.read_text() == text


def test_quiet_and_verbose_set_the_log_level(tmp_path: Path, capsys) -> None:
    import logging

    argv = ["search", "--task", "Maze", "--suite", "lelis", "--budget", "300", "--seeds",
            "1-2", "--workers", "1", "--no-progress"]  # fmt: skip
    assert main(argv) == EXIT_OK
    assert "seed 1: return" in capsys.readouterr().err  # a status line, logged at INFO
    assert main(["-q", *argv]) == EXIT_OK
    assert capsys.readouterr().err == ""
    assert main(["-v", "tasks"]) == EXIT_OK
    assert logging.getLogger("karel_cli").level == logging.DEBUG
    with pytest.raises(SystemExit):
        main(["-q", "-v", "tasks"])


def test_a_shell_completion_script_names_the_commands(capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["--print-completion", "bash"])
    assert stop.value.code == 0
    script = capsys.readouterr().out
    assert "complete" in script and "search" in script and "train-vae" in script


def _parsers(parser, path=()):
    import argparse

    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _parsers(child, (*path, name))


def test_every_command_has_a_help_that_formats() -> None:
    """`karel CMD [SUB] --help` for every command: a help text with a stray % once crashed it."""
    from karel_cli.app import build_parser

    commands = list(_parsers(build_parser()))
    assert len(commands) > 20
    for path, parser in commands:
        text = parser.format_help()
        assert text.startswith("usage: "), path
    assert "3% faster" in " ".join(dict(commands)[("train-vae",)].format_help().split())
