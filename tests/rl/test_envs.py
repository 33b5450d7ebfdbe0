"""Gymnasium environments: every registered id passes both checkers; steps match evaluation."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from karel_lang.ast import Action, ActionKind, Program
from karel_lang.errors import KarelError
from rl.envs import KarelEnv
from rl.evaluate import Evaluator, evaluate
from rl.registration import ENV_IDS, register_envs
from rl.tasks import SUITES, TASKS

# SB3 inspects 3-D boxes as images and warns that ours (C×H×W 0/1 floats, 8×8 to 14×22) are
# not 8-bit camera images; those warnings are about its default CNN, not about the env.
_SB3_IMAGE_WARNINGS = ("is an image", "minimal resolution", "channels-last")


def test_ids_derive_from_the_table():
    assert tuple(spec.gym_id for spec in TASKS) == ENV_IDS
    assert register_envs() == ENV_IDS  # idempotent
    assert "karel-hprl/Maze-v0" in gym.registry and "karel-lelis/Snake-v0" in gym.registry
    spec = gym.spec("karel-lelis/Maze-v0")
    assert spec.max_episode_steps == SUITES["lelis"].max_episode_steps


@pytest.mark.parametrize("observation", ["grid", "perceptions"])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_checkers_pass(env_id, observation):
    env = gym.make(env_id, observation=observation)
    check_env(env.unwrapped, skip_render_check=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env.unwrapped, warn=True)
    unexpected = [
        str(w.message)
        for w in caught
        if not any(text in str(w.message) for text in _SB3_IMAGE_WARNINGS)
    ]
    assert unexpected == []
    env.close()


def test_observations():
    env = gym.make("karel-hprl/Harvester-v0")
    obs, info = env.reset(seed=3)
    assert obs.shape == (8, 8, 8) and obs.dtype == np.float32
    assert obs[1, 6, 1] == 1  # facing East at (6, 1)
    assert obs[4].sum() == 28  # the border walls
    assert obs[6, 1:7, 1:7].all()  # one marker on every interior cell
    assert set(info) >= {"config_seed", "return"}
    env = gym.make("karel-lelis/Harvester-v0", observation="perceptions")
    obs, _ = env.reset(seed=3)
    assert obs.dtype == np.int8 and obs.shape == (5,)
    front, left, right, present, absent = obs.tolist()
    assert (front, left, present, absent) == (1, 1, 1, 0)
    assert right == 0  # row 7 is the border


def test_reset_draws_configurations_reproducibly():
    env = gym.make("karel-lelis/Maze-v0")
    seeds = [env.reset(seed=11)[1]["config_seed"] for _ in range(2)]
    assert seeds[0] == seeds[1]
    assert env.reset(seed=12)[1]["config_seed"] != seeds[0]
    env = gym.make("karel-lelis/Maze-v0", configs=range(16))
    drawn = {env.reset(seed=s)[1]["config_seed"] for s in range(40)}
    assert drawn <= set(range(16)) and len(drawn) > 8
    _, info = env.reset(options={"config_seed": 5})
    assert info["config_seed"] == 5


@pytest.mark.parametrize(
    ("task", "suite"), [("Harvester", "lelis"), ("TopOff", "hprl"), ("Snake", "lelis"),
                        ("OneStroke", "hprl"), ("DoorKey", "lelis")],
)  # fmt: skip
def test_steps_match_program_evaluation(task, suite):
    """A rollout of actions equals evaluating the program made of the same actions."""
    rng = np.random.default_rng(0)
    env = KarelEnv(task, suite)
    for config in (0, 1, 2):
        env.reset(options={"config_seed": config})
        actions: list[int] = []
        total = 0.0
        terminated = False
        while not terminated and len(actions) < 60:
            action = int(rng.integers(5))
            _, reward, terminated, _, _ = env.step(action)
            actions.append(action)
            total += reward
        kinds = tuple(ActionKind)
        program = Program(tuple(Action(kinds[a]) for a in actions))
        result = evaluate(program, task, suite, seeds=[config])
        assert result.returns[0] == total
        assert result.actions[0] == len(actions)
        final = Evaluator(task, suite, seeds=[config]).run(program).result(0).world
        assert final == env.world()


def test_episode_ends_and_errors():
    env = KarelEnv("StairClimber", "lelis")
    env.reset(options={"config_seed": 0})  # agent (5, 6), marker (4, 7)
    for action, expected in ((1, 0.0), (0, 0.0), (2, 0.0), (0, 1.0)):
        _, reward, terminated, truncated, info = env.step(action)
        assert reward == expected
    assert terminated and not truncated and info["reason"] == "task_done"
    with pytest.raises(KarelError, match="reset"):
        env.step(0)
    with pytest.raises(KarelError, match=r"0\.\.4"):
        env.reset()
        env.step(7)
    with pytest.raises(KarelError, match="observation"):
        KarelEnv("Maze", observation="pixels")
    with pytest.raises(KarelError, match="did you mean"):
        KarelEnv("Mazz")


def test_truncation_and_render():
    env = gym.make("karel-hprl/Seeder-v0", render_mode="ansi")
    env.reset(seed=0)
    truncated = False
    steps = 0
    while not truncated:
        _, _, terminated, truncated, _ = env.step(1)  # turning forever
        steps += 1
        assert not terminated
    assert steps == SUITES["hprl"].max_episode_steps
    text = env.render()
    assert isinstance(text, str) and "facing" in text
    image = gym.make("karel-hprl/Seeder-v0", render_mode="rgb_array")
    image.reset(seed=0)
    frame = image.render()
    assert frame.ndim == 3 and frame.shape[2] == 3


@pytest.mark.parametrize(("task", "suite"), [("Maze", "lelis"), ("CleanHouse", "hprl")])
def test_sb3_cnn_policy_learns_on_small_grids(task: str, suite: str) -> None:
    from stable_baselines3 import PPO

    from rl.policies import karel_policy_kwargs

    env = KarelEnv(task, suite)
    model = PPO(
        "CnnPolicy", env, n_steps=32, batch_size=16, n_epochs=1, seed=0, device="cpu",
        policy_kwargs=karel_policy_kwargs(features_dim=32),
    )  # fmt: skip
    model.learn(64)
    observation, _ = env.reset(seed=1)
    action, _ = model.predict(observation, deterministic=True)
    assert env.action_space.contains(int(action))
