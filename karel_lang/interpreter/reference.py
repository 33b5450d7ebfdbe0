"""The reference interpreter: walks the AST and reads like SPEC §2. Slow and obviously correct.

It exists to define the semantics executably and to check the compiled core against it (the
differential tests). A `Visitor` turns each node into a small Python function that executes it
(bottom-up, so the conversion itself is iterative); running a program calls those functions.
Executing nests one Python frame per statement level, which is fine for the programs the tests
and the CLI run; the compiled core has no depth limit.

The rules, in the order they apply to one call:

- A condition evaluation is one call. If it is the call that crosses `max_calls`, the run ends
  (reason BUDGET) right after it; otherwise its value steers the IF / IFELSE / WHILE.
- An action is one call, then it takes effect:
  * `move`: one cell forward if that cell is in the grid and free. If it is not: turn 180°
    (turn_around), crash, or do nothing, per `blocked_move`. The budget-crossing `move` never
    moves: it turns 180° under turn_around, crashes if the cell ahead is blocked under crash,
    and does nothing otherwise.
  * `turnLeft` / `turnRight`: direction −1 / +1 (mod 4).
  * `pickMarker` on a cell with markers takes one; on an empty cell it does nothing or crashes.
  * `putMarker` below the cap adds one; at (or above) the cap it does nothing or crashes.
  Then the task's step rule runs on the updated world and its reward is added to the return.
  The run ends if the action crashed, then if the task said done, then if the action was the
  budget-crossing call, then if it was action number `max_actions` of this sub-program.
- Under `counting=statements` (the LEAPS / HPRL `dsl_parse.py` executor) there is no call per
  action or condition; instead `_StatementBuilder` walks the executor's own parse tree (a body
  is a left-nested chain of `stmt stmt` pairs, every part wrapped in a `stmt` node) and each
  node checks the counter (over `max_calls`: the run ends, reason BUDGET, before the node does
  anything) and then adds what that node adds, exactly in the executor's order.
- Under `marker_rule=clip` (HPRL) pick and put set the cell to clip(count ± 1, 0, cap) and are
  never invalid.
- REPEAT n runs its body n times and costs nothing. A WHILE evaluates its condition before
  every iteration (a call each time); when it is true and the loop detector is on, the current
  state (agent row, col, direction, every marker count) is compared with the states this WHILE
  occurrence saw at the start of its earlier iterations in this episode: a repeat ends the run
  (reason LOOP); otherwise the state is remembered and the body runs.
- A composed program runs its sub-programs in order from the state the previous one left, each
  with fresh `max_calls` / `max_actions` counters; the world, task state and return carry over.
  It stops early when a sub-program crashes or the task is done.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from karel_lang.ast import (
    Action,
    ActionKind,
    ComposedProgram,
    If,
    IfElse,
    Not,
    Perception,
    PerceptionKind,
    Program,
    Repeat,
    While,
)
from karel_lang.errors import KarelValueError
from karel_lang.interpreter.batch import WorldBatch
from karel_lang.interpreter.hooks import NO_TASK, TaskHook
from karel_lang.interpreter.results import RunResult, Termination, Trace
from karel_lang.metrics import measure
from karel_lang.semantics import BlockedMove, Counting, InvalidMarker, MarkerRule, Semantics
from karel_lang.visitor import Visitor
from karel_lang.world import DIRECTION_DELTAS, World

__all__ = ["run", "run_batch"]


class _Stop(Exception):
    """Raised inside a run to end it; carries the reason."""

    def __init__(self, reason: Termination) -> None:
        super().__init__(reason.name)
        self.reason = reason


class _Episode:
    """The mutable state of one run: world, task state, counters, loop memories, trace."""

    def __init__(
        self,
        world: World,
        semantics: Semantics,
        hook: TaskHook,
        tstate: np.ndarray,
        params: np.ndarray,
        record: bool,
    ) -> None:
        self.semantics = semantics
        self.statements = semantics.counting is Counting.STATEMENTS
        self.hook = hook
        self.walls = world.walls.copy()
        self.markers = world.markers.copy()
        # The hook contract passes the agent as a mutable int64 array (row, col, direction).
        self.agent = np.array([world.row, world.col, world.direction], dtype=np.int64)
        self.tstate = tstate.copy()
        self.params = params
        self.calls = 0  # in the current sub-program
        self.actions = 0  # in the current sub-program
        self.total_calls = 0
        self.total_actions = 0
        self.ret = 0.0
        self.program_index = 0
        # WHILE occurrence -> the states seen at the start of its iterations (exact keys).
        self.loop_memory: dict[int, set[tuple[int, int, int, bytes]]] = {}
        self.record = record
        self.steps: list[tuple[int, float, np.ndarray, np.ndarray, np.ndarray, int]] = []

    # -- the world -------------------------------------------------------------------------

    def is_clear(self, row: int, col: int) -> bool:
        """In the grid and not a wall."""
        height, width = self.walls.shape
        return 0 <= row < height and 0 <= col < width and not self.walls[row, col]

    def perceive(self, kind: PerceptionKind) -> bool:
        row, col, direction = (int(v) for v in self.agent)
        if kind is PerceptionKind.MARKERS_PRESENT:
            return bool(self.markers[row, col] > 0)
        if kind is PerceptionKind.NO_MARKERS_PRESENT:
            return bool(self.markers[row, col] == 0)
        if kind is PerceptionKind.FRONT_IS_CLEAR:
            looking = direction
        elif kind is PerceptionKind.LEFT_IS_CLEAR:
            looking = (direction - 1) % 4
        else:
            looking = (direction + 1) % 4
        d_row, d_col = DIRECTION_DELTAS[looking]
        return self.is_clear(row + d_row, col + d_col)

    # -- calls -----------------------------------------------------------------------------

    def check(self) -> None:
        """The statement executor's counter check (`if n > MAX_FUNC_CALL: fail`)."""
        if self.calls > self.semantics.max_calls:
            raise _Stop(Termination.BUDGET)

    def condition(self, kind: PerceptionKind, negated: bool) -> bool:
        if self.statements:
            self.check()
            value = self.perceive(kind)
            return not value if negated else value
        self.calls += 1
        value = self.perceive(kind)
        if negated:
            value = not value
        if self.calls > self.semantics.max_calls:
            raise _Stop(Termination.BUDGET)
        return value

    def act(self, kind: ActionKind) -> None:
        sem = self.semantics
        if self.statements:
            self.check()
            crossing = False
        else:
            self.calls += 1
            crossing = self.calls > sem.max_calls
        crashed = False
        row, col, direction = (int(v) for v in self.agent)
        if kind is ActionKind.MOVE:
            d_row, d_col = DIRECTION_DELTAS[direction]
            ahead_clear = self.is_clear(row + d_row, col + d_col)
            if crossing:
                # The budget-crossing move never moves (SPEC §2).
                if sem.blocked_move is BlockedMove.TURN_AROUND:
                    self.agent[2] = (direction + 2) % 4
                elif sem.blocked_move is BlockedMove.CRASH and not ahead_clear:
                    crashed = True
            elif ahead_clear:
                self.agent[0], self.agent[1] = row + d_row, col + d_col
            elif sem.blocked_move is BlockedMove.TURN_AROUND:
                self.agent[2] = (direction + 2) % 4
            elif sem.blocked_move is BlockedMove.CRASH:
                crashed = True
        elif kind is ActionKind.TURN_LEFT:
            self.agent[2] = (direction - 1) % 4
        elif kind is ActionKind.TURN_RIGHT:
            self.agent[2] = (direction + 1) % 4
        elif sem.marker_rule is MarkerRule.CLIP:
            step = -1 if kind is ActionKind.PICK_MARKER else 1
            self.markers[row, col] = min(max(int(self.markers[row, col]) + step, 0), sem.marker_cap)
        elif kind is ActionKind.PICK_MARKER:
            if self.markers[row, col] > 0:
                self.markers[row, col] -= 1
            elif sem.invalid_marker is InvalidMarker.CRASH:
                crashed = True
        else:  # PUT_MARKER
            if self.markers[row, col] < sem.marker_cap:
                self.markers[row, col] += 1
            elif sem.invalid_marker is InvalidMarker.CRASH:
                crashed = True
        self.actions += 1
        reward, done = self.hook.step(
            self.walls, self.markers, self.agent, self.tstate, self.params, kind.index
        )
        self.ret += float(reward)
        if self.record:
            self.steps.append(
                (
                    kind.index,
                    float(reward),
                    self.agent.copy(),
                    self.markers.copy(),
                    self.walls.copy(),
                    self.program_index,
                )
            )
        if crashed:
            raise _Stop(Termination.CRASH)
        if done:
            raise _Stop(Termination.TASK_DONE)
        if crossing:
            raise _Stop(Termination.BUDGET)
        if sem.max_actions is not None and self.actions >= sem.max_actions:
            raise _Stop(Termination.ACTION_LIMIT)

    def loop_check(self, slot: int) -> None:
        """The WHILE repeat detector, at the start of an iteration of WHILE occurrence `slot`."""
        if not self.semantics.loop_detector:
            return
        row, col, direction = (int(v) for v in self.agent)
        state = (row, col, direction, self.markers.tobytes())
        seen = self.loop_memory.setdefault(slot, set())
        if state in seen:
            raise _Stop(Termination.LOOP)
        seen.add(state)

    # -- sub-programs ----------------------------------------------------------------------

    def start_program(self, index: int) -> None:
        self.program_index = index
        self.calls = 0
        self.actions = 0

    def end_program(self) -> None:
        self.total_calls += self.calls
        self.total_actions += self.actions

    def trace(self) -> Trace:
        height, width = self.walls.shape
        steps = self.steps
        return Trace(
            actions=np.array([s[0] for s in steps], dtype=np.int8),
            rewards=np.array([s[1] for s in steps], dtype=np.float64),
            agent=np.array([s[2] for s in steps], dtype=np.int64).reshape(-1, 3),
            markers=np.array([s[3] for s in steps], dtype=np.int16).reshape(-1, height, width),
            walls=np.array([s[4] for s in steps], dtype=bool).reshape(-1, height, width),
            programs=np.array([s[5] for s in steps], dtype=np.int16),
        )


def _with_recursion_room(run: Callable[..., RunResult]) -> Callable[..., RunResult]:
    """Give `run` the Python stack its program needs: each nesting level of the program is a
    few nested calls of this interpreter (it reads like the SPEC, recursively), so a program
    nested deeper than a few hundred levels would pass Python's default recursion limit. Since
    Python 3.11, Python-to-Python calls do not grow the C stack, so a higher limit is safe."""

    @functools.wraps(run)
    def wrapper(program: Program | ComposedProgram, *args: Any, **kwargs: Any) -> RunResult:
        levels = 0
        if isinstance(program, Program | ComposedProgram):
            # Under statement counting a body of k statements is a chain of k - 1 nested
            # pairs, so a level can hold as many frames as its longest body has statements.
            measured = measure(program)
            levels = measured.depth * max(1, measured.longest_sequence)
        needed = _CALLS_PER_LEVEL * levels + sys.getrecursionlimit()
        previous = sys.getrecursionlimit()
        if needed > previous:
            sys.setrecursionlimit(needed)
        try:
            return run(program, *args, **kwargs)
        finally:
            sys.setrecursionlimit(previous)

    return wrapper


_CALLS_PER_LEVEL = 4  # a statement's runner, its body loop, the child's runner, with margin


Runner = Callable[[_Episode], None]
CondSpec = tuple[PerceptionKind, bool]


def _run_body(body: Sequence[Runner], episode: _Episode) -> None:
    for statement in body:
        statement(episode)


class _Builder(Visitor[Any]):
    """Turns each statement into a function executing it; conditions into (kind, negated)."""

    def __init__(self) -> None:
        self.n_while = 0

    def visit_Perception(self, node: Perception) -> CondSpec:
        return node.kind, False

    def visit_Not(self, node: Not, perception: CondSpec) -> CondSpec:
        return perception[0], True

    def visit_Action(self, node: Action) -> Runner:
        kind = node.kind

        def action(episode: _Episode) -> None:
            episode.act(kind)

        return action

    def visit_If(self, node: If, cond: CondSpec, body: tuple[Runner, ...]) -> Runner:
        def if_(episode: _Episode) -> None:
            if episode.condition(*cond):
                _run_body(body, episode)

        return if_

    def visit_IfElse(
        self,
        node: IfElse,
        cond: CondSpec,
        then_body: tuple[Runner, ...],
        else_body: tuple[Runner, ...],
    ) -> Runner:
        def ifelse(episode: _Episode) -> None:
            if episode.condition(*cond):
                _run_body(then_body, episode)
            else:
                _run_body(else_body, episode)

        return ifelse

    def visit_While(self, node: While, cond: CondSpec, body: tuple[Runner, ...]) -> Runner:
        slot = self.n_while  # one memory per WHILE occurrence
        self.n_while += 1

        def while_(episode: _Episode) -> None:
            while episode.condition(*cond):
                episode.loop_check(slot)
                _run_body(body, episode)

        return while_

    def visit_Repeat(self, node: Repeat, body: tuple[Runner, ...]) -> Runner:
        count = node.count

        def repeat(episode: _Episode) -> None:
            for _ in range(count):
                _run_body(body, episode)

        return repeat

    def visit_Program(self, node: Program, body: tuple[Runner, ...]) -> Runner:
        def program(episode: _Episode) -> None:
            _run_body(body, episode)

        return program

    def generic_visit(self, node: Any, *fields: Any) -> Any:
        raise KarelValueError(f"cannot run a {type(node).__name__} node on its own")


class _StatementBuilder(_Builder):
    """The runners under statement counting: the `dsl_parse.py` executor's tree and counter.

    `seq` is a body as the reference parser builds it: one statement is its `stmt` node; k > 1
    statements are a `stmt` node around a pair (the first k-1 as a `stmt`, then the last).
    Every node starts with `episode.check()`; `episode.calls += 1` is the reference's `n + 1`.
    """

    @staticmethod
    def seq(body: tuple[Runner, ...]) -> Runner:
        node = body[0]
        for last in body[1:]:
            node = _StatementBuilder.pair(node, last)
        return node

    @staticmethod
    def pair(first: Runner, last: Runner) -> Runner:
        """The `stmt` node around a `stmt stmt` pair (`first` holds the statements before)."""

        def pair(episode: _Episode) -> None:
            episode.check()  # the stmt wrapper of the pair
            episode.calls += 1
            episode.check()  # the pair
            episode.calls += 1
            first(episode)
            episode.check()  # between its halves
            last(episode)

        return pair

    @staticmethod
    def stmt(inner: Runner) -> Runner:
        def wrapper(episode: _Episode) -> None:
            episode.check()
            episode.calls += 1
            inner(episode)

        return wrapper

    def visit_Action(self, node: Action) -> Runner:
        kind = node.kind

        def action(episode: _Episode) -> None:
            episode.act(kind)  # checks, adds nothing

        return self.stmt(action)

    def visit_If(self, node: If, cond: CondSpec, body: tuple[Runner, ...]) -> Runner:
        then = self.seq(body)

        def if_(episode: _Episode) -> None:
            episode.check()
            episode.calls += 1
            if episode.condition(*cond):  # checks, adds nothing
                then(episode)

        return self.stmt(if_)

    def visit_IfElse(
        self,
        node: IfElse,
        cond: CondSpec,
        then_body: tuple[Runner, ...],
        else_body: tuple[Runner, ...],
    ) -> Runner:
        then, other = self.seq(then_body), self.seq(else_body)

        def ifelse(episode: _Episode) -> None:
            episode.check()
            episode.calls += 1
            if episode.condition(*cond):
                then(episode)
            else:
                other(episode)

        return self.stmt(ifelse)

    def visit_While(self, node: While, cond: CondSpec, body: tuple[Runner, ...]) -> Runner:
        slot = self.n_while
        self.n_while += 1
        inner = self.seq(body)

        def while_(episode: _Episode) -> None:
            episode.check()
            episode.calls += 1
            while episode.condition(*cond):
                episode.loop_check(slot)
                inner(episode)

        return self.stmt(while_)

    def visit_Repeat(self, node: Repeat, body: tuple[Runner, ...]) -> Runner:
        count = node.count
        inner = self.seq(body)

        def repeat(episode: _Episode) -> None:
            episode.check()
            episode.calls += 1
            for _ in range(count):
                inner(episode)

        return self.stmt(repeat)

    def visit_Program(self, node: Program, body: tuple[Runner, ...]) -> Runner:
        inner = self.seq(body)

        def program(episode: _Episode) -> None:
            episode.check()
            episode.calls += 1
            inner(episode)

        return program


@_with_recursion_room
def run(
    program: Program | ComposedProgram,
    world: World,
    semantics: Semantics,
    hook: TaskHook = NO_TASK,
    tstate: np.ndarray | None = None,
    params: np.ndarray | None = None,
    *,
    trace: bool = False,
) -> RunResult:
    """Run `program` on a copy of `world` under `semantics`, calling `hook` after each action."""
    if isinstance(program, ComposedProgram):
        programs: tuple[Program, ...] = program.programs
    elif isinstance(program, Program):
        programs = (program,)
    else:
        raise KarelValueError(f"run needs a Program or ComposedProgram, got {program!r}")
    # Compile the step rule for the contract's signature before any Python-side call, so the
    # reference calls the very overload the compiled core does (same return-type conversion).
    hook.addresses()
    builder = _StatementBuilder() if semantics.counting is Counting.STATEMENTS else _Builder()
    runners = [builder.visit(sub) for sub in programs]
    tstate_array = np.zeros(0, np.int64) if tstate is None else np.asarray(tstate, np.int64)
    params_array = np.zeros(0, np.int64) if params is None else np.asarray(params, np.int64)
    episode = _Episode(world, semantics, hook, tstate_array, params_array, trace)
    reason = Termination.FINISHED
    started = 0
    for index, runner in enumerate(runners):
        started += 1
        episode.start_program(index)
        try:
            runner(episode)
            reason = Termination.FINISHED
        except _Stop as stop:
            reason = stop.reason
        episode.end_program()
        if reason in (Termination.CRASH, Termination.TASK_DONE):
            break
    row, col, direction = (int(v) for v in episode.agent)
    return RunResult(
        world=World(episode.walls, episode.markers, row, col, direction),
        actions=episode.total_actions,
        calls=episode.total_calls,
        reason=reason,
        ret=episode.ret,
        programs=started,
        tstate=episode.tstate,
        trace=episode.trace() if trace else None,
    )


def run_batch(
    program: Program | ComposedProgram,
    batch: WorldBatch,
    semantics: Semantics,
    hook: TaskHook = NO_TASK,
    tstate: np.ndarray | None = None,
    params: np.ndarray | None = None,
    *,
    trace: bool = False,
) -> list[RunResult]:
    """`run` on every world of `batch` (tstate: (B, T), one row per world)."""
    results = []
    for index in range(len(batch)):
        row = None if tstate is None else np.asarray(tstate, np.int64)[index]
        results.append(run(program, batch.world(index), semantics, hook, row, params, trace=trace))
    return results
