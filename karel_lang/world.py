"""The Karel world: a wall grid, a marker-count grid, and the agent's cell and direction.

Coordinates are (row, col) with row 0 at the top; directions are N=0, E=1, S=2, W=3, and North
is row - 1 (SPEC §2). Cells outside the grid count as walls for movement and perception.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from karel_lang.errors import KarelValueError

__all__ = ["DIRECTION_DELTAS", "Direction", "World"]

MARKER_DTYPE = np.int16


class Direction(enum.IntEnum):
    NORTH = 0
    EAST = 1
    SOUTH = 2
    WEST = 3


# (d_row, d_col) of one step forward, indexed by direction.
DIRECTION_DELTAS = ((-1, 0), (0, 1), (1, 0), (0, -1))


@dataclass(eq=False, slots=True)
class World:
    """One Karel state. `walls` is bool (H, W); `markers` is int16 (H, W) marker counts.

    Worlds are mutable values (the interpreter updates them in place); `copy()` before running
    when the start state must be kept. `==` compares walls, markers and the agent.
    """

    walls: np.ndarray
    markers: np.ndarray
    row: int
    col: int
    direction: int

    def __post_init__(self) -> None:
        self.walls = np.asarray(self.walls, dtype=bool)
        self.markers = np.asarray(self.markers, dtype=MARKER_DTYPE)
        if self.walls.ndim != 2 or self.walls.shape != self.markers.shape:
            raise KarelValueError(
                f"walls and markers must be 2-D grids of one shape, got {self.walls.shape} and "
                f"{self.markers.shape}"
            )
        self.row, self.col, self.direction = int(self.row), int(self.col), int(self.direction)
        height, width = self.walls.shape
        if not (0 <= self.row < height and 0 <= self.col < width):
            raise KarelValueError(f"agent cell ({self.row}, {self.col}) is outside the grid")
        if self.walls[self.row, self.col]:
            raise KarelValueError(f"agent cell ({self.row}, {self.col}) is a wall")
        if self.direction not in (0, 1, 2, 3):
            raise KarelValueError(f"direction must be 0..3 (N, E, S, W), got {self.direction}")
        if (self.markers < 0).any():
            raise KarelValueError("marker counts must be non-negative")

    @classmethod
    def empty(
        cls, height: int, width: int, row: int = 1, col: int = 1, direction: int = 1,
        *, border: bool = True,
    ) -> World:  # fmt: skip
        """A grid with no markers, walled around its border when `border` is set."""
        walls = np.zeros((height, width), dtype=bool)
        if border:
            walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = True
        return cls(walls, np.zeros((height, width), dtype=MARKER_DTYPE), row, col, direction)

    @property
    def shape(self) -> tuple[int, int]:
        return self.walls.shape  # type: ignore[return-value]

    def copy(self) -> World:
        return World(self.walls.copy(), self.markers.copy(), self.row, self.col, self.direction)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, World):
            return NotImplemented
        return (
            (self.row, self.col, self.direction) == (other.row, other.col, other.direction)
            and np.array_equal(self.walls, other.walls)
            and np.array_equal(self.markers, other.markers)
        )

    __hash__ = None  # type: ignore[assignment]  # mutable
