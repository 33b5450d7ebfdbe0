"""The scheduled log-std (`PPOSettings.log_std_final`): it falls linearly from `log_std_init`
to `log_std_final` over `log_std_decay_steps` macro steps, is never learned, is the same in
every rollout of a chunk, and a resumed run recomputes it from the macro steps trained."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from rl.evaluate import Evaluator  # noqa: E402
from rl.hprl import agents  # noqa: E402
from rl.hprl.strategy import HprlPPO  # noqa: E402
from synth.evaluator import BudgetedEvaluator  # noqa: E402
from synth.runner import RunSpec, run_search  # noqa: E402

CHUNK = agents.PPO_PRESETS["default"].n_envs * agents.PPO_PRESETS["default"].n_steps
SCHEDULED = replace(
    agents.PPO_PRESETS["default"], log_std_init=-1.0, log_std_final=-2.0,
    log_std_decay_steps=4 * CHUNK,
)  # fmt: skip


@pytest.fixture
def scheduled(monkeypatch):
    """`default` with the schedule above, under the name the strategy uses when none is given."""
    monkeypatch.setitem(agents.PPO_PRESETS, "default", SCHEDULED)


def test_the_schedule_is_linear_then_flat():
    assert agents.scheduled_log_std(SCHEDULED, 0) == -1.0
    assert agents.scheduled_log_std(SCHEDULED, 2 * CHUNK) == pytest.approx(-1.5)
    assert agents.scheduled_log_std(SCHEDULED, 4 * CHUNK) == -2.0
    assert agents.scheduled_log_std(SCHEDULED, 40 * CHUNK) == -2.0
    assert agents.scheduled_log_std(agents.PPO_PRESETS["default"], 10**6) is None


def _strategy() -> HprlPPO:
    score = Evaluator("Harvester", "hprl")  # not solved in a few chunks, so steps go on
    budget = BudgetedEvaluator(score, 10**6, max_return=float("inf"))
    made = HprlPPO(HprlPPO.Config(), score.search_problem(), budget, np.random.default_rng(0))
    made.start()
    return made


def test_each_chunk_trains_under_the_scheduled_log_std_and_never_learns_it(scheduled):
    strategy = _strategy()
    log_std = strategy.model.policy.log_std
    assert not log_std.requires_grad
    seen = []
    original = strategy.model.train

    def train_and_record():
        seen.append(log_std.detach().clone())
        original()

    strategy.model.train = train_and_record
    for _ in range(3):
        strategy.step()
    for chunk, value in enumerate(seen):
        want = agents.scheduled_log_std(SCHEDULED, chunk * CHUNK)
        assert torch.equal(value, torch.full_like(value, want))
    assert log_std.grad is None
    assert torch.equal(log_std, torch.full_like(log_std, -1.0 - 2 * 0.25))


@pytest.mark.slow
def test_a_resumed_scheduled_run_continues_the_same_curve(scheduled, tmp_path):
    score = Evaluator("Harvester", "hprl")
    spec = RunSpec("hprl-ppo", score.search_problem(), budget=3 * CHUNK, seed=4, config={})
    run_search(spec, score, out_dir=tmp_path / "whole", progress=False)
    part = tmp_path / "part"
    run_search(spec, score, out_dir=part, progress=False, stop_after_steps=2)
    run_search(spec, score, out_dir=part, resume=True, progress=False)
    first = json.loads((tmp_path / "whole" / "result.json").read_text())["report"]["curve"]
    second = json.loads((part / "result.json").read_text())["report"]["curve"]
    assert len(first) == 3 and first == second
