"""The bounded action mean (`PPOSettings.mean_bound`): the mean stays inside the bound however
large the head's weights grow, the head still learns, and a resumed run rebuilds the same head."""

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

BOUND = 1.5


@pytest.fixture
def bounded(monkeypatch):
    """`default` with a bounded mean, under the name the strategy uses when none is given."""
    monkeypatch.setitem(
        agents.PPO_PRESETS, "default", replace(agents.PPO_PRESETS["default"], mean_bound=BOUND)
    )


def _strategy(observation: str) -> HprlPPO:
    score = Evaluator("StairClimber", "hprl")
    budget = BudgetedEvaluator(score, 10**6, max_return=float("inf"))
    made = HprlPPO(
        HprlPPO.Config(observation=observation), score.search_problem(), budget,
        np.random.default_rng(0),
    )  # fmt: skip
    made.start()
    return made


@pytest.mark.parametrize("observation", ["open-loop", "state"])
def test_the_mean_stays_inside_the_bound_when_the_head_weights_explode(bounded, observation):
    strategy = _strategy(observation)
    policy = strategy.model.policy
    head = policy.action_net
    assert isinstance(head, agents.BoundedMean)
    with torch.no_grad():
        head.linear.weight.mul_(1e6)
        head.linear.bias.fill_(3.0)
    observations = torch.as_tensor(strategy.env.reset()).float()
    if observation == "open-loop":
        features = policy.extract_features(observations, policy.pi_features_extractor)
        latent = policy.mlp_extractor.forward_actor(features)
        with torch.no_grad():
            mean = policy.get_distribution(observations).distribution.mean
            want = BOUND * torch.tanh(head.linear(latent))
        assert torch.allclose(mean, want)
    actions, _ = strategy.model.predict(
        observations.numpy(), deterministic=True, episode_start=np.ones(len(observations), bool)
    )
    assert np.abs(actions).max() <= BOUND
    assert np.abs(actions).max() > 0.99 * BOUND  # the exploded weights saturate it


def test_the_bounded_head_is_trained(bounded):
    strategy = _strategy("open-loop")
    head = strategy.model.policy.action_net
    optimised = {id(p) for g in strategy.model.policy.optimizer.param_groups for p in g["params"]}
    assert {id(p) for p in head.parameters()} <= optimised
    before = head.linear.weight.detach().clone()
    strategy.step()
    assert not torch.equal(before, head.linear.weight)


@pytest.mark.slow
def test_a_resumed_bounded_run_continues_the_same_curve(bounded, tmp_path):
    score = Evaluator("Harvester", "hprl")
    chunk = agents.PPO_PRESETS["default"].n_envs * agents.PPO_PRESETS["default"].n_steps
    spec = RunSpec("hprl-ppo", score.search_problem(), budget=2 * chunk, seed=4, config={})
    run_search(spec, score, out_dir=tmp_path / "whole", progress=False)
    part = tmp_path / "part"
    run_search(spec, score, out_dir=part, progress=False, stop_after_steps=1)
    run_search(spec, score, out_dir=part, resume=True, progress=False)
    first = json.loads((tmp_path / "whole" / "result.json").read_text())["report"]["curve"]
    second = json.loads((part / "result.json").read_text())["report"]["curve"]
    assert len(first) == 2 and first == second


@pytest.mark.parametrize("observation", ["open-loop", "state"])
def test_a_fixed_log_std_stays_at_its_initial_value(monkeypatch, observation):
    fixed = replace(agents.PPO_PRESETS["default"], learn_log_std=False)
    monkeypatch.setitem(agents.PPO_PRESETS, "default", fixed)
    strategy = _strategy(observation)
    log_std = strategy.model.policy.log_std
    strategy.step()
    assert torch.equal(log_std, torch.full_like(log_std, fixed.log_std_init))
