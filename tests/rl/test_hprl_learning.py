"""Known answer: PPO with the project's `default` preset learns StairClimber (open-loop).

The deterministic policy's composed program must reach return 1.0 on the suite's 10 evaluation
configurations within the budget (the run stops there), and `karel eval` of the program it
found must give 1.0 too. Random latents solve StairClimber rarely (about 0.3% of tanh(N(0, I))
draws solve all 10 configurations), so passing needs the policy to move its mean to a solving
latent and keep it there; with HPRL's own presets this takes far more than this budget.
"""

from __future__ import annotations

import json

import pytest

from rl.evaluate import Evaluator, evaluate
from synth.runner import RunSpec, run_search

pytestmark = pytest.mark.slow  # tens of seconds: decoding, running and learning

# Training's floating-point rounding depends on the CPU (oneDNN picks its kernels by the
# instruction set), so the macro steps to solve differ between machines of the same build:
# seed 0 solved within 12,000 on the machine this test was written on and at 13,312 on a later
# one (seeds 1, 2, 3 there: 7,680, 6,656, 9,216). The test takes seed 2, the quickest; the
# budget leaves room for another machine's rounding, and the run stops once solved.
BUDGET = 30_000
SEED = 2


def test_ppo_default_preset_solves_stair_climber(tmp_path):
    score = Evaluator("StairClimber", "hprl")
    spec = RunSpec("hprl-ppo", score.search_problem(), budget=BUDGET, seed=SEED, config={})
    result = run_search(spec, score, out_dir=tmp_path, progress=False)
    assert result.best_return == 1.0, result.history
    assert result.evaluations <= BUDGET  # stopped once solved
    # The budget used counts the chunk that trained the solving policy, and the learning
    # curve ends on the solving point.
    last = json.loads((tmp_path / "result.json").read_text())["report"]["curve"][-1]
    assert last["evaluation_return"] == 1.0
    assert last["macro_steps"] == result.evaluations == result.evaluations_to_solve()
    assert result.best_program is not None
    assert evaluate(result.best_program, "StairClimber", "hprl").mean_return == 1.0
