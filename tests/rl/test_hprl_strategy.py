"""`hprl-ppo` / `hprl-sac` as registered strategies: the common result schema plus the learning
curve, `best.karel` reproduced by `karel eval`, resume equal to an uninterrupted run (PPO, SAC
and the closed-loop `state` observation; SAC's delayed actor keeps its phase), and the
tensorboard log."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from karel_cli import main
from karel_lang.errors import KarelError
from karel_lang.parser import parse_any
from rl.evaluate import Evaluator, evaluate
from rl.hprl.agents import PPO_PRESETS, SAC_PRESETS
from rl.hprl.strategy import HprlPPO, HprlSAC
from synth.api import get_strategy
from synth.evaluator import BudgetedEvaluator
from synth.runner import RunSpec, run_search

pytestmark = pytest.mark.slow  # each PPO chunk is 512 macro steps of decoding and learning

_DEFAULT = PPO_PRESETS["default"]
CHUNK = _DEFAULT.n_envs * _DEFAULT.n_steps  # macro steps per PPO rollout (a curve point)


def test_both_agents_are_registered_through_the_entry_points():
    assert get_strategy("hprl-ppo").name == "hprl-ppo"
    assert get_strategy("hprl-sac").name == "hprl-sac"


def test_search_writes_the_result_curve_and_a_reproducible_best_program(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(
        ["search", "--task", "Harvester", "--method", "hprl-ppo", "--budget", "2048",
         "--seed", "0", "--out", str(out), "--no-progress", "--json"]
    )  # fmt: skip
    assert code == 0
    result = json.loads((out / "result.json").read_text())
    assert result["method"] == "hprl-ppo" and result["evaluations"] >= 2048
    curve = result["report"]["curve"]
    assert [p["macro_steps"] for p in curve] == list(range(CHUNK, 2049, CHUNK))
    assert max(p["evaluation_return"] for p in curve) == result["best_return"]
    capsys.readouterr()
    assert main(["eval", str(out / "best.karel"), "--task", "Harvester", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["mean_return"] == result["best_return"]


def test_resume_continues_the_same_curve(tmp_path):
    score = Evaluator("Harvester", "hprl")
    spec = RunSpec("hprl-ppo", score.search_problem(), budget=3 * CHUNK, seed=2, config={})
    whole = run_search(spec, score, out_dir=tmp_path / "whole", progress=False)
    part = tmp_path / "part"
    run_search(spec, score, out_dir=part, progress=False, stop_after_steps=1)
    resumed = run_search(spec, score, out_dir=part, resume=True, progress=False)
    first = json.loads((tmp_path / "whole" / "result.json").read_text())["report"]["curve"]
    second = json.loads((part / "result.json").read_text())["report"]["curve"]
    assert first == second
    assert whole.best_return == resumed.best_return
    assert whole.best_program == resumed.best_program


def test_sac_runs_checkpoints_and_resumes_the_same_curve(tmp_path):
    score = Evaluator("Maze", "hprl")
    # SAC's 10^3 seed steps come first: the interruption falls after its first gradient steps.
    spec = RunSpec(
        "hprl-sac", score.search_problem(), budget=1536, seed=1, config={"sac_chunk": 512}
    )
    whole = run_search(spec, score, out_dir=tmp_path / "whole", progress=False)
    part = tmp_path / "part"
    run_search(spec, score, out_dir=part, progress=False, stop_after_steps=2)
    assert list(part.glob("hprl-*.pt"))  # the model, its optimisers and the replay buffer
    resumed = run_search(spec, score, out_dir=part, resume=True, progress=False)
    first = json.loads((tmp_path / "whole" / "result.json").read_text())["report"]["curve"]
    second = json.loads((part / "result.json").read_text())["report"]["curve"]
    assert [p["macro_steps"] for p in first] == [512, 1024, 1536]
    assert first == second
    assert whole.best_return == resumed.best_return


def test_sac_resume_keeps_the_delayed_actors_phase(tmp_path, monkeypatch):
    # A small SAC (actor every 3 gradient steps, target every 4, 32 seed steps) so that the
    # interruption falls after gradient steps 0 and 1: a resumed run that restarted its count
    # would step the actor on step 2 instead of 3.
    small = replace(
        SAC_PRESETS["default"], actor_update_interval=3, target_update_interval=4,
        learning_starts=32, batch_size=32, buffer_size=1024,
    )  # fmt: skip
    monkeypatch.setitem(SAC_PRESETS, "default", small)
    score = Evaluator("Maze", "hprl")

    def strategy(workdir) -> HprlSAC:
        workdir.mkdir(exist_ok=True)
        config = HprlSAC.Config(sac_chunk=64)  # 4 steps of the 16 envs
        budget = BudgetedEvaluator(score, 10_000, max_return=float("inf"))  # never ends early
        made = HprlSAC(config, score.search_problem(), budget, np.random.default_rng(5))
        made.workdir = workdir
        return made

    whole = strategy(tmp_path / "whole")
    whole.start()
    for _ in range(3):
        whole.step()
    part = strategy(tmp_path / "part")
    part.start()
    part.step()
    assert part.model._n_updates == 2  # trained after 48 and 64 macro steps
    state = part.state_dict()
    resumed = strategy(tmp_path / "part")  # a fresh process's strategy, same run directory
    resumed.load_state_dict(state)
    assert resumed.model._n_updates == 2
    assert resumed.model.actor_update_interval == 3
    for _ in range(2):
        resumed.step()
    assert whole.model._n_updates == resumed.model._n_updates == 10
    first, second = whole.model.policy.state_dict(), resumed.model.policy.state_dict()
    assert all(torch.equal(first[k], second[k]) for k in first)
    assert torch.equal(whole.model.log_ent_coef, resumed.model.log_ent_coef)
    assert whole.curve == resumed.curve


def test_state_observation_scores_each_configuration_and_resumes(tmp_path):
    score = Evaluator("Harvester", "hprl")
    config = {"observation": "state"}
    spec = RunSpec("hprl-ppo", score.search_problem(), budget=2 * CHUNK, seed=3, config=config)
    whole = run_search(spec, score, out_dir=tmp_path / "whole", progress=False)
    part = tmp_path / "part"
    run_search(spec, score, out_dir=part, progress=False, stop_after_steps=1)
    run_search(spec, score, out_dir=part, resume=True, progress=False)
    report = json.loads((tmp_path / "whole" / "result.json").read_text())["report"]
    assert report["curve"] == json.loads((part / "result.json").read_text())["report"]["curve"]
    assert report["observation"] == "state" and whole.best_program is None
    assert not (tmp_path / "whole" / "best.karel").exists()
    finals = report["final_programs"]
    assert [f["config_seed"] for f in finals] == list(score.seeds)
    for final in finals:  # each configuration's composed program, scored on it
        program = parse_any(final["program"])
        returns = evaluate(program, "Harvester", "hprl", seeds=[final["config_seed"]]).returns
        assert final["return"] == float(returns[0])
    mean = sum(f["return"] for f in finals) / len(finals)
    assert report["curve"][-1]["evaluation_return"] == pytest.approx(mean, abs=1e-12)
    assert (tmp_path / "whole" / "policy-programs.txt").read_text().count("\n") == 11


def test_a_state_run_on_the_command_line_says_where_its_programs_are(tmp_path, capsys):
    code = main(
        ["search", "--task", "Harvester", "--method", "hprl-ppo", "--observation", "state",
         "--budget", str(CHUNK), "--seed", "0", "--out", str(tmp_path / "run"), "--no-progress"]
    )  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "policy-programs.txt" in printed and "no program evaluated" not in printed


def test_tensorboard_logs_through_sb3s_logger(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    board = tmp_path / "tb"
    code = main(
        ["search", "--task", "Maze", "--method", "hprl-ppo", "--budget", "1024", "--seed", "0",
         "--out", str(tmp_path / "run"), "--no-progress", "--tensorboard", str(board)]
    )  # fmt: skip
    assert code == 0
    values = []
    for run in board.iterdir():
        events = EventAccumulator(str(run))
        events.Reload()
        tags = events.Tags()["scalars"]
        if "hprl/evaluation_return" in tags:
            values += [e.step for e in events.Scalars("hprl/evaluation_return")]
            assert "train/value_loss" in tags  # SB3's own scalars, in the same log
    assert sorted(values) == list(range(CHUNK, 1025, CHUNK))


def test_sac_settings_reach_the_agent(monkeypatch):
    # gradient_steps and tau are SACSettings fields (the presets benchmark varies them): the
    # SB3 model the strategy builds takes them, and one step of the 16 envs then trains that
    # many gradient steps.
    small = replace(
        SAC_PRESETS["default"], gradient_steps=3, tau=0.02, learning_starts=16, batch_size=16,
        buffer_size=256,
    )  # fmt: skip
    monkeypatch.setitem(SAC_PRESETS, "default", small)
    score = Evaluator("Maze", "hprl")
    budget = BudgetedEvaluator(score, 10_000, max_return=float("inf"))
    made = HprlSAC(HprlSAC.Config(sac_chunk=32), score.search_problem(), budget,
                   np.random.default_rng(1))  # fmt: skip
    made.start()
    assert made.model.gradient_steps == 3 and made.model.tau == 0.02
    made.step()  # 2 steps of the 16 envs: the first fills the seed phase, the second trains
    assert made.model._n_updates == 3


def test_a_diverged_update_stops_the_run_with_a_clear_error():
    score = Evaluator("StairClimber", "hprl")
    budget = BudgetedEvaluator(score, 10**6, max_return=float("inf"))
    made = HprlPPO(HprlPPO.Config(), score.search_problem(), budget, np.random.default_rng(0))
    made.start()
    with torch.no_grad():  # as an overflowing update leaves them
        made.model.policy.action_net.weight.fill_(float("nan"))
    with pytest.raises(KarelError, match="training diverged at 0 macro steps") as caught:
        made.step()
    assert "log-std was -0.8 to -0.8 when this chunk began" in str(caught.value)
    assert isinstance(caught.value.__cause__, ValueError)  # torch's own, kept as the cause
