"""The settings of the program dataset generator (SPEC §4), in one frozen, typed value.

Every field is one setting of HPRL's improved generator (NTURobotLearningLab/HPRL
`karel_env/generator_option_key2door.py`; the defaults are its values) or of how we lay the
work out in chunks. Where we read the reference differently from SPEC §4's wording, the field
says so (`token_limit`, `max_calls`, `unchanged`).

Two modes (`cover_branches`). The default is the mode HPRL's generator really runs:
`cover_all_branches_in_demos=True` (its flag is declared `type=bool`, so any value given on
its command line is true): demonstrations run under the branch tracer's executor
(`dsl_parse_and_trace.py`, 500 statement calls), keep being drawn until they cover every
branch of the program (a try is kept when it adds coverage, or once all is covered), a
demonstration may have no action or end where it started, and a program whose 10
demonstrations do not come together within 100 tries is dropped. `cover_branches=False` is the
project's earlier recipe (`dsl.run`'s mode of the same script, with the budget counted as
actions + conditions): every try of 2..50 states whose end state differs from its start is
kept. The content of a dataset depends on every
field except `n`, which only says how many programs to keep (a smaller `n` gives a prefix of a
larger one), and `compression` and `reference_groups`, which change the files' bytes only.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass
from typing import Any

from karel_lang.config import option
from karel_lang.errors import KarelValueError
from karel_lang.semantics import BlockedMove, Counting, InvalidMarker, MarkerRule, Semantics

__all__ = ["DatasetConfig", "UnchangedRule"]


class UnchangedRule(enum.StrEnum):
    """How "meaningless" executions (end state == start state) are dropped."""

    DEMO = "demo"
    """The reference generator: a demonstration whose end state equals its start state is
    rejected like a failed one (it counts as a try); a program needs 10 demonstrations that
    each change the state. Such programs are then never kept (SPEC §4's rule follows)."""
    PROGRAM = "program"
    """SPEC §4's wording read literally: demonstrations are collected regardless, and the
    program is dropped when none of its 10 demonstrations changes the state."""


@dataclass(frozen=True, slots=True)
class DatasetConfig:
    """How `karel dataset` generates programs and their demonstrations.

    The defaults reproduce HPRL's dataset (SPEC §4): the hprl dataset sampler, the rewrite and
    filter rules, 10 demonstrations of 2..50 states from random 8×8 states, executed with a
    blocked move ending the demonstration as an error.
    """

    n: int = option(1000, "programs to keep")
    seed: int = option(
        0, "random seed: the dataset is a function of the seed and the settings", minimum=0
    )
    chunk_size: int = option(
        2000,
        "programs per chunk file (each chunk is generated from its own seed, so the dataset "
        "depends on this setting)",
    )
    lag: int = option(
        4,
        "chunk k skips the programs that chunks 0..k-lag hold (so it starts once those are "
        "finished; up to lag chunks run in parallel); the rest of the duplicates are dropped "
        "when the chunks are merged",
    )
    max_depth: int = option(6, "sampler: a statement deeper than this becomes an action")
    max_nesting: int = option(4, "sampler: a statement nested deeper than this becomes an action")
    token_limit: int = option(
        40,
        "keep programs of fewer tokens than this (the reference generator keeps <= 40, its "
        "loaders then drop the 40-token ones)",
    )
    max_repeat: int = option(
        9, "drop programs whose longest repeated token substring is at least this long"
    )
    height: int = option(8, "rows of the random demonstration states (border included)")
    width: int = option(8, "columns of the random demonstration states (border included)")
    wall_prob: float = option(0.15, "probability that an inner cell of a start state is a wall")
    marker_prob: float = option(0.15, "probability that a free cell of a start state has a marker")
    demos: int = option(10, "demonstrations per program")
    max_tries: int = option(100, "start states tried per program before it is dropped")
    min_states: int = option(2, "shortest demonstration kept, in states (start state included)")
    max_states: int = option(50, "longest demonstration kept, in states (start state included)")
    cover_branches: bool = option(
        True,
        "HPRL's real mode (cover_all_branches_in_demos=True): draw demonstrations until they "
        "cover every branch, under the tracer's 500-statement budget; --no-cover-branches: "
        "the earlier recipe (2..50-state demonstrations that change the state, 220 calls)",
    )
    max_calls: int | None = option(
        None,
        "call budget of one demonstration; a demonstration that exhausts it is an error "
        "(default: the mode's reference budget: 500 statement calls with cover_branches, as "
        "dsl_parse_and_trace.py counts; else 220 actions + conditions, the earlier recipe's "
        "reading of dsl.run's 220 statement calls)",
    )
    unchanged: UnchangedRule = option(  # noqa: RUF009 - option() wraps dataclasses.field
        UnchangedRule.DEMO,
        "without cover_branches: demo: reject each demonstration that leaves the state "
        "unchanged (the reference generator); program: drop a program only when all its "
        "demonstrations do (cover_branches has no such rule)",
        choices=tuple(UnchangedRule),
    )
    train_fraction: float = option(0.85, "share of programs in the training split")
    reference_groups: bool = option(
        False,
        "also write HPRL's per-program HDF5 groups (its own loader reads them; our loader "
        "reads either way): files only, the content is the same, and about 0.7 ms more per "
        "program",
    )
    compression: int = option(
        1,
        "gzip level 0..9 for the bulky arrays (demonstration states and actions; 0: none, as "
        "the reference writes; h5py and HPRL's loader read either); files only, the content "
        "is the same",
        minimum=0,
        maximum=9,
    )

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "unchanged", UnchangedRule(self.unchanged))
        except ValueError:
            raise KarelValueError(
                f"unchanged must be one of {', '.join(UnchangedRule)}, got {self.unchanged!r}"
            ) from None
        _check_int("n", self.n, 1)
        _check_int("seed", self.seed, 0)
        _check_int("chunk_size", self.chunk_size, 1)
        _check_int("lag", self.lag, 1)
        _check_int("max_depth", self.max_depth, 0)
        _check_int("max_nesting", self.max_nesting, 0)
        # `DEF run m( action m)` has 5 tokens: a smaller limit keeps nothing.
        _check_int("token_limit", self.token_limit, 6)
        _check_int("max_repeat", self.max_repeat, 1)
        _check_int("height", self.height, 3)
        _check_int("width", self.width, 3)
        _check_int("demos", self.demos, 1)
        _check_int("max_tries", self.max_tries, self.demos)
        _check_int("min_states", self.min_states, 2)
        _check_int("max_states", self.max_states, self.min_states)
        if not isinstance(self.reference_groups, bool):
            raise KarelValueError(
                f"reference_groups must be True or False, got {self.reference_groups!r}"
            )
        if not isinstance(self.cover_branches, bool):
            raise KarelValueError(
                f"cover_branches must be True or False, got {self.cover_branches!r}"
            )
        if self.max_calls is not None:
            _check_int("max_calls", self.max_calls, 1)
        _check_int("compression", self.compression, 0)
        if self.compression > 9:
            raise KarelValueError(f"compression is a gzip level 0..9, got {self.compression}")
        for name in ("wall_prob", "marker_prob"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not 0.0 <= value < 1.0:
                raise KarelValueError(f"{name} must be a probability in [0, 1), got {value!r}")
        if not isinstance(self.train_fraction, (int, float)) or not (
            0.0 < self.train_fraction < 1.0
        ):
            raise KarelValueError(
                f"train_fraction must be strictly between 0 and 1, got {self.train_fraction!r}"
            )

    @property
    def call_budget(self) -> int:
        """`max_calls`, or the mode's reference budget (500 with cover_branches, else 220)."""
        if self.max_calls is not None:
            return self.max_calls
        return 500 if self.cover_branches else 220

    @property
    def max_actions(self) -> int | None:
        """Actions after which a run can stop (without cover_branches: one more than a kept
        demonstration can have; with it, runs go to the end, their branches count)."""
        return None if self.cover_branches else self.max_states

    def semantics(self) -> Semantics:
        """The execution rules of a demonstration: HPRL's generator world (`karel_option.py`
        with `make_error=True`): a blocked move is an error, pick/put are clipped to 0..1
        markers, no loop detector. With cover_branches, the tracer's statement counter;
        without, actions + conditions and a stop after `max_states` actions, which already
        makes the demonstration too long, so stopping there decides exactly what running on
        would."""
        if self.cover_branches:
            return Semantics(
                blocked_move=BlockedMove.CRASH,
                invalid_marker=InvalidMarker.NOTHING,
                marker_cap=1,
                max_calls=self.call_budget,
                max_actions=None,
                loop_detector=False,
                counting=Counting.STATEMENTS,
                marker_rule=MarkerRule.CLIP,
            )
        return Semantics(
            blocked_move=BlockedMove.CRASH,
            invalid_marker=InvalidMarker.NOTHING,
            marker_cap=1,
            max_calls=self.call_budget,
            max_actions=self.max_actions,
            loop_detector=False,
        )

    def generation_settings(self) -> dict[str, Any]:
        """Every setting that decides the content of the chunks (all but `n` and
        `compression`), recorded in manifests and checked on resume."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        del values["n"], values["compression"], values["reference_groups"]
        values["unchanged"] = str(self.unchanged)
        return values

    def replace(self, **changes: Any) -> DatasetConfig:
        """A copy with some settings changed (validated like a new value)."""
        return dataclasses.replace(self, **changes)


def _check_int(name: str, value: object, low: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise KarelValueError(f"{name} must be an integer >= {low}, got {value!r}")
