"""The bounded log-std (`PPOSettings.log_std_bounds`, the `default-bounded-std` preset): the
learned log-std is clamped into [low, high] after every optimiser step, from the first step
on and after a resume, and is otherwise learned as usual."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from rl.evaluate import Evaluator  # noqa: E402
from rl.hprl import agents  # noqa: E402
from rl.hprl.strategy import HprlPPO  # noqa: E402
from synth.evaluator import BudgetedEvaluator  # noqa: E402


def _strategy(monkeypatch, workdir=None, **fields) -> HprlPPO:
    """`default` with `fields` replaced, under the name the strategy uses when none is given,
    and chunks of 128 macro steps (one minibatch, so 10 Adam steps a chunk); a large entropy
    coefficient of either sign drives the log-std up or down by about lr (3e-3) a step."""
    small = replace(agents.PPO_PRESETS["default"], n_steps=8, batch_size=128, **fields)
    monkeypatch.setitem(agents.PPO_PRESETS, "default", small)
    score = Evaluator("Harvester", "hprl")  # not solved in a few chunks, so steps go on
    budget = BudgetedEvaluator(score, 10**6, max_return=float("inf"))
    made = HprlPPO(HprlPPO.Config(), score.search_problem(), budget, np.random.default_rng(0))
    made.workdir = workdir
    made.start()
    return made


def _after_one_chunk(monkeypatch, **fields) -> torch.Tensor:
    made = _strategy(monkeypatch, **fields)
    made.step()
    return made.model.policy.log_std.detach().clone()


def test_the_preset_bounds_the_default_and_changes_nothing_else():
    bounded = agents.PPO_PRESETS["default-bounded-std"]
    assert bounded.log_std_bounds == (-1.6, -0.8)
    assert replace(bounded, log_std_bounds=None) == agents.PPO_PRESETS["default"]


@pytest.mark.parametrize("push, bound", [(10.0, -0.79), (-10.0, -0.81)])
def test_the_log_std_stops_at_its_bound_and_moves_past_it_without_one(monkeypatch, push, bound):
    free = _after_one_chunk(monkeypatch, ent_coef=push)
    bounded = _after_one_chunk(monkeypatch, ent_coef=push, log_std_bounds=(-0.81, -0.79))
    # Without bounds one chunk moves it about 0.03 from -0.8.
    assert (free > -0.79).all() if push > 0 else (free < -0.81).all()
    assert torch.equal(bounded, torch.full_like(bounded, bound))


def test_an_initial_log_std_outside_the_bounds_is_clamped_before_training(monkeypatch):
    made = _strategy(monkeypatch, log_std_init=0.0, log_std_bounds=(-1.6, -0.8))
    log_std = made.model.policy.log_std
    assert log_std.requires_grad
    assert torch.equal(log_std.detach(), torch.full_like(log_std, -0.8))


def test_a_resumed_run_stays_bounded(monkeypatch, tmp_path):
    fields = {"ent_coef": 10.0, "log_std_bounds": (-1.6, -0.79)}
    first = _strategy(monkeypatch, tmp_path, **fields)
    first.step()
    state = first.state_dict()
    resumed = _strategy(monkeypatch, tmp_path, **fields)
    resumed.load_state_dict(state)
    assert torch.equal(resumed.model.policy.log_std, first.model.policy.log_std)
    resumed.step()
    log_std = resumed.model.policy.log_std.detach()
    assert torch.equal(log_std, torch.full_like(log_std, -0.79))
