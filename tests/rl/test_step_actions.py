"""Every task's `step_actions` declaration is safe: skipping the rule changes no result.

The core calls a task's step rule only after the actions its table row declares. Here each
task (both suites, and the flag variants whose rules differ) runs random and hand-written
programs with the declared hook and with one that calls the rule after every action, and every
output must be identical: returns bit for bit, reasons, counters, final worlds and task states,
and (under a smaller budget) the full traces.
"""

from __future__ import annotations

import numpy as np
import pytest

from karel_lang.interpreter import ALL_ACTIONS, TaskHook, run_batch
from karel_lang.parser import parse
from karel_lang.samplers import LelisSampler
from rl.evaluate import Evaluator, mean_left_to_right
from rl.tasks import TASKS

HAND_WRITTEN = [
    parse(f"DEF run m( {body} m)")
    for body in (
        "WHILE c( frontIsClear c) w( putMarker move w) turnRight",
        "WHILE c( markersPresent c) w( pickMarker move turnLeft w) pickMarker pickMarker",
        "REPEAT R=19 r( IFELSE c( frontIsClear c) i( move i) ELSE e( turnLeft putMarker e) r)",
        "REPEAT R=12 r( pickMarker turnRight move putMarker putMarker turnLeft move r)",
        "WHILE c( noMarkersPresent c) w( turnLeft move turnRight move w)",
        "REPEAT R=19 r( REPEAT R=19 r( IFELSE c( rightIsClear c) i( turnRight move i) "
        "ELSE e( move pickMarker e) r) r)",
    )
]
PROGRAMS = LelisSampler(seed=3).programs(40) + HAND_WRITTEN

VARIANTS = [(spec, {}) for spec in TASKS] + [
    (spec, {"reference_bugs": True})
    for spec in TASKS
    if spec.suite == "lelis" and spec.name == "Snake"
] + [
    (spec, {"reference_count": True})
    for spec in TASKS
    if spec.suite == "lelis" and spec.name == "OneStroke"
]  # fmt: skip


def _every_action(hook: TaskHook) -> TaskHook:
    return TaskHook(hook.step, name=hook.name, mutates_markers=hook.mutates_markers)


def _assert_same(a, b, context) -> None:
    for name in ("walls", "markers", "agent", "tstate", "actions", "calls", "reasons", "programs"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), (name, context)
    assert a.returns.tobytes() == b.returns.tobytes(), context


@pytest.mark.parametrize(
    ("spec", "params"), VARIANTS, ids=lambda v: f"{v.suite}-{v.name}" if hasattr(v, "suite") else ""
)
def test_declared_step_actions_change_nothing(spec, params) -> None:
    evaluator = Evaluator(spec.name, spec.suite, **params)
    declared = evaluator.hook
    assert declared.step_actions == evaluator.task.step_actions
    assert set(declared.step_actions) <= set(ALL_ACTIONS)
    every = _every_action(declared)
    arrays = (evaluator.world_batch, evaluator.semantics)
    task = (evaluator.task_state, evaluator.task_params)
    small = evaluator.semantics.replace(max_calls=300)
    for program in PROGRAMS:
        full = run_batch(program, *arrays, declared, *task)
        _assert_same(full, run_batch(program, *arrays, every, *task), program)
        assert evaluator(program) == mean_left_to_right(full.returns)
        traced = run_batch(program, evaluator.world_batch, small, declared, *task, trace=True)
        reference = run_batch(program, evaluator.world_batch, small, every, *task, trace=True)
        _assert_same(traced, reference, program)
        assert traced.traces is not None and reference.traces is not None
        assert all(x.equals(y) for x, y in zip(traced.traces, reference.traces, strict=True))


def test_reference_snake_needs_every_action() -> None:
    # With the reference's bugs, new food ignores the head unless the agent faces East, so it
    # can appear under the head and the next action of any kind (here two turns) eats it: the
    # rule must run after every action. Craft that: facing North below the food, every food
    # draw on the cell just above the agent.
    evaluator = Evaluator("Snake", "lelis", reference_bugs=True, seeds=[0])
    assert evaluator.hook.step_actions == ALL_ACTIONS
    batch = evaluator.world_batch
    width = batch.walls.shape[2]
    row, col = 4, 3
    markers = np.zeros_like(batch.markers)
    markers[0, row - 1, col] = 1
    agent = np.array([[row, col, 0]], np.int64)
    tstate = evaluator.task_state.copy()
    tstate[0, 1] = (row - 1) * width + col  # the food cell
    tstate[0, 4] = row * width + col  # the body: just the head
    tstate[0, int(tstate[0, 2]) :] = (row - 1) * width + col  # every later draw: the same cell
    crafted = type(batch)(batch.walls.copy(), markers, agent)
    program = parse("DEF run m( move turnLeft turnLeft m)")
    declared = run_batch(program, crafted, evaluator.semantics, evaluator.hook, tstate,
                         evaluator.task_params)  # fmt: skip
    moves_only = TaskHook(evaluator.hook.step, mutates_markers=True, step_actions=(0,))
    skipped = run_batch(program, crafted, evaluator.semantics, moves_only, tstate,
                        evaluator.task_params)  # fmt: skip
    assert declared.returns[0] == 1 / 20 + 1 / 20 + 1 / 20  # eaten after the move and turns
    assert skipped.returns[0] == 1 / 20
