"""`karel parse`, `karel fmt` and `karel sample`, run in-process through `karel_cli.main`."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from karel_cli import main
from karel_lang.metrics import measure
from karel_lang.parser import parse, parse_any, parse_composed
from karel_lang.printer import to_indented, to_line

PAPER = Path(__file__).parent.parent / "karel_lang" / "data" / "paper"
VALID = "DEF run m( WHILE c( frontIsClear c) w( move w) turnLeft m)"


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    status = main(list(argv))
    captured = capsys.readouterr()
    return status, captured.out, captured.err


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    paths = {
        "good": tmp_path / "good.karel",
        "composed": tmp_path / "composed.karel",
        "bad": tmp_path / "bad.karel",
        "binary": tmp_path / "binary.karel",
    }
    paths["good"].write_text(VALID + "\n")
    paths["composed"].write_text(VALID + "\n" + to_indented(parse(VALID)))
    paths["bad"].write_text("DEF run m(\n    WHILE c( frontIsClear c) w(\n    w)\nm)\n")
    paths["binary"].write_bytes(b"DEF run m( \xff\xfe m)")
    return paths


def test_parse_valid_files(capsys: pytest.CaptureFixture[str], files: dict[str, Path]) -> None:
    assert run(capsys, "parse", str(files["good"]), str(files["composed"])) == (0, "", "")
    status, out, _ = run(capsys, "parse", "-v", str(files["good"]))
    assert status == 0 and out == f"{files['good']}: ok: {VALID}\n"


def test_parse_invalid_file(capsys: pytest.CaptureFixture[str], files: dict[str, Path]) -> None:
    status, out, _ = run(capsys, "parse", str(files["good"]), str(files["bad"]))
    assert status == 2
    lines = out.splitlines()
    assert lines[0].startswith(f"{files['bad']}:3:5: expected one of 'move', ")
    assert lines[0].endswith("found 'w)'")
    assert lines[1:] == ["        w)", "        ^^"]
    status, out, _ = run(capsys, "parse", "-q", str(files["bad"]), str(files["good"]))
    assert status == 2 and len(out.splitlines()) == 1


def test_parse_paper_listing_with_a_typo(capsys: pytest.CaptureFixture[str]) -> None:
    path = PAPER / "seeder_hprl_ppo_missing_m_close.karel"
    status, out, _ = run(capsys, "parse", "-q", str(path))
    assert status == 2
    assert out.startswith(f"{path}:35:1: expected one of 'm)', ")


def test_parse_unreadable_files(
    capsys: pytest.CaptureFixture[str], files: dict[str, Path], tmp_path: Path
) -> None:
    missing = tmp_path / "missing.karel"
    status, out, _ = run(capsys, "parse", str(missing), str(files["binary"]))
    assert status == 2
    first, second = out.splitlines()
    assert first.startswith(f"{missing}: cannot read")
    assert second.startswith(f"{files['binary']}: not UTF-8")


def test_parse_stdin(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO("DEF run m( move"))
    status, out, _ = run(capsys, "parse", "-q", "-")
    assert status == 2 and out.startswith("-:1:16: expected one of 'm)'")


def test_fmt_styles(capsys: pytest.CaptureFixture[str], files: dict[str, Path]) -> None:
    status, out, _ = run(capsys, "fmt", "--style", "line", str(files["good"]))
    assert (status, out) == (0, VALID + "\n")
    status, out, _ = run(capsys, "fmt", "--style", "indent", str(files["good"]))
    assert (status, out) == (0, to_indented(parse(VALID)))
    status, out, _ = run(capsys, "fmt", str(files["good"]))
    assert out == to_indented(parse(VALID))
    status, out, _ = run(capsys, "fmt", "--style", "line", str(files["composed"]))
    assert out == VALID + " " + VALID + "\n"


def test_fmt_paper_listing(capsys: pytest.CaptureFixture[str]) -> None:
    path = PAPER / "doorkey_hprl_ppo.karel"
    status, out, _ = run(capsys, "fmt", "--style", "indent", str(path))
    assert status == 0
    assert parse_composed(out) == parse_composed(path.read_text())
    assert out == to_indented(parse_any(path.read_text()))


def test_fmt_invalid_file(capsys: pytest.CaptureFixture[str], files: dict[str, Path]) -> None:
    status, out, err = run(capsys, "fmt", str(files["bad"]))
    assert status == 2 and out == ""
    assert f"{files['bad']}:3:5:" in err


@pytest.mark.parametrize("sampler", ["dataset", "lelis"])
def test_sample_line(capsys: pytest.CaptureFixture[str], sampler: str) -> None:
    status, out, _ = run(capsys, "sample", "--sampler", sampler, "-n", "25", "--seed", "3")
    assert status == 0
    lines = out.splitlines()
    assert len(lines) == 25
    programs = [parse(line) for line in lines]
    assert [to_line(p) for p in programs] == lines
    again = run(capsys, "sample", "--sampler", sampler, "-n", "25", "--seed", "3")[1]
    other = run(capsys, "sample", "--sampler", sampler, "-n", "25", "--seed", "4")[1]
    assert again == out and other != out
    if sampler == "lelis":
        assert all(measure(p).depth <= 4 and measure(p).longest_sequence <= 6 for p in programs)


def test_sample_vocabularies(capsys: pytest.CaptureFixture[str]) -> None:
    hprl = run(capsys, "sample", "-n", "300", "--seed", "1")[1]
    counts = {word for word in hprl.split() if word.startswith("R=")}
    assert counts and counts <= {"R=2", "R=3", "R=4", "R=5"}
    assert hprl == run(capsys, "sample", "--vocab", "hprl", "-n", "300", "--seed", "1")[1]
    leaps = run(capsys, "sample", "--vocab", "leaps", "-n", "300", "--seed", "1")[1]
    assert {word for word in leaps.split() if word.startswith("R=")} - counts
    status, out, err = run(capsys, "sample", "--sampler", "lelis", "--vocab", "hprl")
    assert status == 2 and out == "" and "--vocab leaps" in err
    assert run(capsys, "sample", "--sampler", "lelis", "--vocab", "leaps", "-n", "2")[0] == 0


def test_sample_indent_style(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run(capsys, "sample", "--style", "indent", "-n", "4", "--seed", "8")
    assert status == 0
    blocks = out.split("\n\n")
    assert len(blocks) == 4
    line_form = run(capsys, "sample", "-n", "4", "--seed", "8")[1].splitlines()
    assert [to_line(parse(block)) for block in blocks] == line_form


def test_sample_counts(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(capsys, "sample", "-n", "0") == (0, "", "")
    with pytest.raises(SystemExit) as caught:
        main(["sample", "-n", "-1"])
    assert caught.value.code == 2
    assert ">= 0" in capsys.readouterr().err
