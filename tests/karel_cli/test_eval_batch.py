"""`karel eval --batch`: the direct path (words -> compiled code, no AST) gives exactly the
records the AST path gives, and writes each record as soon as its line is evaluated."""

from __future__ import annotations

import io
import json

import pytest

from karel_cli import main
from karel_cli.status import EXIT_BAD_INPUT
from karel_lang.errors import KarelSyntaxError
from karel_lang.parser import parse_any
from karel_lang.printer import to_indented, to_line
from karel_lang.samplers import DatasetSampler, LelisSampler
from rl.evaluate import Evaluator


def _expected(lines: list[str], path: str, task: str) -> list[dict]:
    """The records as the AST path writes them: parse, evaluate, print the line form."""
    evaluator = Evaluator(task, "lelis")
    records = []
    for number, line in enumerate(lines, start=1):
        source = line.strip()
        if not source:
            continue
        try:
            program = parse_any(source, filename=path)
        except KarelSyntaxError as error:
            where = f"{path}:{number}:{error.column}"
            records.append({"program": source, "error": f"{where}: {error.message}"})
            continue
        result = evaluator.evaluate(program)
        records.append(
            {
                "program": to_line(program),
                "mean_return": result.mean_return,
                "returns": [float(r) for r in result.returns],
            }
        )
    return records


def _lines() -> list[str]:
    programs = LelisSampler(seed=3).programs(40) + [
        DatasetSampler("hprl", seed=3).program() for _ in range(20)
    ]
    lines = [to_line(p) for p in programs]
    lines += [f"  {to_line(programs[0])}\t{to_line(programs[1])}  ", ""]  # composed, spaced
    lines += ["   ", "DEF run m( move", "DEF run m( jump m)", "DEF run m( move m) DEF"]
    lines += [to_indented(programs[2]).replace("\n", " ")]
    return lines


@pytest.mark.parametrize("task", ["Maze", "CleanHouse", "Snake", "DoorKey", "TopOff"])
def test_batch_records_equal_the_ast_path(tmp_path, capsys, task: str) -> None:
    lines = _lines()
    path = tmp_path / "programs.txt"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    status = main(["eval", "--batch", str(path), "--task", task, "--suite", "lelis"])
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert status == EXIT_BAD_INPUT  # three lines do not parse
    assert records == _expected(lines, str(path), task)


class _Feed:
    """Standard input that checks, before giving each next line, that the previous line's
    record has already been written."""

    def __init__(self, lines: list[bytes], out: io.StringIO) -> None:
        self.lines = lines
        self.out = out

    def __iter__(self):
        for given, line in enumerate(self.lines):
            assert self.out.getvalue().count("\n") == given
            yield line


def test_batch_streams_one_record_per_line(monkeypatch) -> None:
    out = io.StringIO()
    lines = [f"{to_line(p)}\n".encode() for p in LelisSampler(seed=0).programs(5)]
    stdin = type("Stdin", (), {"buffer": _Feed(lines, out)})()
    monkeypatch.setattr("sys.stdin", stdin)
    monkeypatch.setattr("sys.stdout", out)
    assert main(["eval", "--batch", "-", "--task", "Maze", "--suite", "lelis"]) == 0
    assert out.getvalue().count("\n") == 5


def test_batch_reports_undecodable_bytes_after_the_lines_before_them(tmp_path, capsys) -> None:
    path = tmp_path / "programs.txt"
    path.write_bytes(b"DEF run m( move m)\r\n\xff move\n")
    assert main(["eval", "--batch", str(path), "--task", "Maze", "--suite", "lelis"]) == 2
    captured = capsys.readouterr()
    assert json.loads(captured.out)["program"] == "DEF run m( move m)"
    assert "not UTF-8 text (byte 20)" in captured.err


def test_batch_numbers_lines_as_splitlines_does(tmp_path, capsys) -> None:
    path = tmp_path / "programs.txt"
    path.write_text("DEF run m( move m)\rDEF run m( move\u2028\n", encoding="utf-8")
    status = main(["eval", "--batch", str(path), "--task", "Maze", "--suite", "lelis"])
    assert status == EXIT_BAD_INPUT
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert records[1]["error"].startswith(f"{path}:2:")
