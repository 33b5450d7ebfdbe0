"""The `.kworld` text format: exact print/parse round trip, the error for each malformed input,
atomic saving, and the `karel world` subcommand."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from karel_cli import main
from karel_lang.errors import KarelError, KarelWorldError
from karel_lang.kworld import format_kworld, load_kworld, parse_kworld, save_kworld
from karel_lang.world import World


@st.composite
def worlds(draw: st.DrawFn, max_side: int = 7, max_count: int = 14) -> World:
    """Any world, including markers under walls and under the agent and counts above 10."""
    height = draw(st.integers(1, max_side))
    width = draw(st.integers(1, max_side))
    walls = draw(hnp.arrays(np.bool_, (height, width)))
    markers = draw(hnp.arrays(np.int16, (height, width), elements=st.integers(0, max_count)))
    row = draw(st.integers(0, height - 1))
    col = draw(st.integers(0, width - 1))
    walls[row, col] = False
    return World(walls, markers, row, col, draw(st.integers(0, 3)))


def _world(walls: list[str], agent: tuple[int, int, int], counts: dict | None = None) -> World:
    """A world from a wall picture ('*' wall) plus an agent and a {(r, c): count} map."""
    grid = np.array([[ch == "*" for ch in row] for row in walls], dtype=bool)
    markers = np.zeros(grid.shape, dtype=np.int16)
    for (r, c), n in (counts or {}).items():
        markers[r, c] = n
    return World(grid, markers, *agent)


# (text, world): each text is the canonical unframed print of its world and parses back to it.
CASES = [
    (">\n", _world([" "], (0, 0, 1))),
    ("*^*\n", _world(["* *"], (0, 1, 0))),
    ("v \n  \n", _world(["  ", "  "], (0, 0, 2))),  # trailing spaces are cells when unframed
    (
        "*****\n*1 <*\n*9M *\n*****\n",
        _world(["*****", "*   *", "*   *", "*****"], (1, 3, 3), {(1, 1): 1, (2, 1): 9, (2, 2): 10}),
    ),
    ("*>*\nagent-markers: 4\n", _world(["* *"], (0, 1, 1), {(0, 1): 4})),
    (
        "*M>\nagent-markers: 12\nmarkers: 0,0=3 0,1=17\n",
        _world(["*  "], (0, 2, 1), {(0, 0): 3, (0, 1): 17, (0, 2): 12}),
    ),
]


@pytest.mark.parametrize(("text", "world"), CASES)
def test_table_print_and_parse(text: str, world: World) -> None:
    assert format_kworld(world) == text
    assert parse_kworld(text) == world
    framed = format_kworld(world, framed=True)
    assert all(line.startswith("|") for line in framed.splitlines() if ":" not in line)
    assert parse_kworld(framed) == world


@given(worlds(), st.booleans())
def test_print_parse_round_trip(world: World, framed: bool) -> None:
    assert parse_kworld(format_kworld(world, framed=framed)) == world


def test_lelis_to_string_output_parses() -> None:
    # prog_policies KarelEnvironment.to_string: framed rows, no trailing newline.
    text = "|******|\n|*  2 *|\n|*>  M*|\n|******|"
    world = parse_kworld(text)
    assert world.agent == (2, 1, 1)
    assert world.markers[1, 3] == 2 and world.markers[2, 4] == 10
    assert world.walls.sum() == 16


def test_lenient_layout_details() -> None:
    expected = _world(["***", "* *", "***"], (1, 1, 0), {(1, 1): 2})
    variants = [
        "|***|\n|*^*|\n|***|\nagent-markers: 2\n",
        "|***|   \n|*^*|\t\n|***|\nagent-markers: 2",  # whitespace after the frame
        "|***|\r\n|*^*|\r\n|***|\r\nagent-markers: 2\r\n",  # CRLF
        "\ufeff\n\n|***|\n|*^*|\n|***|\n\n   \nagent-markers:2\n\n",  # BOM, blank lines
        "# a comment\nagent-markers: 2\n|***|\n# inside\n|*^*|\n|***|\n",  # key first, comments
        "***\n*^*\n***\nagent-markers: 2\n",  # unframed
    ]
    for text in variants:
        assert parse_kworld(text) == expected, repr(text)
    assert parse_kworld("***\n*^*\n***\nagent-markers: 0\n").markers.sum() == 0


@pytest.mark.parametrize(
    ("text", "where", "message"),
    [
        ("", "w.kworld:1", "empty world"),
        ("\n\n# only a comment\n", "w.kworld:1", "empty world"),
        ("agent-markers: 2\n", "w.kworld:1", "empty world"),
        ("***\n*>*\n**\n", "w.kworld:3", "ragged grid: this row has 2 cells.*has 3.*frame"),
        ("|***|\n|*>|\n", "w.kworld:2", "ragged grid"),
        ("***\n* *\n***\n", "w.kworld:1", "no agent"),
        ("***\n*><\n", "w.kworld:2:3", r"two agents.*row 1, col 1 \(line 2, column 2\)"),
        ("|**^|\n|*v*|\n", "w.kworld:2:3", "two agents"),
        ("*x*\n*>*\n", "w.kworld:1:2", "unknown cell character 'x'"),
        ("|*>0|\n", "w.kworld:1:4", "unknown cell character '0'.*space"),
        ("*>\t*\n", "w.kworld:1:3", "tab"),
        ("* >|\n", "w.kworld:1:4", "'|' frames a row"),
        ("|*>*|\n*>*\n", "w.kworld:2:1", "not framed but the first row is"),
        ("*>*\n|***|\n", "w.kworld:2:1", "framed by '|' but the first row is not"),
        ("|*>*\n", "w.kworld:1:5", "must end with '|'"),
        ("|*>*| x\n", "w.kworld:1:8", "must end with '|'"),
        ("||\n", "w.kworld:1:2", "at least one cell"),
        ("|*|*|\n", "w.kworld:1:3", "inside it"),
        ("*>*\n\n***\n", "w.kworld:3", "empty line at line 2 splits the grid.*stripped"),
        ("*>*\nagent-markers: 1\n***\n", "w.kworld:3", "key: value line at line 2 splits"),
        (">\nagent-marker: 3\n", "w.kworld:2:1", "unknown key 'agent-marker'.*did you mean"),
        (">\nagent-markers: lots\n", "w.kworld:2:16", "agent-markers takes a marker count"),
        (">\nagent-markers: -1\n", "w.kworld:2:16", "agent-markers takes a marker count"),
        (">\nagent-markers: 99999\n", "w.kworld:2:16", "agent-markers takes a marker count"),
        (">\nagent-markers: 1\nagent-markers: 2\n", "w.kworld:3:1", "given twice.*line 2"),
        ("*>\nmarkers:\n", "w.kworld:2:9", "ROW,COL=COUNT"),
        ("*>\nmarkers: 0,0=3 0:0=1\n", "w.kworld:2:16", "bad markers entry '0:0=1'"),
        ("*>\nmarkers: 0,0=3 0;0=1\n", "w.kworld:2:16", "bad markers entry '0;0=1'"),
        ("*>\nmarkers: 1,0=3\n", "w.kworld:2:10", r"cell \(1, 0\) is outside the 1×2 grid"),
        ("*>\nmarkers: 0,1=3\n", "w.kworld:2:10", "agent's.*agent-markers: 3"),
        ("* >\nmarkers: 0,1=3\n", "w.kworld:2:10", r"shows ' '.*cannot show"),
        ("*M>\nmarkers: 0,1=10\n", "w.kworld:2:10", "above 10"),
        ("*M>\nmarkers: 0,0=0\n", "w.kworld:2:10", "list a wall only when"),
        ("*M>\nmarkers: 0,0=1 0,0=2\n", "w.kworld:2:16", "listed twice"),
        ("*M>\nmarkers: 0,0=40000\n", "w.kworld:2:10", "at most 32767"),
    ],
)
def test_malformed_worlds(text: str, where: str, message: str) -> None:
    with pytest.raises(KarelWorldError, match=message) as info:
        parse_kworld(text, filename="w.kworld")
    error = info.value
    assert error.location() == where
    assert str(error).startswith(f"{where}: ")
    if error.column is not None:
        # The caret sits under the reported column of the quoted line.
        quoted, caret = error.context.splitlines()
        assert caret.index("^") == error.column - 1 + 4
        assert quoted[4:] == text.split("\n")[error.line - 1].removeprefix("\ufeff").rstrip(
            "\r"
        ).expandtabs(1)


def test_error_types_and_locations_without_filename() -> None:
    with pytest.raises(KarelWorldError) as info:
        parse_kworld("*x*\n")
    assert info.value.location() == "1:2"
    assert isinstance(info.value, KarelError)
    assert KarelWorldError("no position").location() == ""
    assert str(KarelWorldError("no position")) == "no position"


def test_save_and_load_round_trip_atomically(tmp_path: Path) -> None:
    world = parse_kworld("*****\n*1 <*\n* * *\n*****\nagent-markers: 3\n")
    path = tmp_path / "w.kworld"
    save_kworld(world, path)
    assert load_kworld(path) == world
    assert path.read_text().startswith("|*****|\n")  # framed by default
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.kworld"]  # no temp file left
    os.chmod(path, 0o640)
    other = world.copy()
    other.direction = 0
    save_kworld(other, str(path), framed=False)
    assert load_kworld(str(path)) == other
    assert path.read_text().startswith("*****\n")
    assert path.stat().st_mode & 0o777 == 0o640  # an overwritten file keeps its mode
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.kworld"]


def test_failed_save_keeps_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    world = parse_kworld(">\n")
    (tmp_path / "a-file").write_text("not a folder")
    with pytest.raises(KarelError, match="cannot write"):
        save_kworld(world, tmp_path / "a-file" / "w.kworld")
    (tmp_path / "a-file").unlink()
    target = tmp_path / "w.kworld"
    target.write_text("old")

    def failing_replace(src: str, dst: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("karel_lang.kworld.os.replace", failing_replace)
    with pytest.raises(KarelError, match="cannot write: No space left"):
        save_kworld(world, target)
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.kworld"]  # temp file removed


def test_load_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(KarelError, match=r"nope\.kworld: cannot read"):
        load_kworld(tmp_path / "nope.kworld")
    bad = tmp_path / "bad.kworld"
    bad.write_bytes(b"*>\xff\n")
    with pytest.raises(KarelWorldError, match="not UTF-8"):
        load_kworld(bad)
    bad.write_text("*>*\n**\n")
    with pytest.raises(KarelWorldError) as info:
        load_kworld(bad)
    assert info.value.location() == f"{bad}:2"


def test_cli_world_show_check_random(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "w.kworld"
    assert main(["world", "random", "--seed", "5", "-o", str(path)]) == 0
    world = load_kworld(path)
    assert world.shape == (8, 8) and world.walls[0].all()
    capsys.readouterr()

    png = tmp_path / "w.png"
    assert main(["world", "show", str(path), "--png", str(png), "--cell", "16"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("+--------+\n|********|\n")
    assert png.stat().st_size > 0

    assert main(["world", "random", "--seed", "5", "--height", "5", "--width", "6"]) == 0
    printed = capsys.readouterr().out
    assert parse_kworld(printed).shape == (5, 6)

    bad = tmp_path / "bad.kworld"
    bad.write_text("***\n*x*\n")
    assert main(["world", "check", str(path), str(bad), "-v"]) == 2
    out = capsys.readouterr().out
    assert f"{path}: ok: 8×8" in out
    assert f"{bad}:2:2: unknown cell character 'x'" in out
    assert "\n    *x*\n     ^\n" in out  # the caret context
    assert main(["world", "check", "-q", str(bad), str(tmp_path / "none.kworld")]) == 2
    out = capsys.readouterr().out
    assert "    *x*" not in out and "cannot read" in out

    assert main(["world", "show", str(bad)]) == 2
    assert f"{bad}:2:2: unknown cell character" in capsys.readouterr().err
