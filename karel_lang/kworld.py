"""The `.kworld` text format: a Karel world that people can read, write and diff.

Grid
----
One line per grid row, top row (row 0) first; one character per cell::

    *          a wall
    (space)    a free cell without markers
    1 .. 9     a free cell holding that many markers
    M          a free cell holding 10 markers
    ^ > v <    the agent facing North / East / South / West (exactly one in the grid)

Rows are either all framed by `|` on both sides (`|*>  1*|`) or all unframed, and every row has
the same number of cells: a ragged grid is an error, never padded. This is the text form the
lelis reference prints (prog_policies `KarelEnvironment.to_string`), so its strings parse here.

Trailing spaces
    Unframed rows keep every character, trailing spaces included, so an editor that strips
    trailing whitespace changes (or breaks) an unframed world; the parser then reports a ragged
    row rather than guessing. Framed rows are immune: whitespace after the closing `|` is
    ignored, and blank lines are ignored in framed files. `save_kworld` therefore writes framed
    rows by default; `format_kworld` writes unframed ones unless asked.

Counts the grid cannot show
    The agent's character hides its cell's marker count, walls hide any markers under them
    (tasks such as OneStroke turn visited cells into walls), and `M` stands for exactly 10.
    Such counts go in `key: value` lines before or after the grid, so that printing and parsing
    are exact inverses for every world:

    * `agent-markers: N` - the agent's cell holds N markers (default 0).
    * `markers: R,C=N R,C=N ...` - cell (row R, col C) holds N markers, for a wall cell (N >= 1)
      or an `M` cell holding more than ten (N >= 11). Entries the grid could show itself are
      rejected, so every world has exactly one text.

    `format_kworld` writes these lines after the grid, only when needed.

Other lines
    A line starting with `#` is a comment, anywhere. A line holding `:` is a `key: value` line
    (no cell character is `:`). Empty lines may precede and follow the grid but not split it.

Malformed text raises `KarelWorldError` with `file:line:col` and a caret under the culprit.
"""

from __future__ import annotations

import difflib
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from karel_lang.errors import KarelError, KarelWorldError
from karel_lang.fileio import atomic_write_text
from karel_lang.world import MARKER_DTYPE, World

__all__ = [
    "AGENT_CHARS",
    "AGENT_MARKERS_KEY",
    "EMPTY_CHAR",
    "FRAME_CHAR",
    "MARKERS_KEY",
    "TEN_CHAR",
    "WALL_CHAR",
    "format_kworld",
    "load_kworld",
    "parse_kworld",
    "save_kworld",
]

WALL_CHAR = "*"
EMPTY_CHAR = " "
TEN_CHAR = "M"
FRAME_CHAR = "|"
AGENT_CHARS = "^>v<"  # indexed by direction N, E, S, W
AGENT_MARKERS_KEY = "agent-markers"
MARKERS_KEY = "markers"
_KEYS = (AGENT_MARKERS_KEY, MARKERS_KEY)
_MAX_COUNT = int(np.iinfo(MARKER_DTYPE).max)
_CELL_CHARS = "'*' wall, ' ' empty, '1'-'9' markers, 'M' 10 markers, '^' '>' 'v' '<' the agent"
_ENTRY = re.compile(r"\S+")
_ENTRY_SYNTAX = re.compile(r"(\d+),(\d+)=(\d+)")


@dataclass(frozen=True, slots=True)
class _Row:
    lineno: int
    text: str  # the full line, for error contexts
    cells: str
    first_column: int  # 1-based column of cells[0] in the line


class _Errors:
    """Builds `KarelWorldError`s against one text; keeps the lines for caret contexts."""

    def __init__(self, lines: list[str], filename: str | None) -> None:
        self.lines = lines
        self.filename = filename

    def __call__(self, message: str, lineno: int, column: int | None = None) -> KarelWorldError:
        context = ""
        if column is not None and 1 <= lineno <= len(self.lines):
            line = self.lines[lineno - 1].expandtabs(1)
            context = f"    {line}\n    {' ' * (column - 1)}^"
        return KarelWorldError(
            message, line=lineno, column=column, filename=self.filename, context=context
        )


def parse_kworld(text: str, filename: str | None = None) -> World:
    """Parse a `.kworld` text (format in the module docstring) into a `World`.

    `filename` only labels errors. Raises `KarelWorldError` for ragged rows, mixed framing,
    no agent or two agents, unknown cell characters, an empty text, and bad `key: value` lines.
    """
    if text.startswith("\ufeff"):
        text = text[1:]
    lines = [line.removesuffix("\r") for line in text.split("\n")]
    error = _Errors(lines, filename)
    numbered = [(i, line) for i, line in enumerate(lines, 1) if not line.startswith("#")]

    # The first line that can be a row decides whether the grid is framed.
    first_row = next((line for _, line in numbered if ":" not in line and line.strip()), "")
    framed = first_row.startswith(FRAME_CHAR)
    rows, keys = _split_grid(numbered, framed, error)
    if not rows:
        raise error("empty world: no grid rows found; write one line of cells per row", 1)
    cells = [_row_cells(lineno, line, framed, error) for lineno, line in rows]

    width = len(cells[0].cells)
    height = len(cells)
    walls = np.zeros((height, width), dtype=bool)
    markers = np.zeros((height, width), dtype=MARKER_DTYPE)
    agent: tuple[int, int, int, int, int] | None = None  # row, col, direction, lineno, column
    for r, row in enumerate(cells):
        if len(row.cells) != width:
            hint = (
                ""
                if framed
                else "; unframed rows keep trailing spaces, so if an editor stripped them, "
                "frame every row with '|'"
            )
            raise error(
                f"ragged grid: this row has {len(row.cells)} cells but the first row (line "
                f"{cells[0].lineno}) has {width}; every row needs the same number{hint}",
                row.lineno,
            )
        for c, char in enumerate(row.cells):
            column = row.first_column + c
            if char == WALL_CHAR:
                walls[r, c] = True
            elif char == EMPTY_CHAR:
                pass
            elif char == TEN_CHAR:
                markers[r, c] = 10
            elif "1" <= char <= "9":
                markers[r, c] = int(char)
            elif char in AGENT_CHARS:
                if agent is not None:
                    raise error(
                        f"two agents: the grid already has one at row {agent[0]}, col "
                        f"{agent[1]} (line {agent[3]}, column {agent[4]}); keep exactly one of "
                        "'^' '>' 'v' '<'",
                        row.lineno,
                        column,
                    )
                agent = (r, c, AGENT_CHARS.index(char), row.lineno, column)
            else:
                raise error(_unknown_char_message(char), row.lineno, column)
    if agent is None:
        raise error(
            "no agent: one cell must be '^', '>', 'v' or '<' (the agent facing N, E, S, W)",
            cells[0].lineno,
        )
    row_of_agent, col_of_agent, direction = agent[:3]

    grid_chars = [row.cells for row in cells]
    _apply_keys(keys, grid_chars, markers, (row_of_agent, col_of_agent), error)
    return World(walls, markers, row_of_agent, col_of_agent, direction)


def _split_grid(
    numbered: list[tuple[int, str]], framed: bool, error: _Errors
) -> tuple[list[tuple[int, str]], list[tuple[int, str]]]:
    """Separate the grid rows (one consecutive block) from the `key: value` lines."""
    rows: list[tuple[int, str]] = []
    keys: list[tuple[int, str]] = []
    in_grid = False
    ended_by: tuple[int, str] | None = None  # what ended the grid: (line, description)
    for lineno, line in numbered:
        if ":" in line:
            keys.append((lineno, line))
            if in_grid:
                in_grid, ended_by = False, (lineno, "a key: value line")
            continue
        blank = not line.strip() if framed else not line
        if blank:
            if in_grid:
                in_grid, ended_by = False, (lineno, "an empty line")
            continue
        if ended_by is not None:
            hint = (
                " (an all-empty unframed row whose spaces an editor stripped? frame every row "
                "with '|')"
                if not framed and ended_by[1] == "an empty line"
                else ""
            )
            raise error(
                f"grid rows must be consecutive, but {ended_by[1]} at line {ended_by[0]} "
                f"splits the grid{hint}",
                lineno,
            )
        in_grid = True
        rows.append((lineno, line))
    return rows, keys


def _row_cells(lineno: int, line: str, framed: bool, error: _Errors) -> _Row:
    """The cell characters of one grid line, with their column offset, checking the frame."""
    if not framed:
        if line.startswith(FRAME_CHAR):
            raise error(
                "this row is framed by '|' but the first row is not; frame every row or none",
                lineno,
                1,
            )
        return _Row(lineno, line, line, 1)
    if not line.startswith(FRAME_CHAR):
        raise error(
            "this row is not framed but the first row is; start and end every row with '|'",
            lineno,
            1,
        )
    body = line.rstrip(" \t")
    if len(body) < 2 or not body.endswith(FRAME_CHAR):
        raise error(
            "a framed row must end with '|' (only whitespace may follow it)", lineno, len(body) + 1
        )
    cells = body[1:-1]
    if not cells:
        raise error("a row needs at least one cell between its '|' frame", lineno, 2)
    inner_bar = cells.find(FRAME_CHAR)
    if inner_bar >= 0:
        raise error("'|' may only frame a row, not appear inside it", lineno, inner_bar + 2)
    return _Row(lineno, line, cells, 2)


def _unknown_char_message(char: str) -> str:
    hint = ""
    if char == "0":
        hint = "; write a cell without markers as a space"
    elif char == "\t":
        hint = "; a tab is not a cell, use one space per empty cell"
    elif char == ".":
        hint = "; an empty cell is a space"
    elif char == FRAME_CHAR:
        hint = "; '|' frames a row: put it first and last on every row, or nowhere"
    return f"unknown cell character {char!r}: cells are {_CELL_CHARS}{hint}"


def _apply_keys(
    keys: list[tuple[int, str]],
    grid: list[str],
    markers: np.ndarray,
    agent_cell: tuple[int, int],
    error: _Errors,
) -> None:
    """Apply `agent-markers:` and `markers:` lines to the parsed counts, in place."""
    seen_agent_markers: int | None = None
    seen_cells: dict[tuple[int, int], int] = {}
    height, width = markers.shape
    for lineno, line in keys:
        key_text, _, value = line.partition(":")
        key = key_text.strip()
        value_column = len(key_text) + 2  # 1-based column just after the ':'
        if key not in _KEYS:
            close = difflib.get_close_matches(key, _KEYS, n=1)
            suggestion = f"; did you mean '{close[0]}'?" if close else ""
            raise error(
                f"unknown key {key!r}: the keys are {', '.join(_KEYS)}{suggestion}",
                lineno,
                len(key_text) - len(key_text.lstrip()) + 1,
            )
        if key == AGENT_MARKERS_KEY:
            if seen_agent_markers is not None:
                raise error(
                    f"{AGENT_MARKERS_KEY} is given twice (first at line {seen_agent_markers})",
                    lineno,
                    1,
                )
            seen_agent_markers = lineno
            stripped = value.strip()
            column = value_column + len(value) - len(value.lstrip())
            if not stripped.isdigit() or not stripped.isascii() or int(stripped) > _MAX_COUNT:
                raise error(
                    f"{AGENT_MARKERS_KEY} takes a marker count 0..{_MAX_COUNT}, got {stripped!r}",
                    lineno,
                    column,
                )
            markers[agent_cell] = int(stripped)
            continue
        entries = list(_ENTRY.finditer(value))
        if not entries:
            raise error(
                f"{MARKERS_KEY} lists cells as ROW,COL=COUNT (e.g. 'markers: 3,4=12')",
                lineno,
                value_column,
            )
        for entry in entries:
            column = value_column + entry.start()
            match = _ENTRY_SYNTAX.fullmatch(entry.group())
            if match is None:
                raise error(
                    f"bad {MARKERS_KEY} entry {entry.group()!r}: write ROW,COL=COUNT, e.g. 3,4=12",
                    lineno,
                    column,
                )
            r, c, n = (int(g) for g in match.groups())
            if not (r < height and c < width):
                raise error(f"cell ({r}, {c}) is outside the {height}×{width} grid", lineno, column)
            if (r, c) in seen_cells:
                raise error(
                    f"cell ({r}, {c}) is listed twice (first at line {seen_cells[(r, c)]})",
                    lineno,
                    column,
                )
            seen_cells[(r, c)] = lineno
            if n > _MAX_COUNT:
                raise error(f"a cell holds at most {_MAX_COUNT} markers, got {n}", lineno, column)
            char = grid[r][c]
            if (r, c) == agent_cell:
                raise error(
                    f"cell ({r}, {c}) is the agent's: write its count as "
                    f"'{AGENT_MARKERS_KEY}: {n}'",
                    lineno,
                    column,
                )
            if char == WALL_CHAR:
                if n < 1:
                    raise error(
                        f"wall cell ({r}, {c}) listed with {n} markers; list a wall only when "
                        "markers lie under it",
                        lineno,
                        column,
                    )
            elif char == TEN_CHAR:
                if n <= 10:
                    raise error(
                        f"cell ({r}, {c}) shows 'M' (10 markers); {MARKERS_KEY} lists only "
                        f"counts above 10 there, got {n}",
                        lineno,
                        column,
                    )
            else:
                raise error(
                    f"cell ({r}, {c}) shows {char!r}; {MARKERS_KEY} lists only counts the grid "
                    "cannot show: markers under a wall '*', or more than 10 on an 'M' cell",
                    lineno,
                    column,
                )
            markers[r, c] = n


def format_kworld(world: World, framed: bool = False) -> str:
    """The `.kworld` text of `world`; `parse_kworld(format_kworld(w, f)) == w` for every world.

    `framed=True` puts `|` around each row, which survives editors that strip trailing spaces.
    The text ends with a newline; `key: value` lines follow the grid only when counts are hidden.
    """
    height, width = world.shape
    walls, markers = world.walls, world.markers
    lines = []
    hidden: list[str] = []
    for r in range(height):
        chars = []
        for c in range(width):
            count = int(markers[r, c])
            if (r, c) == (world.row, world.col):
                chars.append(AGENT_CHARS[world.direction])
            elif walls[r, c]:
                chars.append(WALL_CHAR)
                if count:
                    hidden.append(f"{r},{c}={count}")
            elif count == 0:
                chars.append(EMPTY_CHAR)
            elif count < 10:
                chars.append(str(count))
            else:
                chars.append(TEN_CHAR)
                if count > 10:
                    hidden.append(f"{r},{c}={count}")
        row = "".join(chars)
        lines.append(f"{FRAME_CHAR}{row}{FRAME_CHAR}" if framed else row)
    agent_count = int(markers[world.row, world.col])
    if agent_count:
        lines.append(f"{AGENT_MARKERS_KEY}: {agent_count}")
    if hidden:
        lines.append(f"{MARKERS_KEY}: {' '.join(hidden)}")
    return "\n".join(lines) + "\n"


def load_kworld(path: str | os.PathLike[str]) -> World:
    """Read and parse the `.kworld` file at `path`; errors name the file."""
    name = os.fspath(path)
    try:
        data = Path(name).read_bytes()
    except OSError as error:
        raise KarelError(f"{name}: cannot read: {error.strerror}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise KarelWorldError(
            f"not UTF-8 text (byte {error.start}); a .kworld file is plain text", filename=name
        ) from None
    return parse_kworld(text, filename=name)


def save_kworld(
    world: World, path: str | os.PathLike[str], *, framed: bool = True, parents: bool = False
) -> None:
    """Write `world` to `path` atomically: a temporary file in the same folder, then a rename.

    A reader never sees a half-written file, and a failed write leaves any old file intact.
    Rows are framed by default so that editing the file cannot silently change the world.
    """
    atomic_write_text(path, format_kworld(world, framed=framed), parents=parents)
