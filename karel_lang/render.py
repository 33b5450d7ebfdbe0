"""Pictures of worlds: PNG images, animated GIFs of traces, and an ASCII view for terminals.

The images are meant to be read at a glance: free cells light, walls filled dark, grid lines
between cells, markers as amber discs with their count printed when above one, and the agent as
a blue triangle pointing where it faces. A marker count under the agent shows as a small amber
badge in a corner the triangle leaves free. Markers under walls are not drawn (the ASCII view
and the `.kworld` text list them).

Geometry, which tests rely on: a world of H×W cells at `cell` pixels per cell is an image of
`W*cell + 1` by `H*cell + 1` pixels (grid lines at multiples of `cell`, both outer edges
included), plus a caption strip of `caption_height(cell)` pixels at the bottom when a caption
is drawn. Cell (row, col) spans x in [col*cell, (col+1)*cell], y in [row*cell, (row+1)*cell].
"""

from __future__ import annotations

import functools
import io
import math
import os
from collections.abc import Callable, Sequence

from PIL import Image, ImageDraw, ImageFont

from karel_lang.errors import KarelValueError
from karel_lang.fileio import atomic_write_bytes
from karel_lang.kworld import FRAME_CHAR, format_kworld
from karel_lang.world import Direction, World

__all__ = [
    "AGENT_COLOR",
    "DEFAULT_CELL",
    "FREE_COLOR",
    "GRID_COLOR",
    "MARKER_COLOR",
    "WALL_COLOR",
    "caption_height",
    "render_ascii",
    "render_frames",
    "render_gif",
    "render_png",
]

DEFAULT_CELL = 32
MIN_CELL = 8

FREE_COLOR = (250, 248, 240)
WALL_COLOR = (58, 62, 70)
GRID_COLOR = (176, 176, 170)
MARKER_COLOR = (236, 150, 32)
MARKER_OUTLINE = (150, 86, 10)
MARKER_TEXT = (32, 24, 8)
AGENT_COLOR = (34, 96, 204)
AGENT_OUTLINE = (12, 34, 84)
CAPTION_BACKGROUND = (236, 236, 232)
CAPTION_TEXT = (30, 30, 30)

# The agent triangle facing East in unit cell coordinates (x right, y down); other directions
# rotate it about the cell centre. Its centroid is left of the centre, but the centre pixel is
# inside it for every direction.
_TRIANGLE_EAST = ((0.86, 0.5), (0.2, 0.2), (0.2, 0.8))
# Corner (unit coordinates) of the badge for markers under the agent: beside the tip, clear of
# the triangle whichever way it points.
_BADGE_CENTRE = {
    Direction.NORTH: (0.8, 0.2),
    Direction.EAST: (0.8, 0.8),
    Direction.SOUTH: (0.2, 0.8),
    Direction.WEST: (0.2, 0.2),
}
_MARKER_RADIUS = 0.3
_BADGE_RADIUS = 0.17


def caption_height(cell: int) -> int:
    """Height in pixels of the caption strip under a grid drawn at `cell` pixels per cell."""
    return max(16, cell // 2 + 4)


@functools.lru_cache(maxsize=32)
def _font(size: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    """Pillow's bundled font at `size` pixels (a fixed bitmap font where FreeType is missing)."""
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, ValueError, OSError, ImportError):  # pragma: no cover - old or no FreeType
        return ImageFont.load_default()


# The largest image a render may make (PIL's own decompression-bomb limit is ~179M pixels).
MAX_PIXELS = 100_000_000


def _check_cell(cell: int) -> None:
    if isinstance(cell, bool) or not isinstance(cell, int) or cell < MIN_CELL:
        raise KarelValueError(f"cell is a pixel size of at least {MIN_CELL}, got {cell!r}")


def _check_size(height: int, width: int, cell: int) -> None:
    pixels = (height * cell + 1) * (width * cell + 1)
    if pixels > MAX_PIXELS:
        raise KarelValueError(
            f"a {height}x{width} world at {cell} pixels a cell is a {pixels:,}-pixel image, "
            f"more than {MAX_PIXELS:,}: use a smaller --cell"
        )


def _centred_text(
    draw: ImageDraw.ImageDraw,
    centre: tuple[float, float],
    text: str,
    size: int,
    fill: tuple[int, int, int],
) -> None:
    font = _font(size)
    left, top, right, bottom = draw.textbbox((0, 0), text, font=font)
    x = centre[0] - (left + right) / 2
    y = centre[1] - (top + bottom) / 2
    draw.text((x, y), text, fill=fill, font=font)


def _disc(
    draw: ImageDraw.ImageDraw,
    centre: tuple[float, float],
    radius: float,
    count: int,
    cell: int,
    text_size: int,
) -> None:
    cx, cy = centre
    draw.ellipse(
        (cx - radius, cy - radius, cx + radius, cy + radius),
        fill=MARKER_COLOR,
        outline=MARKER_OUTLINE,
        width=max(1, cell // 24),
    )
    if count > 1 and text_size >= 6:
        _centred_text(draw, centre, str(count), text_size, MARKER_TEXT)


def _triangle(direction: int, x0: int, y0: int, cell: int) -> list[tuple[float, float]]:
    """The agent triangle's corners in pixels for the cell whose top-left corner is (x0, y0)."""
    angle = direction * math.pi / 2 - math.pi / 2  # East is 0; N, E, S, W turn clockwise
    cos, sin = math.cos(angle), math.sin(angle)
    points = []
    for ux, uy in _TRIANGLE_EAST:
        dx, dy = ux - 0.5, uy - 0.5
        rx, ry = dx * cos - dy * sin, dx * sin + dy * cos
        points.append((x0 + (0.5 + rx) * cell, y0 + (0.5 + ry) * cell))
    return points


def _save(path: str | os.PathLike[str], write: Callable[[io.BytesIO], None]) -> None:
    """Encode an image in memory, then write it atomically to `path` (whose folder must exist),
    so a failed write leaves no half image and names the file in a KarelError."""
    buffer = io.BytesIO()
    write(buffer)
    atomic_write_bytes(path, buffer.getvalue(), parents=False)


def render_png(
    world: World,
    path: str | os.PathLike[str] | None = None,
    *,
    cell: int = DEFAULT_CELL,
    caption: str | None = None,
) -> Image.Image:
    """Draw `world` as an RGB image (geometry in the module docstring); save it as PNG at `path`.

    `caption` adds a strip of text below the grid (the GIF renderer uses it for step numbers).
    Returns the image, so callers can compose or inspect it without a file.
    """
    _check_cell(cell)
    height, width = world.shape
    _check_size(height, width, cell)
    grid_w, grid_h = width * cell + 1, height * cell + 1
    strip = caption_height(cell) if caption is not None else 0
    image = Image.new("RGB", (grid_w, grid_h + strip), FREE_COLOR)
    draw = ImageDraw.Draw(image)

    for r in range(height):
        for c in range(width):
            if world.walls[r, c]:
                draw.rectangle(
                    (c * cell, r * cell, (c + 1) * cell, (r + 1) * cell), fill=WALL_COLOR
                )
    for c in range(width + 1):
        draw.line((c * cell, 0, c * cell, grid_h - 1), fill=GRID_COLOR)
    for r in range(height + 1):
        draw.line((0, r * cell, grid_w - 1, r * cell), fill=GRID_COLOR)

    text_size = max(6, round(cell * 0.38))
    for r in range(height):
        for c in range(width):
            count = int(world.markers[r, c])
            if count == 0 or world.walls[r, c] or (r, c) == (world.row, world.col):
                continue
            centre = ((c + 0.5) * cell, (r + 0.5) * cell)
            _disc(draw, centre, _MARKER_RADIUS * cell, count, cell, text_size)

    x0, y0 = world.col * cell, world.row * cell
    draw.polygon(
        _triangle(world.direction, x0, y0, cell),
        fill=AGENT_COLOR,
        outline=AGENT_OUTLINE,
        width=max(1, cell // 20),
    )
    under = int(world.markers[world.row, world.col])
    if under:
        ux, uy = _BADGE_CENTRE[Direction(world.direction)]
        badge_text = max(6, round(cell * 0.24))
        _disc(draw, (x0 + ux * cell, y0 + uy * cell), _BADGE_RADIUS * cell, under, cell, badge_text)

    if caption is not None:
        draw.rectangle((0, grid_h, grid_w - 1, grid_h + strip - 1), fill=CAPTION_BACKGROUND)
        font = _font(max(8, strip - 6))
        left, top, _right, bottom = draw.textbbox((0, 0), caption, font=font)
        draw.text(
            (4 - left, grid_h + (strip - (bottom - top)) / 2 - top),
            caption,
            fill=CAPTION_TEXT,
            font=font,
        )
    if path is not None:
        _save(path, lambda out: image.save(out, format="PNG"))
    return image


def render_frames(
    worlds: Sequence[World],
    *,
    cell: int = DEFAULT_CELL,
    captions: Sequence[str] | None = None,
) -> list[Image.Image]:
    """One image per world of a trace, all of one size; default captions `step i/n`."""
    if len(worlds) == 0:
        raise KarelValueError("a trace to render needs at least one world")
    shapes = {world.shape for world in worlds}
    if len(shapes) > 1:
        raise KarelValueError(
            f"every world of a trace must have one shape to animate, got {sorted(shapes)}"
        )
    if captions is None:
        last = len(worlds) - 1
        captions = [f"step {i}/{last}" for i in range(len(worlds))]
    elif len(captions) != len(worlds):
        raise KarelValueError(
            f"give one caption per world: {len(captions)} captions for {len(worlds)} worlds"
        )
    return [
        render_png(world, cell=cell, caption=text)
        for world, text in zip(worlds, captions, strict=True)
    ]


def render_gif(
    worlds: Sequence[World],
    path: str | os.PathLike[str],
    *,
    fps: float = 4.0,
    cell: int = DEFAULT_CELL,
    captions: Sequence[str] | None = None,
    loop: int = 0,
) -> list[Image.Image]:
    """Animate a trace (the states in order) as a GIF at `path`; returns the frames.

    Each frame carries a caption, by default its step number, which also keeps two equal
    consecutive states (a no-op action) as two frames: GIF writers merge identical frames.
    `loop=0` repeats forever; `loop=n` plays n + 1 times.
    """
    if not (isinstance(fps, int | float) and fps > 0):
        raise KarelValueError(f"fps must be a positive number of frames per second, got {fps!r}")
    frames = render_frames(worlds, cell=cell, captions=captions)
    _save(
        path,
        lambda out: frames[0].save(
            out,
            format="GIF",
            save_all=True,
            append_images=frames[1:],
            duration=max(1, round(1000 / fps)),
            loop=loop,
        ),
    )
    return frames


def render_ascii(world: World) -> str:
    """A terminal view: the framed `.kworld` grid inside a `+---+` box, then the agent's state.

    The grid characters are the `.kworld` ones; the lines after the box say where the agent is,
    where it faces, how many markers lie under it, and any counts the grid cannot show.
    """
    text = format_kworld(world, framed=True)
    grid = [line for line in text.splitlines() if line.startswith(FRAME_CHAR)]
    extra = [line for line in text.splitlines() if not line.startswith(FRAME_CHAR)]
    rule = "+" + "-" * world.shape[1] + "+"
    under = int(world.markers[world.row, world.col])
    status = (
        f"agent at row {world.row}, col {world.col}, facing "
        f"{Direction(world.direction).name.title()}, {under} marker{'s' * (under != 1)} here"
    )
    hidden = [line for line in extra if not line.startswith("agent-markers")]
    return "\n".join([rule, *grid, rule, status, *hidden]) + "\n"
