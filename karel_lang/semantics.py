"""Execution semantics: the settings that decide what a program does in a world (SPEC §2).

The reference implementations disagree on a handful of rules (what a blocked `move` does, how the
call budget is counted, whether a repeating WHILE loop ends the run). `Semantics` names each of
these choices once, as one frozen value, so that the reference interpreter, the compiled core,
the tasks and the CLI all run the same rules, and a result can say which rules produced it.

Counting rules shared by every setting:

- A *call* is one executed action or one condition evaluation; `REPEAT` and `not` are free.
- The call that crosses `max_calls` (call number `max_calls + 1`) still takes effect and then the
  run ends with reason BUDGET: a condition still yields its value, an action still runs, except a
  `move`, which does not move; under `blocked_move=turn_around` it turns the agent 180° instead
  (the lelis reference: the budget marks the world as crashed before the action runs, and a
  crashed world never moves but still performs the LEAPS turn-around).
- `max_actions` ends the run right after the action that brings the count to `max_actions`.
- With the loop detector on, a WHILE loop ends the run when the state at the start of one of its
  iterations (after its condition returned true: agent cell, direction and all marker counts;
  walls ignored) equals a state the same WHILE node saw at the start of an earlier iteration in
  this episode. The memory belongs to the node occurrence and persists across re-entries.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass

import numpy as np

from karel_lang.config import option
from karel_lang.errors import KarelValueError

__all__ = ["PRESETS", "BlockedMove", "InvalidMarker", "Semantics"]

# Largest marker count a cell can hold: markers are int16.
_MAX_MARKER_CAP = int(np.iinfo(np.int16).max)


class BlockedMove(enum.StrEnum):
    """What a `move` into a wall or off the grid does."""

    TURN_AROUND = "turn_around"
    """The agent stays and turns 180° (LEAPS, HPRL and the lelis paper setting)."""
    CRASH = "crash"
    """The run ends with reason CRASH; the agent does not move."""
    NOTHING = "nothing"
    """The agent stays as it is."""


class InvalidMarker(enum.StrEnum):
    """What `pickMarker` on an empty cell and `putMarker` on a cell at the cap do."""

    NOTHING = "nothing"
    """The world is unchanged (all paper settings)."""
    CRASH = "crash"
    """The run ends with reason CRASH; the world is unchanged."""


# The integer codes the compiled core reads (see `Semantics.packed`).
_BLOCKED_CODES = {BlockedMove.TURN_AROUND: 0, BlockedMove.CRASH: 1, BlockedMove.NOTHING: 2}
_INVALID_CODES = {InvalidMarker.NOTHING: 0, InvalidMarker.CRASH: 1}


@dataclass(frozen=True, slots=True)
class Semantics:
    """One complete set of execution rules. Use a preset (`lelis`, `hprl`, `leaps`) or build one.

    The defaults are the lelis paper setting (`Semantics.lelis()`).
    """

    blocked_move: BlockedMove = option(  # noqa: RUF009 - option() wraps dataclasses.field
        BlockedMove.TURN_AROUND,
        "what a move into a wall does: turn_around (180°), crash (end the run) or nothing",
        choices=tuple(BlockedMove),
    )
    invalid_marker: InvalidMarker = option(  # noqa: RUF009 - option() wraps dataclasses.field
        InvalidMarker.NOTHING,
        "what pickMarker on 0 / putMarker at the cap does: nothing or crash",
        choices=tuple(InvalidMarker),
    )
    marker_cap: int = option(
        10, "most markers a cell can hold; putMarker there is invalid (lelis 10, hprl 1 or 2)"
    )
    max_calls: int = option(
        10_000,
        "call budget per (sub-)program: actions + condition evaluations; the crossing call "
        "still runs, then the run ends",
    )
    max_actions: int | None = option(
        None, "actions per (sub-)program after which the run ends (None: no limit; hprl 100)"
    )
    loop_detector: bool = option(
        True,
        "end the run when a WHILE loop starts an iteration in a state it has started one in "
        "before (lelis)",
    )
    # The integer form the compiled core reads; derived, so not part of equality or hashing.
    packed: np.ndarray = dataclasses.field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "blocked_move", BlockedMove(self.blocked_move))
        except ValueError:
            raise KarelValueError(
                f"blocked_move must be one of {', '.join(BlockedMove)}, got {self.blocked_move!r}"
            ) from None
        try:
            object.__setattr__(self, "invalid_marker", InvalidMarker(self.invalid_marker))
        except ValueError:
            raise KarelValueError(
                f"invalid_marker must be one of {', '.join(InvalidMarker)}, "
                f"got {self.invalid_marker!r}"
            ) from None
        object.__setattr__(
            self, "marker_cap", _check_int("marker_cap", self.marker_cap, 1, _MAX_MARKER_CAP)
        )
        object.__setattr__(self, "max_calls", _check_int("max_calls", self.max_calls, 1, None))
        if self.max_actions is not None:
            object.__setattr__(
                self, "max_actions", _check_int("max_actions", self.max_actions, 1, None)
            )
        if not isinstance(self.loop_detector, (bool, np.bool_)):
            raise KarelValueError(
                f"loop_detector must be True or False, got {self.loop_detector!r}"
            )
        object.__setattr__(self, "loop_detector", bool(self.loop_detector))
        packed = np.array(
            [
                _BLOCKED_CODES[self.blocked_move],
                _INVALID_CODES[self.invalid_marker],
                self.marker_cap,
                self.max_calls,
                -1 if self.max_actions is None else self.max_actions,
                int(self.loop_detector),
            ],
            dtype=np.int64,
        )
        packed.flags.writeable = False
        object.__setattr__(self, "packed", packed)

    # -- presets ---------------------------------------------------------------------------

    @classmethod
    def lelis(cls) -> Semantics:
        """Carvalho, Tjhia & Lelis (ICLR 2024): 10,000 calls, cap 10, WHILE repeat detector."""
        return cls(
            blocked_move=BlockedMove.TURN_AROUND,
            invalid_marker=InvalidMarker.NOTHING,
            marker_cap=10,
            max_calls=10_000,
            max_actions=None,
            loop_detector=True,
        )

    @classmethod
    def hprl(cls, marker_cap: int = 1) -> Semantics:
        """HPRL (ICML 2023): 500 calls and 100 actions per sub-program; cap 1 (2 for TopOff,
        DoorKey, Seeder). The reference also counts statements as calls; counting actions and
        conditions is the accepted approximation (SPEC §2)."""
        return cls(
            blocked_move=BlockedMove.TURN_AROUND,
            invalid_marker=InvalidMarker.NOTHING,
            marker_cap=marker_cap,
            max_calls=500,
            max_actions=100,
            loop_detector=False,
        )

    @classmethod
    def leaps(cls) -> Semantics:
        """LEAPS (NeurIPS 2021): its executor's 220-call limit (statements included there),
        cap 10 (the 16-channel layout's counts 0..10), no loop detector."""
        return cls(
            blocked_move=BlockedMove.TURN_AROUND,
            invalid_marker=InvalidMarker.NOTHING,
            marker_cap=10,
            max_calls=220,
            max_actions=None,
            loop_detector=False,
        )

    @classmethod
    def preset(cls, name: str) -> Semantics:
        """The preset called `name` (`lelis`, `hprl`, `leaps`)."""
        try:
            return PRESETS[name]()
        except KeyError:
            raise KarelValueError(
                f"unknown semantics {name!r}; choose one of {', '.join(PRESETS)}"
            ) from None

    def replace(self, **changes: object) -> Semantics:
        """A copy with some settings changed (validated like a new value)."""
        return dataclasses.replace(self, **changes)

    def describe(self) -> str:
        """One line naming every setting, for logs and the CLI."""
        actions = "none" if self.max_actions is None else str(self.max_actions)
        return (
            f"blocked_move={self.blocked_move} invalid_marker={self.invalid_marker} "
            f"marker_cap={self.marker_cap} max_calls={self.max_calls} max_actions={actions} "
            f"loop_detector={'on' if self.loop_detector else 'off'}"
        )


def _check_int(name: str, value: object, low: int, high: int | None) -> int:
    """`value` as a Python int, or a KarelValueError saying which range it must be in."""
    if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)):
        raise KarelValueError(f"{name} must be an integer, got {value!r}")
    if value < low or (high is not None and value > high):
        bound = f"at least {low}" if high is None else f"in {low}..{high}"
        raise KarelValueError(f"{name} must be {bound}, got {value}")
    return int(value)


PRESETS = {"lelis": Semantics.lelis, "hprl": Semantics.hprl, "leaps": Semantics.leaps}
