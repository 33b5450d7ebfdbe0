"""Every example under examples/ works as its README says."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from karel_cli import main
from karel_lang.interpreter import reference, run
from karel_lang.kworld import load_kworld
from karel_lang.parser import parse_any
from karel_lang.semantics import PRESETS, Semantics
from rl.evaluate import evaluate

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
PROGRAMS = sorted((EXAMPLES / "programs").glob("*.karel"))
WORLDS = sorted((EXAMPLES / "worlds").glob("*.kworld"))
EXPECT = re.compile(r"^# expect: (\w+) (\w+) ([0-9.]+)$", re.MULTILINE)


def test_there_are_examples_and_expectations() -> None:
    assert len(PROGRAMS) >= 4 and len(WORLDS) >= 2
    assert sum(len(EXPECT.findall(p.read_text())) for p in PROGRAMS) >= 3


@pytest.mark.parametrize("path", PROGRAMS, ids=lambda p: p.name)
def test_each_program_meets_its_expectations(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    program = parse_any(text, filename=str(path))
    for suite, task, value in EXPECT.findall(text):
        assert evaluate(program, task, suite).mean_return == pytest.approx(float(value))


@pytest.mark.parametrize("path", PROGRAMS, ids=lambda p: p.name)
def test_each_program_runs_on_each_world_under_every_preset(path: Path) -> None:
    program = parse_any(path.read_text(encoding="utf-8"))
    for world_path in WORLDS:
        world = load_kworld(world_path)
        for name in PRESETS:
            semantics = Semantics.preset(name)
            fast = run(program, world, semantics)
            slow = reference.run(program, world, semantics)
            assert (fast.world, fast.actions, fast.reason) == (
                slow.world, slow.actions, slow.reason
            )  # fmt: skip


def test_the_readme_commands_run(tmp_path: Path) -> None:
    programs, worlds = EXAMPLES / "programs", EXAMPLES / "worlds"
    assert main(["parse", *map(str, PROGRAMS)]) == 0
    assert main(["fmt", str(programs / "wall_follower.karel"), "--style", "line"]) == 0
    harvest = str(programs / "harvest_then_return.karel")
    assert main(["run", harvest, "--world", str(worlds / "corridor.kworld"), "--trace"]) == 0
    stair = str(programs / "stair_climber.karel")
    assert main(["eval", stair, "--task", "StairClimber", "--suite", "lelis"]) == 0
    png = tmp_path / "room.png"
    assert main(["world", "show", str(worlds / "room.kworld"), "--png", str(png)]) == 0
    assert png.stat().st_size > 0
