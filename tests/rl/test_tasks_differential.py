"""The compiled core and the reference interpreter agree on every task's step rule.

Random lelis-sampler programs run on each task's start states in both interpreters with the
task's hook; returns (bit for bit), reasons, counters, final worlds and task states must match.
The call budget is lowered so the slow reference stays fast; everything else is the task's.
"""

from __future__ import annotations

import numpy as np
import pytest

from karel_lang.interpreter import reference
from karel_lang.samplers import LelisSampler
from rl.evaluate import Evaluator
from rl.tasks import TASKS

PROGRAMS = LelisSampler(seed=7).programs(4)


@pytest.mark.parametrize("spec", TASKS, ids=lambda s: f"{s.suite}-{s.name}")
def test_core_matches_reference(spec):
    params = {"reference_bugs": True} if spec.name == "Snake" and spec.suite == "lelis" else {}
    evaluator = Evaluator(
        spec.name,
        spec.suite,
        seeds=range(4),
        semantics=spec.semantics.replace(max_calls=150),
        **params,
    )
    for program in PROGRAMS:
        core = evaluator.run(program)
        slow = reference.run_batch(
            program, evaluator.world_batch, evaluator.semantics, evaluator.hook,
            evaluator.task_state, evaluator.task_params,
        )  # fmt: skip
        for i, run in enumerate(slow):
            assert core.returns[i] == run.ret, (i, program)
            assert core.reasons[i] == int(run.reason)
            assert core.actions[i] == run.actions and core.calls[i] == run.calls
            assert np.array_equal(core.markers[i], run.world.markers)
            assert np.array_equal(core.walls[i], run.world.walls)
            assert tuple(core.agent[i]) == run.world.agent
            assert np.array_equal(core.tstate[i], run.tstate)
