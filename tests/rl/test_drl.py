"""`drl` and `drl-abs`: registered methods with the common result schema, a learning curve in
environment steps, checkpoints that resume the same run, and PPO solving an easy task."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from sb3_contrib import RecurrentPPO
from stable_baselines3 import PPO
from stable_baselines3.common.save_util import load_from_zip_file

from karel_cli import main
from karel_lang.errors import KarelValueError
from rl.baselines.agents import PreviousAction, model_act, policy_returns, settings_for
from rl.evaluate import Evaluator
from rl.tasks import get_task
from rl.vec_env import KarelVecEnv
from synth.api import get_strategy
from synth.runner import RunSpec, run_search

_SMALL = {"agent_preset": "fast", "n_envs": 16, "eval_every": 1024}


def test_the_baselines_are_registered_through_the_entry_points():
    for name in ("drl", "drl-abs", "viper"):
        assert get_strategy(name).name == name


def test_presets_name_their_settings():
    paper = settings_for("paper", recurrent=False)
    assert (paper.n_envs, paper.n_steps, paper.batch_size, paper.n_epochs) == (8, 256, 64, 10)
    assert settings_for("fast", recurrent=True, n_envs=4).n_envs == 4
    with pytest.raises(KarelValueError, match="preset"):
        settings_for("atari", recurrent=False)


@pytest.mark.parametrize(("method", "policy_type"), [("drl", PPO), ("drl-abs", RecurrentPPO)])
def test_search_writes_the_result_curve_and_the_policy(tmp_path, method, policy_type):
    out = tmp_path / "run"
    code = main(
        ["search", "--task", "Harvester", "--method", method, "--budget", "2048", "--seed",
         "0", "--out", str(out), "--no-progress", "--json", "--agent-preset", "fast",
         "--n-envs", "16", "--eval-every", "1024", "--save-final"]
    )  # fmt: skip
    assert code == 0
    result = json.loads((out / "result.json").read_text())
    assert result["method"] == method and result["evaluations"] == 2048
    assert result["best_program"] is None  # a policy, not a program
    report = result["report"]
    assert report["budget_unit"] == "env steps"
    curve = report["curve"]
    assert [p["env_steps"] for p in curve] == [1024, 2048]
    assert max(p["evaluation_return"] for p in curve) == result["best_return"]
    assert report["env_steps_per_s"] > 0
    # The saved best policy plays the evaluation configurations to the recorded return.
    model = policy_type.load(out / report["policy"], device="cpu")
    observation = "grid" if method == "drl" else "perceptions"
    task = get_task("Harvester", "hprl")
    returns = policy_returns(model_act(model), task, task.default_seeds, observation)
    assert float(np.mean(returns)) == pytest.approx(result["best_return"], abs=1e-12)
    # The archive leaves out Adam's moments (a saved policy acts; checkpoints train).
    _, params, _ = load_from_zip_file(out / report["policy"], device="cpu")
    assert params["policy.optimizer"]["state"] == {}
    # --save-final: the final policy is its own file only when it is not the best one.
    final = policy_type.load(out / report["final_policy"], device="cpu")
    finals, bests = final.policy.state_dict(), model.policy.state_dict()
    same = all(torch.equal(finals[name], bests[name]) for name in bests)
    assert same == (report["final_policy"] == report["policy"])
    assert (out / "final_policy.zip").exists() == (not same)


def test_the_final_policy_is_kept_only_when_asked(tmp_path):
    # Harvester seed 0: the second evaluation does not beat the first, so the best policy is
    # the first one and the final policy another; without --save-final only the best is kept
    # (the run above, with --save-final, writes final_policy.zip).
    out = tmp_path / "run"
    code = main(
        ["search", "--task", "Harvester", "--method", "drl", "--budget", "2048", "--seed",
         "0", "--out", str(out), "--no-progress", "--json", "--agent-preset", "fast",
         "--n-envs", "16", "--eval-every", "1024"]
    )  # fmt: skip
    assert code == 0
    report = json.loads((out / "result.json").read_text())["report"]
    curve = [p["evaluation_return"] for p in report["curve"]]
    assert curve[1] <= curve[0]
    assert report["final_policy"] is None and not (out / "final_policy.zip").exists()


@pytest.mark.parametrize("method", ["drl", "drl-abs"])
def test_resume_continues_the_same_curve(tmp_path, method):
    # Two rollouts of 1024 steps; the policy is evaluated after the second, so the resumed
    # run's point equals the whole run's only if the first rollout's state came back exactly.
    score = Evaluator("Seeder", "hprl")
    config = {**_SMALL, "eval_every": 2048}
    spec = RunSpec(method, score.search_problem(), budget=2048, seed=2, config=config)
    whole = run_search(spec, score, out_dir=tmp_path / "whole", progress=False)
    part = tmp_path / "part"
    run_search(spec, score, out_dir=part, progress=False, stop_after_steps=1)
    resumed = run_search(spec, score, out_dir=part, resume=True, progress=False)
    first = json.loads((tmp_path / "whole" / "result.json").read_text())["report"]["curve"]
    second = json.loads((part / "result.json").read_text())["report"]["curve"]
    assert len(first) == 1 and first == second
    assert whole.best_return == resumed.best_return


def test_the_previous_action_observation():
    env = PreviousAction(KarelVecEnv("Maze", n_envs=3, observation="perceptions", seed=0))
    obs = env.reset()
    assert obs.shape == (3, 10) and not obs[:, 5:].any()
    obs, _, dones, _ = env.step(np.array([1, 2, 3]))
    for i, action in enumerate([1, 2, 3]):
        expected = np.zeros(5, np.int8)
        if not dones[i]:
            expected[action] = 1
        assert np.array_equal(obs[i, 5:], expected)
    with pytest.raises(KarelValueError, match="perceptions"):
        PreviousAction(KarelVecEnv("Maze", n_envs=1))


@pytest.mark.slow
def test_ppo_solves_stair_climber_in_a_small_budget(tmp_path):
    # The sampled policy (fixed seed) reaches the marker from all 10 evaluation
    # configurations after 16,384 environment steps (seed 0: 40,960; seed 1: 24,576); the run
    # then stops, solved. The budget leaves room for another CPU's rounding.
    score = Evaluator("StairClimber", "hprl")
    config = {"agent_preset": "fast", "eval_every": 8192, "eval_policy": "stochastic"}
    spec = RunSpec("drl", score.search_problem(), budget=40_000, seed=2, config=config)
    result = run_search(spec, score, out_dir=tmp_path, progress=False)
    assert result.best_return == 1.0
    assert result.evaluations < 40_000
