"""`karel eval`, `karel tasks`, `karel show`, in-process."""

from __future__ import annotations

import json

import pytest

from karel_cli import main

WALK = "DEF run m( WHILE c( frontIsClear c) w( move w) turnRight m)"


@pytest.fixture
def program_file(tmp_path):
    path = tmp_path / "walk.karel"
    path.write_text(WALK + "\n", encoding="utf-8")
    return path


def test_eval_table(program_file, capsys):
    assert main(["eval", str(program_file), "--task", "Maze", "--suite", "lelis"]) == 0
    out = capsys.readouterr().out
    assert "mean return 0.062500 over 16 configurations" in out
    assert "task_done" in out and "finished" in out
    assert "max_calls=10000" in out


def test_eval_json_with_seeds_and_params(program_file, capsys):
    argv = ["eval", str(program_file), "--task", "OneStroke", "--suite", "lelis", "--json",
            "-p", "reference_count=true", "--seeds", "0-3,7"]  # fmt: skip
    assert main(argv) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["program"] == WALK
    assert record["seeds"] == [0, 1, 2, 3, 7]
    assert record["params"]["reference_count"] is True
    assert len(record["returns"]) == len(record["reasons"]) == 5
    assert record["mean_return"] == pytest.approx(sum(record["returns"]) / 5)


def test_eval_defaults_to_hprl(program_file, capsys):
    assert main(["eval", str(program_file), "--task", "maze", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["suite"] == "hprl" and len(record["seeds"]) == 10


def test_eval_max_actions_applies_the_papers_cap(tmp_path, capsys):
    # The HPRL-PPO Harvester listing of the paper's appendix needs 133 actions (issue 11).
    path = tmp_path / "harvester.karel"
    path.write_text(
        "DEF run m( REPEAT R=4 r( REPEAT R=4 r( pickMarker turnRight move pickMarker turnRight "
        "move pickMarker move pickMarker move r) turnRight pickMarker move pickMarker move "
        "pickMarker move r) m)\n",
        encoding="utf-8",
    )
    assert main(["eval", str(path), "--task", "Harvester", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["mean_return"] == 1.0
    assert main(["eval", str(path), "--task", "Harvester", "--max-actions", "100", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["mean_return"] == 0.75 and "max_actions=100" in record["semantics"]


def test_eval_batch(tmp_path, capsys):
    path = tmp_path / "programs.txt"
    lines = [WALK, "", "DEF run m( turnLeft m)", "DEF run m( move", "DEF run m( move m)"]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    status = main(["eval", "--batch", str(path), "--task", "Maze", "--suite", "lelis"])
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert status == 2  # one line does not parse
    assert [r["program"] for r in records] == [
        WALK, "DEF run m( turnLeft m)", "DEF run m( move", "DEF run m( move m)",
    ]  # fmt: skip
    assert records[0]["mean_return"] == 0.0625 and len(records[0]["returns"]) == 16
    assert f"{path}:4:" in records[2]["error"] and "mean_return" not in records[2]


def test_eval_errors(program_file, capsys):
    assert main(["eval", str(program_file), "--task", "Mazee"]) == 2
    assert "did you mean 'Maze'" in capsys.readouterr().err
    assert main(["eval", "--task", "Maze"]) == 2
    assert "give a program file or --batch" in capsys.readouterr().err
    assert main(["eval", str(program_file), "--task", "Maze", "-p", "sparse"]) == 2
    assert "NAME=VALUE" in capsys.readouterr().err
    assert main(["eval", str(program_file), "--task", "Maze", "--seeds", "x"]) == 2
    assert "--seeds" in capsys.readouterr().err


def test_tasks_listing(capsys):
    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    assert "suite hprl" in out and "suite lelis" in out
    assert "karel-lelis/Snake-v0" in out and "reference_bugs=False" in out
    assert "sparse=False" in out and "budget 500 statement calls" in out and "no action cap" in out
    assert main(["tasks", "--suite", "lelis"]) == 0
    assert "suite hprl" not in capsys.readouterr().out


def test_show(tmp_path, capsys):
    png = tmp_path / "dk.png"
    argv = ["show", "--task", "DoorKey", "--suite", "lelis", "--seed", "3", "--png", str(png)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "DoorKey (lelis), configuration seed 3" in out
    assert "agent at row 1, col 1, facing East" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["show", "--task", "TopOff", "-p", "sprase=1"]) == 2
    assert "did you mean 'sparse'" in capsys.readouterr().err
