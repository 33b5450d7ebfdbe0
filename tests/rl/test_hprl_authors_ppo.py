"""The authors' PPO loss (`rl.hprl.authors_ppo`), used by the `hprl-code` and `hprl-paper`
presets: the max-form value loss by hand, and the whole update against SB3's where the two
must agree (a value clip too wide to bind, one minibatch per rollout)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("sb3_contrib")

from sb3_contrib import RecurrentPPO  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402

from rl.evaluate import Evaluator  # noqa: E402
from rl.hprl import agents  # noqa: E402
from rl.hprl.authors_ppo import AuthorsPPO, AuthorsRecurrentPPO, authors_value_loss  # noqa: E402
from rl.hprl.strategy import HprlPPO  # noqa: E402
from synth.evaluator import BudgetedEvaluator  # noqa: E402


def test_the_value_loss_keeps_the_unclipped_gradient_where_sb3s_clipped_loss_has_none():
    old = torch.tensor([0.0, 0.0, 0.0])
    returns = torch.tensor([1.0, -1.0, 0.5])
    # Sample 0 has drifted to 5 (past the clip), away from its return: the unclipped error
    # (16) beats the clipped one (0.64), so its gradient is the unclipped one, 0.5*2*(5-1) = 4.
    # Sample 1 has moved toward its return past the clip: clipped error (0.64) > unclipped
    # (0.25); the clipped prediction is constant there, so no gradient (as in the authors').
    # Sample 2 is inside the clip: both errors are equal, gradient 0.5*2*(0.1-0.5) = -0.4.
    values = torch.tensor([5.0, -0.5, 0.1], requires_grad=True)
    loss = authors_value_loss(values, old, returns, clip=0.2)
    assert loss.detach().numpy() == pytest.approx([8.0, 0.32, 0.08])
    loss.sum().backward()
    assert values.grad is not None
    assert values.grad.numpy() == pytest.approx([4.0, 0.0, -0.4])

    sb3_values = torch.tensor([5.0], requires_grad=True)
    sb3_loss = (returns[:1] - (old[:1] + torch.clamp(sb3_values - old[:1], -0.2, 0.2))) ** 2
    sb3_loss.sum().backward()
    assert sb3_values.grad is not None and sb3_values.grad.item() == 0.0


def _parameters(model) -> list[np.ndarray]:
    return [p.detach().numpy().copy() for p in model.policy.parameters()]


@pytest.mark.parametrize(
    ("authors", "sb3", "policy"),
    [(AuthorsPPO, PPO, "MlpPolicy"), (AuthorsRecurrentPPO, RecurrentPPO, "MlpLstmPolicy")],
)
def test_with_a_wide_value_clip_the_update_is_sb3s_unclipped_one_at_twice_the_value_coef(
    authors, sb3, policy
):
    # The authors' value term carries a factor 0.5 that SB3's MSE lacks, and with one minibatch
    # their rollout-wide advantage normalisation is SB3's per-minibatch one (up to the eps,
    # 1e-5 against 1e-8), so the two updates must land on the same parameters.
    settings = dict(n_steps=64, batch_size=64, n_epochs=2, seed=3, device="cpu")
    # Each model seeds the global generators its rollout draws from when it is built, so each
    # is built just before it learns: both then collect the same rollout.
    ours = authors(policy, gym.make("Pendulum-v1"), vf_coef=1.0, clip_range_vf=1e9, **settings)
    start = _parameters(ours)
    ours.learn(64)
    theirs = sb3(policy, gym.make("Pendulum-v1"), vf_coef=0.5, clip_range_vf=None, **settings)
    for want, got in zip(_parameters(theirs), start, strict=True):
        np.testing.assert_array_equal(want, got)  # the same start
    theirs.learn(64)
    np.testing.assert_array_equal(ours.rollout_buffer.returns, theirs.rollout_buffer.returns)
    moved = 0.0
    for before, want, got in zip(start, _parameters(theirs), _parameters(ours), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)
        moved = max(moved, float(np.abs(want - before).max()))
    assert moved > 1e-4  # the update did move the parameters


def test_the_authors_presets_train_with_the_authors_loss():
    assert agents.PPO_PRESETS["hprl-code"].loss == "authors"
    assert agents.PPO_PRESETS["hprl-paper"].loss == "authors"
    assert agents.PPO_PRESETS["default"].loss == "sb3"
    score = Evaluator("StairClimber", "hprl")
    for observation, kind in [("open-loop", AuthorsPPO), ("state", AuthorsRecurrentPPO)]:
        strategy = HprlPPO(
            HprlPPO.Config(observation=observation, preset="hprl-code"), score.search_problem(),
            BudgetedEvaluator(score, 10**6, max_return=float("inf")), np.random.default_rng(0),
        )  # fmt: skip
        strategy.start()
        assert type(strategy.model) is kind
        assert strategy.model.clip_range_vf(1.0) == pytest.approx(0.2)
