"""Random demonstration start states, drawn in blocks with numpy.

Each state has the distribution of HPRL's `KarelStateGenerator.generate_single_state` (and of
`karel_lang.world.random_world`, which follows it call for call): every cell is a wall with
probability `wall_prob`, then the border is walled; the agent's cell is drawn uniformly over
the grid, again while it is a wall, then its direction uniformly; every free cell holds one
marker with probability `marker_prob` (the agent's cell included).

`random_world` costs ~20 µs a state in Python; a program may try 100 states and a dataset needs
tens of millions, so `WorldStream` draws thousands at once (~1 µs a state) and hands them out
in order. The draws differ from `random_world`'s, the distribution does not (the tests compare
the two); reproducing the reference's own random stream is impossible anyway, since its
program sampler draws from another stream in another way.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from karel_lang.errors import KarelValueError
from karel_lang.interpreter import WorldBatch
from karel_lang.world import MARKER_DTYPE

__all__ = ["WorldStream", "random_start_states", "valid_batch"]


def random_start_states(
    rng: np.random.Generator,
    count: int,
    height: int = 8,
    width: int = 8,
    *,
    wall_prob: float = 0.15,
    marker_prob: float = 0.15,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`count` random start states: walls bool (B, H, W), markers int16 (B, H, W), agent int64
    (B, 3) = (row, col, direction)."""
    if count < 0:
        raise KarelValueError(f"count must be >= 0, got {count}")
    if height < 3 or width < 3:
        raise KarelValueError(
            f"a bordered grid needs at least 3×3 cells to leave room for the agent, got "
            f"{height}×{width}"
        )
    walls = rng.random((count, height, width)) > 1.0 - wall_prob
    walls[:, 0, :] = walls[:, -1, :] = walls[:, :, 0] = walls[:, :, -1] = True
    # A grid walled all over (probability wall_prob ** inner cells) has no place for the agent;
    # the reference would loop forever there, we draw that grid again.
    blocked = walls.all(axis=(1, 2))
    while blocked.any():
        redraw = rng.random((int(blocked.sum()), height, width)) > 1.0 - wall_prob
        redraw[:, 0, :] = redraw[:, -1, :] = redraw[:, :, 0] = redraw[:, :, -1] = True
        walls[blocked] = redraw
        blocked = walls.all(axis=(1, 2))
    # The agent's cell as the reference draws it: a uniform cell of the grid, again while it
    # is a wall (all worlds at once, then the ones that hit a wall); then a uniform direction.
    agent = np.empty((count, 3), dtype=np.int64)
    pending = np.arange(count)
    while pending.size:
        rows = rng.integers(0, height, size=pending.size)
        cols = rng.integers(0, width, size=pending.size)
        free = ~walls[pending, rows, cols]
        agent[pending[free], 0] = rows[free]
        agent[pending[free], 1] = cols[free]
        pending = pending[~free]
    agent[:, 2] = rng.integers(0, 4, size=count)
    markers = ((rng.random((count, height, width)) > 1.0 - marker_prob) & ~walls).astype(
        MARKER_DTYPE
    )
    return walls, markers, agent


class WorldStream:
    """An endless, seeded sequence of start states, read `peek` then `advance`.

    A program looks at the next `max_tries` states and then consumes only as many as the
    reference generator would have tried (up to its last needed demonstration, or all of them
    when it fails), so the states a program sees do not depend on how its execution is staged.
    """

    def __init__(
        self,
        rng: np.random.Generator | None,
        height: int = 8,
        width: int = 8,
        *,
        wall_prob: float = 0.15,
        marker_prob: float = 0.15,
        block: int = 4096,
    ) -> None:
        self._rng = rng
        self._shape = (height, width)
        self._probs = (wall_prob, marker_prob)
        self._block = block
        self._walls = np.zeros((0, height, width), dtype=bool)
        self._markers = np.zeros((0, height, width), dtype=MARKER_DTYPE)
        self._agent = np.zeros((0, 3), dtype=np.int64)
        self._position = 0
        self.consumed = 0
        """States handed out so far (advanced past)."""

    @classmethod
    def replay(cls, walls: np.ndarray, markers: np.ndarray, agent: np.ndarray) -> WorldStream:
        """A finite stream of the given states (validated as a `WorldBatch`), in order."""
        batch = WorldBatch(walls, markers, agent)
        height, width = batch.shape
        stream = cls(None, height, width)
        stream._walls, stream._markers, stream._agent = batch.walls, batch.markers, batch.agent
        return stream

    def _ensure(self, count: int) -> None:
        available = self._walls.shape[0] - self._position
        if available >= count:
            return
        if self._rng is None:
            raise KarelValueError(
                f"this replayed stream has {available} states left but {count} are needed; "
                "give it at least max_tries states per program"
            )
        fresh = random_start_states(
            self._rng,
            max(self._block, count - available),
            *self._shape,
            wall_prob=self._probs[0],
            marker_prob=self._probs[1],
        )
        WorldBatch(*fresh)  # validate the block once; `batch` hands out slices of it
        start = self._position
        self._walls = np.concatenate([self._walls[start:], fresh[0]])
        self._markers = np.concatenate([self._markers[start:], fresh[1]])
        self._agent = np.concatenate([self._agent[start:], fresh[2]])
        self._position = 0

    def peek(self, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The next `count` states (walls, markers, agent), without consuming them."""
        self._ensure(count)
        span = slice(self._position, self._position + count)
        return self._walls[span], self._markers[span], self._agent[span]

    def advance(self, count: int) -> None:
        """Consume `count` states (at most as many as the last `peek` showed)."""
        self._ensure(count)
        self._position += count
        self.consumed += count

    def batch(self, start: int, stop: int) -> WorldBatch:
        """States `start..stop-1` of the next ones (relative to the read position) as a batch."""
        self._ensure(stop)
        span = slice(self._position + start, self._position + stop)
        return valid_batch(self._walls[span], self._markers[span], self._agent[span])


_BATCH_FIELDS = tuple(f.name for f in dataclasses.fields(WorldBatch))


def valid_batch(walls: np.ndarray, markers: np.ndarray, agent: np.ndarray) -> WorldBatch:
    """A `WorldBatch` of arrays taken (by slicing or row selection) from arrays that already
    passed `WorldBatch`'s validation, without validating them again.

    Validation costs ~20 µs a batch and a dataset program runs ~3 batches, a tenth of its
    whole cost; rows of validated, C-contiguous arrays are valid and C-contiguous. Should
    `WorldBatch` ever hold more than these three arrays, this falls back to the constructor.
    """
    if _BATCH_FIELDS != ("walls", "markers", "agent"):
        return WorldBatch(walls, markers, agent)
    batch = object.__new__(WorldBatch)
    object.__setattr__(batch, "walls", walls)
    object.__setattr__(batch, "markers", markers)
    object.__setattr__(batch, "agent", agent)
    return batch
