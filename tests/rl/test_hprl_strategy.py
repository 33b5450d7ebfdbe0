"""`hprl-ppo` / `hprl-sac` as registered strategies: the common result schema plus the learning
curve, `best.karel` reproduced by `karel eval`, and resume equal to an uninterrupted run."""

from __future__ import annotations

import json

import pytest

from karel_cli import main
from rl.evaluate import Evaluator
from synth.api import get_strategy
from synth.runner import RunSpec, run_search

pytestmark = pytest.mark.slow  # each PPO chunk is 1024 macro steps of decoding and learning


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
    assert [p["macro_steps"] for p in curve] == [1024, 2048]
    assert max(p["evaluation_return"] for p in curve) == result["best_return"]
    capsys.readouterr()
    assert main(["eval", str(out / "best.karel"), "--task", "Harvester", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["mean_return"] == result["best_return"]


def test_resume_continues_the_same_curve(tmp_path):
    score = Evaluator("Harvester", "hprl")
    spec = RunSpec("hprl-ppo", score.search_problem(), budget=3072, seed=2, config={})
    whole = run_search(spec, score, out_dir=tmp_path / "whole", progress=False)
    part = tmp_path / "part"
    run_search(spec, score, out_dir=part, progress=False, stop_after_steps=1)
    resumed = run_search(spec, score, out_dir=part, resume=True, progress=False)
    first = json.loads((tmp_path / "whole" / "result.json").read_text())["report"]["curve"]
    second = json.loads((part / "result.json").read_text())["report"]["curve"]
    assert first == second
    assert whole.best_return == resumed.best_return
    assert whole.best_program == resumed.best_program
