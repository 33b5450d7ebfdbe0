"""The faster DRL / DRL-abs agents compute what the libraries' originals compute: the LSTM
over whole sequences (`rl.recurrent`) gives the library loop's outputs, states and gradients,
and a PPO update with fused Adam and that policy ends at the original's parameters, up to
float rounding."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import torch
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from torch import nn

from rl.baselines.agents import make_agent, make_env, settings_for
from rl.baselines.trainer import PolicyTrainer
from rl.recurrent import WholeSequenceLstmPolicy, process_sequence
from rl.tasks import get_task

library_process_sequence = RecurrentActorCriticPolicy._process_sequence


def _inputs(seed: int, n_seq: int, length: int, starts: list[tuple[int, int]]):
    generator = torch.Generator().manual_seed(seed)
    lstm = nn.LSTM(7, 16)
    with torch.no_grad():
        for parameter in lstm.parameters():
            parameter.copy_(torch.randn(parameter.shape, generator=generator) * 0.3)
    features = torch.randn(n_seq * length, 7, generator=generator, requires_grad=True)
    states = tuple(torch.randn(1, n_seq, 16, generator=generator) for _ in range(2))
    episode_starts = torch.zeros(n_seq, length)
    for sequence, step in starts:
        episode_starts[sequence, step] = 1.0
    return lstm, features, states, episode_starts.flatten()


def _run(function, lstm, features, states, episode_starts):
    lstm.zero_grad()
    features.grad = None
    output, (hidden, cell) = function(features, states, episode_starts, lstm)
    weights = torch.linspace(-1.0, 1.0, output.numel()).view_as(output)
    ((output * weights).sum() + hidden.sum() - cell.mean()).backward()
    grads = [features.grad.clone(), *(p.grad.clone() for p in lstm.parameters())]
    return output.detach(), hidden.detach(), cell.detach(), grads


@pytest.mark.parametrize(
    "starts",
    [[], [(0, 0)], [(1, 0), (2, 0)], [(0, 0), (1, 0), (2, 0), (3, 0)]],
    ids=["none", "one", "two", "all"],
)
@pytest.mark.parametrize("length", [1, 9])
def test_whole_sequences_give_the_library_loops_outputs_states_and_gradients(length, starts):
    lstm, features, states, episode_starts = _inputs(length, 4, length, starts)
    expected = _run(library_process_sequence, lstm, features, states, episode_starts)
    got = _run(process_sequence, lstm, features, states, episode_starts)
    for want, have in zip(expected[:3], got[:3], strict=True):
        torch.testing.assert_close(have, want, rtol=1e-6, atol=1e-7)
    for want, have in zip(expected[3], got[3], strict=True):
        torch.testing.assert_close(have, want, rtol=1e-5, atol=1e-6)


def test_an_episode_start_inside_a_sequence_runs_the_library_loop():
    lstm, features, states, episode_starts = _inputs(3, 3, 6, [(0, 0), (1, 4)])
    expected = _run(library_process_sequence, lstm, features, states, episode_starts)
    got = _run(process_sequence, lstm, features, states, episode_starts)
    for want, have in zip([*expected[:3], *expected[3]], [*got[:3], *got[3]], strict=True):
        assert torch.equal(have, want)


def _agents(recurrent: bool, **changes: int):
    """The reference (library) agent and the fast one: the same seed and parameters."""
    task = get_task("Maze", "hprl")
    settings = dataclasses.replace(settings_for("fast", recurrent), **changes)
    observation = "perceptions" if recurrent else "grid"
    agents = []
    for reference in (True, False):
        env = make_env(task, settings.n_envs, observation, seed=0)
        agents.append(make_agent(env, settings, recurrent=recurrent, seed=0, reference=reference))
    agents[1].policy.load_state_dict(agents[0].policy.state_dict())
    return agents


def test_the_fast_lstm_policy_evaluates_a_rollout_batch_as_the_library_policy():
    reference, fast = _agents(recurrent=True, n_envs=8, n_steps=64, n_epochs=1)
    assert isinstance(fast.policy, WholeSequenceLstmPolicy)
    assert type(reference.policy) is RecurrentActorCriticPolicy
    reference.learn(8 * 64)  # one rollout (and its update)
    fast.policy.load_state_dict(reference.policy.state_dict())
    buffer = reference.rollout_buffer
    # Episodes ended inside the rollout (not only the rollout's first steps start one).
    assert buffer.episode_starts[1:].sum() > 0
    for batch in buffer.get(128):
        results = []
        for agent in (reference, fast):
            agent.policy.zero_grad()
            values, log_prob, entropy = agent.policy.evaluate_actions(
                batch.observations, batch.actions.long().flatten(), batch.lstm_states,
                batch.episode_starts,
            )  # fmt: skip
            mask = batch.mask > 1e-8
            loss = (values.flatten()[mask] ** 2).mean() - log_prob[mask].mean()
            (loss - 0.01 * entropy[mask].mean()).backward()
            grads = [p.grad.clone() for p in agent.policy.parameters()]
            results.append((values.detach(), log_prob.detach(), entropy.detach(), grads))
        for want, have in zip(results[0][:3], results[1][:3], strict=True):
            torch.testing.assert_close(have, want, rtol=1e-6, atol=1e-7)
        for want, have in zip(results[0][3], results[1][3], strict=True):
            torch.testing.assert_close(have, want, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("recurrent", [False, True], ids=["drl", "drl-abs"])
def test_a_ppo_update_with_fused_adam_ends_at_the_librarys_parameters(recurrent):
    reference, fast = _agents(recurrent, n_envs=4, n_epochs=2, batch_size=128)
    assert fast.policy.optimizer.defaults["fused"] is True
    assert not reference.policy.optimizer.defaults.get("fused")
    # Every other Adam setting is the library's (SB3's PPO: eps 1e-5).
    settings = [
        {k: v for k, v in agent.policy.optimizer.defaults.items() if k != "fused"}
        for agent in (reference, fast)
    ]
    assert settings[0] == settings[1] and settings[0]["eps"] == 1e-5
    start = copy.deepcopy(reference.policy.state_dict())
    for agent in (reference, fast):
        torch.manual_seed(1)  # the sampled actions
        np.random.seed(1)  # the minibatch order
        agent.learn(agent.n_steps * agent.n_envs)
    # The same rollout (the same policy and generators) ...
    np.testing.assert_array_equal(reference.rollout_buffer.actions, fast.rollout_buffer.actions)
    # ... and the same update, up to float rounding.
    want, have = reference.policy.state_dict(), fast.policy.state_dict()
    moved = 0.0
    for name in want:
        torch.testing.assert_close(have[name], want[name], rtol=1e-4, atol=1e-6)
        moved = max(moved, float((want[name] - start[name]).abs().max()))
    assert moved > 1e-4  # the update changed the parameters


@pytest.mark.parametrize("recurrent", [False, True], ids=["drl", "drl-abs"])
def test_a_checkpoint_of_the_library_agent_resumes_in_the_fast_one(recurrent):
    """Checkpoints written before the fast agents (the libraries' policy and Adam) load and
    keep training: the parameters and optimizer state are the same names and shapes."""
    task = get_task("Maze", "hprl")
    settings = dataclasses.replace(
        settings_for("fast", recurrent, n_envs=4), n_epochs=1, batch_size=128
    )
    observation = "perceptions" if recurrent else "grid"
    trainers = [
        PolicyTrainer(
            task, settings, recurrent=recurrent, observation=observation, seed=0, reference=r
        )
        for r in (True, False)
    ]
    trainers[0].train()
    trainers[1].load_state(trainers[0].state())
    assert trainers[1].steps == trainers[0].steps
    for want, have in zip(
        trainers[0].model.policy.parameters(), trainers[1].model.policy.parameters(), strict=True
    ):
        assert torch.equal(have, want)
    assert trainers[1].train() == trainers[1].chunk
