"""Compositional hill climbing (`chc`): hill climbing over sequences of 1..H programs.

The search state is a sequence of programs run one after the other, each from the world the
previous one left (H = `horizon`, 5 by default: HPRL's meta-policy horizon). How the sequence
is scored depends on the suite (`composition`):

- `sequence` (the default on every suite but lelis): a `ComposedProgram`, which the interpreter
  runs program by program with fresh budget counters for each (HPRL's 500 calls per
  sub-program), exactly as HPRL's meta environment (`rl.hprl.meta_env`) runs the sub-programs
  its policy decodes: the return of the composed program is the sum of the macro rewards of an
  episode with these sub-programs. A sequence of one program is scored as that program.
- `concatenate` (the default on lelis): one ordinary program whose body is the bodies of the
  sequence one after the other, so the whole sequence shares the one program budget (10,000
  calls) and results stay comparable with HC's. Each program of the sequence keeps HC's limits
  (depth 4, sequences of 6, 45 tokens), so the concatenation keeps depth 4 but may hold up to
  H·45 tokens and H·6 top-level statements: outside lelis's size limits, unless
  `whole_limits` rejects every neighbour whose concatenation breaks them (then the search
  space is HC's own, split into parts).

One climb is HC's (`synth.hill_climbing`): draw up to k neighbours, evaluate them in order
through the shared budgeted evaluator, move to the first strictly better one; when none is
better, restart (from the next given or seeded start, else from `restart_programs` fresh
programs). k is fixed or follows SHC's schedule (`schedule = llm-gs`). A neighbour is one move:

- mutate (probability 1 - the others): HC's neighbourhood applied to one program of the
  sequence (one node replaced by a fresh subtree within the limits), the program chosen
  uniformly or by credit (`program_choice`);
- append a fresh random program (`p_append`; only below H programs);
- delete one program (`p_delete`; only above one program);
- swap two different programs (`p_swap`; only above one program);
- duplicate one program, chosen uniformly: a copy goes right after it (`p_duplicate`, 0 by
  default; only below H programs). Where each program has its own budget (`sequence`), a copy
  carries on what the original did when the budget ran out: a wall follower that cleans half of
  CleanHouse in 500 calls cleans all of it run five times, but the climb would have to find the
  same program five times over by mutation.

A move that does not apply to the current length gives its probability to mutate, and with one
program and no other move applicable nothing but HC's own draws are made, so `chc` with
`horizon = 1` is `hc` draw for draw.

When the compositional moves are drawn (`compose`): `always`, or `when-stuck`: a climb mutates
only (as HC does) until an iteration of k neighbours finds nothing better; where HC would then
restart, one more iteration from the same sequence draws every move, and only when that one
fails too does the climb restart. Any improvement goes back to mutating only. A `when-stuck`
climb from one program is therefore HC's climb draw for draw up to HC's first restart: on a task
HC solves within one climb, `chc` spends exactly HC's evaluations.

Credit: the program after which the return stopped rising. With R_i the return of the first i
programs (R_0 = 0), it is the last program of the first run of rises R_0 < R_1 < ... < R_j
(the first program when R_1 <= 0). The prefix returns are evaluated through the budgeted
evaluator (so they count, H - 1 at most per accepted move) once per current sequence; a
prefix that scores higher than the whole sequence becomes the current sequence.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from karel_lang.ast import ComposedProgram, Program
from karel_lang.config import option
from karel_lang.errors import KarelError
from karel_lang.metrics import measure
from karel_lang.parser import parse
from karel_lang.printer import to_line
from synth.api import AnyProgram
from synth.hill_climbing import ScheduledHillClimbing, scheduled_k
from synth.neighbourhood import ProgramNeighbourhood

__all__ = ["COMPOSITIONS", "CompositionalHillClimbing", "Sequence", "assemble"]

Sequence = tuple[Program, ...]
"""The search state: 1..H programs."""

COMPOSITIONS = ("auto", "sequence", "concatenate")
_SCHEDULES = ("fixed", "llm-gs")
_COMPOSE = ("always", "when-stuck")
_CHOICES = ("uniform", "credit")


def assemble(parts: Sequence, composition: str) -> AnyProgram:
    """The program a sequence is scored as: a composed program (`sequence`; one program as
    itself) or one program with the bodies concatenated (`concatenate`)."""
    if len(parts) == 1:
        return parts[0]
    if composition == "sequence":
        return ComposedProgram(parts)
    if composition == "concatenate":
        return Program(tuple(stmt for part in parts for stmt in part.body))
    raise KarelError(f"composition must be sequence or concatenate, got {composition!r}")


def credited(prefix_returns: list[float]) -> int:
    """The 0-based index of the program after which the return stopped rising, given the
    returns R_1..R_n of the sequence's prefixes (R_0 = 0)."""
    index, previous = 0, 0.0
    for i, value in enumerate(prefix_returns):
        if value <= previous:
            break
        index, previous = i, value
    return index


class CompositionalHillClimbing(ScheduledHillClimbing):
    """Hill climbing over sequences of programs (see the module docstring)."""

    name = "chc"

    @dataclass(frozen=True)
    class Config(ScheduledHillClimbing.Config):
        schedule: str = option(
            "fixed",
            "neighbourhood size per climb: fixed (k) or llm-gs (SHC's start_k -> end_k)",
            choices=_SCHEDULES,
        )
        horizon: int = option(5, "at most this many programs in a sequence (HPRL's 5)", minimum=1)
        composition: str = option(
            "auto",
            "how a sequence is scored: sequence (a composed program, a budget per program), "
            "concatenate (one program, one budget) or auto (concatenate on lelis, else sequence)",
            choices=COMPOSITIONS,
        )
        program_choice: str = option(
            "uniform",
            "which program a mutation changes: uniform, or credit (the one after which the "
            "return stopped rising; its prefix evaluations count)",
            choices=_CHOICES,
        )
        p_append: float = option(
            0.15, "probability of appending a fresh program", minimum=0, maximum=1
        )
        p_delete: float = option(0.05, "probability of deleting a program", minimum=0, maximum=1)
        p_swap: float = option(0.05, "probability of swapping two programs", minimum=0, maximum=1)
        p_duplicate: float = option(
            0.0,
            "probability of duplicating a program (the copy goes right after it)",
            minimum=0,
            maximum=1,
        )
        compose: str = option(
            "always",
            "when append/delete/swap are drawn: always, or when-stuck (only in one more "
            "iteration where HC would restart; until then the climb is HC's)",
            choices=_COMPOSE,
        )
        restart_programs: int = option(1, "programs in a fresh (restart) sequence", minimum=1)
        whole_limits: bool = option(
            False,
            "concatenate only: the whole concatenation keeps max_depth, max_sequence and "
            "max_tokens (HC's search space)",
        )

    # -- set-up ----------------------------------------------------------------------------

    def _setup(self) -> None:
        super()._setup()
        config = self.config
        for name, value, allowed in (
            ("schedule", config.schedule, _SCHEDULES),
            ("composition", config.composition, COMPOSITIONS),
            ("program_choice", config.program_choice, _CHOICES),
            ("compose", config.compose, _COMPOSE),
        ):
            if value not in allowed:
                raise KarelError(f"chc: {name} must be one of {', '.join(allowed)}, got {value!r}")
        moves = config.p_append + config.p_delete + config.p_swap + config.p_duplicate
        if moves > 1:
            raise KarelError(
                "chc: p_append + p_delete + p_swap + p_duplicate must be at most 1 (the rest is "
                f"mutation), got {moves:g}"
            )
        if config.restart_programs > config.horizon:
            raise KarelError(
                f"chc: restart_programs ({config.restart_programs}) exceeds the horizon "
                f"({config.horizon})"
            )
        composition = config.composition
        if composition == "auto":
            composition = "concatenate" if self.problem.suite == "lelis" else "sequence"
        if config.whole_limits and composition != "concatenate":
            raise KarelError("chc: whole_limits applies to composition = concatenate only")
        self.composition = composition
        self._neighbourhoods: dict[int, ProgramNeighbourhood] = {}
        self.prefix_returns: list[float] | None = None
        self.stuck = False
        """`when-stuck`: this iteration draws every move (the last one found nothing)."""

    def _k_for_climb(self) -> int:
        if self.config.schedule == "fixed":
            return int(self.config.k)
        evaluate = self.evaluate
        return scheduled_k(
            evaluate.evaluations, evaluate.budget, self.config.start_k, self.config.end_k
        )

    # -- the state hooks (a sequence of programs) ------------------------------------------

    def _starts_of(self, programs: list[AnyProgram]) -> list[Any]:
        starts = []
        for program in programs:
            parts = program.programs if isinstance(program, ComposedProgram) else (program,)
            if len(parts) > self.config.horizon:
                raise KarelError(
                    f"chc: a starting program holds {len(parts)} programs, more than the horizon "
                    f"({self.config.horizon}); raise --horizon"
                )
            starts.append(tuple(parts))
        return starts

    def _fresh_start(self) -> Sequence:
        while True:
            parts = tuple(self._fresh_program() for _ in range(self.config.restart_programs))
            if self._fits(parts):
                return parts

    def _fits(self, parts: Sequence) -> bool:
        """Whether `parts` keeps the whole-program limits (always, unless whole_limits)."""
        if not self.config.whole_limits or len(parts) == 1:
            return True  # one program: its own neighbourhood or sampler kept the limits
        whole = measure(assemble(parts, self.composition))
        limits = self.limits
        return (
            whole.tokens <= limits.max_tokens
            and whole.depth <= limits.max_depth
            and whole.longest_sequence <= limits.max_sequence
        )

    def _climb_from(self, parts: Sequence) -> None:
        self._become(parts)
        self.k = self._k_for_climb()
        self.current_return = self.evaluate(assemble(parts, self.composition))

    def _become(self, parts: Sequence) -> None:
        self.current = parts
        self._neighbourhoods = {}
        self.prefix_returns = None
        self.stuck = False

    def _climb_step(self) -> None:
        if self.config.program_choice == "credit" and self._credit_moved():
            return
        for _ in range(self.k):
            candidate = self._neighbour()
            value = self.evaluate(assemble(candidate, self.composition))
            if value > self.current_return:
                self._become(candidate)
                self.current_return = value
                return
        if self.config.compose == "when-stuck" and not self.stuck and self._moves():
            self.stuck = True  # where HC restarts: one more iteration, every move drawn
            return
        self._next_climb()

    def _credit_moved(self) -> bool:
        """Evaluate the current sequence's prefixes once (credit); True if one was better and
        became the current sequence."""
        parts = self.current
        if self.prefix_returns is not None:
            return False
        prefix_returns = []
        for length in range(1, len(parts)):
            value = self.evaluate(assemble(parts[:length], self.composition))
            if value > self.current_return:
                self._become(parts[:length])
                self.current_return = value
                return True
            prefix_returns.append(value)
        self.prefix_returns = [*prefix_returns, self.current_return]
        return False

    # -- neighbours ------------------------------------------------------------------------

    def _neighbour(self) -> Sequence:
        """One neighbour of the current sequence (redrawn until it keeps the limits)."""
        while True:
            candidate = self._try_move()
            if candidate is not None and self._fits(candidate):
                return candidate

    def _moves(self) -> list[tuple[str, float]]:
        """The compositional moves open to the current sequence, with their probabilities."""
        n, config = len(self.current), self.config
        moves = []
        if n < config.horizon and config.p_append > 0:
            moves.append(("append", config.p_append))
        if n < config.horizon and config.p_duplicate > 0:
            moves.append(("duplicate", config.p_duplicate))
        if n > 1:
            for name, probability in (("delete", config.p_delete), ("swap", config.p_swap)):
                if probability > 0:
                    moves.append((name, probability))
        return moves

    def _try_move(self) -> Sequence | None:
        parts, sampler = self.current, self.sampler
        # a `when-stuck` climb draws compositional moves only in the iteration after a failed one
        moves = self._moves() if self.config.compose == "always" or self.stuck else []
        move = "mutate"
        if moves:  # no draw when mutation is the only move (chc with one program = hc)
            u = sampler.uniform()
            for name, probability in moves:
                if u < probability:
                    move = name
                    break
                u -= probability
        n = len(parts)
        if move == "append":
            return (*parts, self._fresh_program())
        if move == "duplicate":
            index = int(sampler.uniform() * n)
            return parts[: index + 1] + parts[index:]
        if move == "delete":
            index = int(sampler.uniform() * n)
            return parts[:index] + parts[index + 1 :]
        if move == "swap":
            first = int(sampler.uniform() * n)
            second = int(sampler.uniform() * (n - 1))
            second += second >= first
            if parts[first] == parts[second]:
                return None  # the same sequence: not a neighbour
            swapped = list(parts)
            swapped[first], swapped[second] = parts[second], parts[first]
            return tuple(swapped)
        index = self._program_to_mutate()
        neighbourhood = self._neighbourhoods.get(index)
        if neighbourhood is None:
            neighbourhood = ProgramNeighbourhood(parts[index], sampler, self.limits)
            self._neighbourhoods[index] = neighbourhood
        return (*parts[:index], neighbourhood.neighbour(), *parts[index + 1 :])

    def _program_to_mutate(self) -> int:
        n = len(self.current)
        if n == 1:
            return 0
        if self.config.program_choice == "credit" and self.prefix_returns is not None:
            return credited(self.prefix_returns)
        return int(self.sampler.uniform() * n)

    # -- checkpoints -----------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        state = super().state_dict()
        climbing = self.current is not None
        state["prefix_returns"] = self.prefix_returns if climbing else None
        state["stuck"] = self.stuck if climbing else False
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        if self.current is not None and state.get("prefix_returns") is not None:
            self.prefix_returns = [float(v) for v in state["prefix_returns"]]
        self.stuck = self.current is not None and bool(state.get("stuck", False))

    def _current_to_json(self) -> Any:
        return self._start_to_json(self.current)

    def _current_from_json(self, value: Any) -> None:
        self._become(self._start_from_json(value))

    def _start_to_json(self, start: Any) -> Any:
        return [to_line(part) for part in start]

    def _start_from_json(self, value: Any) -> Any:
        return tuple(parse(line) for line in value)
