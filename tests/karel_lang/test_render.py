"""Rendering: PNG geometry and colours, the agent's direction, GIF frames, the ASCII view."""

from __future__ import annotations

from pathlib import Path

import pytest
from PIL import Image

from karel_lang.errors import KarelValueError
from karel_lang.kworld import parse_kworld
from karel_lang.render import (
    AGENT_COLOR,
    FREE_COLOR,
    GRID_COLOR,
    MARKER_COLOR,
    WALL_COLOR,
    caption_height,
    render_ascii,
    render_frames,
    render_gif,
    render_png,
)
from karel_lang.world import DIRECTION_DELTAS, World

CELL = 48
WORLD_TEXT = "******\n*1 5 *\n* >* *\n******\nagent-markers: 0\n"


def _world(text: str = WORLD_TEXT) -> World:
    return parse_kworld(text)


def _pixel(image: Image.Image, row: float, col: float, cell: int = CELL) -> tuple[int, ...]:
    """The colour at a point given in cell units (row, col may be fractional)."""
    return image.getpixel((int(col * cell), int(row * cell)))


def test_png_size_and_file(tmp_path: Path) -> None:
    world = _world()
    image = render_png(world, cell=CELL)
    assert image.mode == "RGB"
    assert image.size == (6 * CELL + 1, 4 * CELL + 1)
    captioned = render_png(world, tmp_path / "w.png", cell=20, caption="step 1/3")
    assert captioned.size == (6 * 20 + 1, 4 * 20 + 1 + caption_height(20))
    with Image.open(tmp_path / "w.png") as reopened:
        assert reopened.format == "PNG"
        assert reopened.size == captioned.size


def test_cells_walls_grid_and_markers_have_their_colours() -> None:
    image = render_png(_world(), cell=CELL)
    assert _pixel(image, 0.5, 0.5) == WALL_COLOR
    assert _pixel(image, 2.5, 3.5) == WALL_COLOR
    assert _pixel(image, 2.5, 1.5) == FREE_COLOR  # free, no marker
    assert _pixel(image, 1.5, 1.5) == MARKER_COLOR  # one marker: a plain disc
    assert image.getpixel((2 * CELL, int(1.5 * CELL))) == GRID_COLOR  # line between cells
    # Five markers: the disc carries a printed count, so it has dark text pixels; one marker not.
    five = [
        _pixel(image, 1.5 + dy / 20, 3.5 + dx / 20) for dy in range(-3, 4) for dx in range(-3, 4)
    ]
    one = [
        _pixel(image, 1.5 + dy / 20, 1.5 + dx / 20) for dy in range(-3, 4) for dx in range(-3, 4)
    ]
    assert all(p == MARKER_COLOR for p in one)
    assert any(sum(p) < 200 for p in five)
    assert _pixel(image, 1.5 + 0.24, 3.5) == MARKER_COLOR  # disc around the digits


@pytest.mark.parametrize("direction", [0, 1, 2, 3])
def test_agent_is_a_triangle_pointing_its_direction(direction: int) -> None:
    world = _world()
    world.direction = direction
    image = render_png(world, cell=CELL)
    dr, dc = DIRECTION_DELTAS[direction]
    centre_r, centre_c = world.row + 0.5, world.col + 0.5
    assert _pixel(image, centre_r, centre_c) == AGENT_COLOR
    assert _pixel(image, centre_r + 0.28 * dr, centre_c + 0.28 * dc) == AGENT_COLOR  # toward tip
    # The triangle is wide behind the centre and narrow ahead of it.
    side_r, side_c = 0.18 * dc, 0.18 * dr  # perpendicular offset
    behind = _pixel(image, centre_r - 0.25 * dr + side_r, centre_c - 0.25 * dc + side_c)
    ahead = _pixel(image, centre_r + 0.25 * dr + side_r, centre_c + 0.25 * dc + side_c)
    assert behind == AGENT_COLOR
    assert ahead == FREE_COLOR
    assert _pixel(image, centre_r - 0.45 * dr, centre_c - 0.45 * dc) == FREE_COLOR


def test_markers_under_the_agent_show_as_a_badge() -> None:
    world = _world()  # agent at (2, 2) facing East; its badge corner is bottom-right
    plain = render_png(world, cell=CELL)
    world.markers[2, 2] = 3
    badged = render_png(world, cell=CELL)
    assert _pixel(plain, 2.8, 2.8) == FREE_COLOR
    corner = [_pixel(badged, 2.8 + dy / 24, 2.8 + dx / 24) for dy in (-2, 2) for dx in (-2, 2)]
    assert MARKER_COLOR in corner
    assert _pixel(badged, 2.5, 2.5) == AGENT_COLOR


def test_gif_has_one_frame_per_state(tmp_path: Path) -> None:
    start = _world()
    trace = [start.copy()]
    for direction in (0, 3, 2):
        state = trace[-1].copy()
        state.direction = direction
        trace.append(state)
    trace.append(trace[-1].copy())  # a no-op action: equal consecutive states stay two frames
    moved = trace[-1].copy()
    moved.col -= 1
    trace.append(moved)
    path = tmp_path / "trace.gif"
    frames = render_gif(trace, path, fps=5, cell=16)
    assert len(frames) == len(trace) == 6
    with Image.open(path) as gif:
        assert gif.format == "GIF"
        assert gif.n_frames == 6
        assert gif.info["duration"] == 200
        assert gif.info["loop"] == 0
        assert gif.size == (6 * 16 + 1, 4 * 16 + 1 + caption_height(16))


def test_frames_validate_their_input() -> None:
    world = _world()
    with pytest.raises(KarelValueError, match="at least one world"):
        render_frames([])
    with pytest.raises(KarelValueError, match="one shape"):
        render_frames([world, World.empty(3, 3)])
    with pytest.raises(KarelValueError, match="one caption per world"):
        render_frames([world, world], captions=["only one"])
    assert len(render_frames([world, world], captions=["a", "b"], cell=8)) == 2
    with pytest.raises(KarelValueError, match="fps"):
        render_gif([world], "unused.gif", fps=0)
    with pytest.raises(KarelValueError, match="cell"):
        render_png(world, cell=4)


def test_ascii_view_of_a_known_world() -> None:
    world = _world("******\n*1 M *\n* <* *\n******\nagent-markers: 2\nmarkers: 0,0=1\n")
    assert render_ascii(world) == (
        "+------+\n"
        "|******|\n"
        "|*1 M *|\n"
        "|* <* *|\n"
        "|******|\n"
        "+------+\n"
        "agent at row 2, col 2, facing West, 2 markers here\n"
        "markers: 0,0=1\n"
    )
    world.markers[2, 2] = 1
    assert "facing West, 1 marker here\n" in render_ascii(world)
