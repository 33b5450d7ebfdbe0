"""`karel run`, in process."""

from __future__ import annotations

from pathlib import Path

import pytest
from PIL import Image

from karel_cli import main

PROGRAM = "DEF run m( WHILE c( frontIsClear c) w( putMarker move w) turnLeft m)\n"
WORLD = "|******|\n|*>   *|\n|*    *|\n|******|\n"


@pytest.fixture
def files(tmp_path: Path) -> tuple[Path, Path]:
    program = tmp_path / "p.karel"
    world = tmp_path / "w.kworld"
    program.write_text(PROGRAM)
    world.write_text(WORLD)
    return program, world


def test_run_prints_final_world_counters_and_reason(
    files: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    program, world = files
    assert main(["run", str(program), "--world", str(world)]) == 0
    out = capsys.readouterr().out
    assert "|*111^*|" in out
    assert "reason=finished actions=7 calls=11 programs=1 return=0" in out
    assert "semantics: lelis:" in out


def test_run_trace_gif_png(
    files: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    program, world = files
    gif, png = tmp_path / "o.gif", tmp_path / "o.png"
    args = ["run", str(program), "--world", str(world), "--trace", "--gif", str(gif)]
    assert main([*args, "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert out.count("step ") == 7
    assert "step 1: putMarker" in out and "step 7: turnLeft" in out
    with Image.open(gif) as image:
        assert image.n_frames == 8  # the start state and one frame per action
    assert Image.open(png).size[0] > 0


def test_run_semantics_preset_and_overrides(
    files: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    program, world = files
    args = ["run", str(program), "--world", str(world), "--semantics", "hprl"]
    assert main([*args, "--max-calls", "3", "--blocked-move", "crash"]) == 0
    out = capsys.readouterr().out
    # HPRL's executor counter: the program (1) and its two-statement body (2) reach 3, and
    # the WHILE's stmt node checks 3, adds one, and the WHILE itself finds 4 > 3.
    assert "reason=budget actions=0 calls=4" in out
    assert "max_calls=3" in out and "blocked_move=crash" in out and "max_actions=none" in out
    assert "counting=statements marker_rule=clip" in out
    assert main([*args, "--max-calls", "3", "--counting", "calls", "--max-actions", "100"]) == 0
    out = capsys.readouterr().out
    assert "reason=budget actions=2 calls=4" in out and "max_actions=100" in out


def test_run_reference_agrees(files: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    program, world = files
    outputs = []
    for extra in ([], ["--reference"]):
        assert main(["run", str(program), "--world", str(world), "--max-actions", "4", *extra]) == 0
        outputs.append(capsys.readouterr().out)
    assert outputs[0] == outputs[1]
    assert "reason=action_limit actions=4" in outputs[0]


def test_run_errors_name_the_file(
    files: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    program, world = files
    assert main(["run", str(program), "--world", str(tmp_path / "missing.kworld")]) == 2
    assert "missing.kworld: cannot read" in capsys.readouterr().err
    bad = tmp_path / "bad.karel"
    bad.write_text("DEF run m( jump m)\n")
    assert main(["run", str(bad), "--world", str(world)]) == 2
    assert "bad.karel:1:" in capsys.readouterr().err
