"""A VIPER entry whose teacher is a DRL entry's cell: the cells it makes, the order they run
in, the same result as a VIPER run that trains that teacher itself, and the errors."""

from __future__ import annotations

import json

import pytest
from tqdm import tqdm

pytest.importorskip("stable_baselines3")
pytest.importorskip("sklearn")

from karel_lang.errors import KarelError
from rl.evaluate import Evaluator
from rl.experiments import RunOptions, Store, parse_experiment
from rl.experiments.backends import _Releases, run_cells
from rl.experiments.forecast import Forecast, forecast
from rl.experiments.spec import Cell
from rl.experiments.store import CellBusy
from rl.experiments.summary import RAN, groups
from synth.runner import RunSpec, run_search

# One small DRL teacher (4,096 steps) and one VIPER iteration of 2,048 steps from it.
_DAGGER = "rollout_steps = 2048, rollout_envs = 16, max_samples = 2000"
TEACHERS = f"""
name = "teachers"
seeds = [1]
suites = ["hprl"]
tasks = ["Harvester"]

[[methods]]
label = "VIPER"
method = "viper"
budget = 2048
teacher = "DRL"
config = {{ agent_preset = "fast", {_DAGGER} }}

[[methods]]
label = "DRL"
method = "drl"
budget = 4096
config = {{ agent_preset = "fast", eval_every = 4096 }}
"""


def test_a_viper_cell_requires_its_teachers_cell_and_names_its_run_folder() -> None:
    viper, drl = parse_experiment(TEACHERS).cells()
    assert drl.params["method"] == "drl" and not drl.requires
    assert viper.requires == (drl.id,)
    assert viper.params["config"]["teacher"] == f"cells/{drl.id}/run"
    assert Cell.from_json(viper.to_json()) == viper
    assert "requires" not in drl.to_json()  # ids and files of plain cells stay as they were


def test_the_teacher_runs_first_and_viper_distils_it_as_if_it_had_trained_it(tmp_path) -> None:
    experiment = parse_experiment(TEACHERS)
    viper, drl = experiment.cells()  # VIPER comes first in the file: it must wait
    store = Store(tmp_path / "store")
    summary = run_cells(store, [viper, drl], RunOptions(workers=2, progress=False))
    assert summary.failed == [] and summary.ran == 2
    distilled = json.loads((store.cell_dir(viper.id) / "run" / "result.json").read_text())
    assert distilled["report"]["teacher"]["source"] == str(store.cell_dir(drl.id) / "run")

    # The same seed trains the same teacher inside a VIPER run: the same program comes out.
    score = Evaluator("Harvester", "hprl")
    config = {
        "agent_preset": "fast", "eval_every": 4096, "teacher_steps": 4096,
        "rollout_steps": 2048, "rollout_envs": 16, "max_samples": 2000,
    }  # fmt: skip
    spec = RunSpec("viper", score.search_problem(), 4096 + 2048, 1, config)
    run_search(spec, score, out_dir=tmp_path / "alone", progress=False)
    alone = json.loads((tmp_path / "alone" / "result.json").read_text())
    assert distilled["best_program"] == alone["best_program"]
    assert distilled["best_return"] == alone["best_return"]
    # (each iteration's env steps count the teacher's training only where it was trained)
    for reused, trained in zip(
        distilled["report"]["iterations"], alone["report"]["iterations"], strict=True
    ):
        assert trained.pop("env_steps") == reused.pop("env_steps") + 4096
        assert reused == trained


def test_a_viper_cell_whose_teacher_is_not_in_the_run_says_so(tmp_path) -> None:
    viper, _ = parse_experiment(TEACHERS).cells()
    summary = run_cells(Store(tmp_path / "store"), [viper], RunOptions(workers=1, progress=False))
    assert summary.ran == 0
    [(cell_id, reason)] = summary.failed
    assert cell_id == viper.id and "not part of this run" in reason


def _cell(name: str, *requires: str) -> Cell:
    params = {"method": name, "suite": "hprl", "task": "Maze", "budget": 1, "seed": 0}
    return Cell("search", {**params, "config": {}}, name, requires)


class _Done:
    def __init__(self, done: set[str]) -> None:
        self.done = done

    def read_done(self, cell_id: str) -> dict | None:
        return {} if cell_id in self.done else None


def test_releases_wait_for_required_cells_and_give_up_on_failed_ones() -> None:
    a = _cell("a")
    b, c, d = _cell("b", a.id), _cell("c", "id-done"), _cell("d", "id-gone")
    bar = tqdm(disable=True)
    releases = _Releases(_Done({"id-done"}), [b, a, c, d], bar)  # type: ignore[arg-type]
    failed = releases.failed
    ready = releases.release()
    assert ready == [a, c]  # b waits for a; d requires a cell neither done nor in the run
    assert [cell_id for cell_id, _ in failed] == [d.id]
    assert releases.release() == [] and len(failed) == 1  # a still running: b still waits

    def crash() -> dict:
        raise RuntimeError("worker lost")

    releases.settle(a, crash, lambda record: None)
    assert failed[-1] == (a.id, "RuntimeError: worker lost")
    assert releases.release() == []
    assert failed[-1] == (b.id, f"the cell it requires, {a.id}, failed")
    assert releases.busy == []


def test_a_cell_another_run_holds_is_left_to_it_with_the_cells_that_require_it() -> None:
    a = _cell("a")
    b = _cell("b", a.id)
    releases = _Releases(_Done(set()), [a, b], tqdm(disable=True))  # type: ignore[arg-type]
    assert releases.release() == [a]

    def busy() -> dict:
        raise CellBusy(f"{a.id}: another process is running this cell")

    releases.settle(a, busy, lambda record: None)
    assert releases.release() == []
    assert releases.failed == []
    assert releases.busy == [
        (a.id, "another run is running it"),
        (b.id, f"it requires {a.id}, which another run is running"),
    ]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (('teacher = "DRL"', 'teacher = "DQN"'), "no entry is labelled 'DQN'"),
        (('method = "drl"', 'method = "drl-abs"'), "is a drl-abs entry, not drl"),
        (("budget = 4096", "budgets = [4096, 8192]"), "several budgets"),
        (('method = "viper"', 'method = "drl"'), "only viper entries have a teacher"),
        (("max_samples = 2000", 'max_samples = 2000, teacher = "x"'), "not both"),
    ],
)
def test_bad_teachers_say_what_is_wrong(change, message) -> None:
    with pytest.raises(KarelError, match=message):
        parse_experiment(TEACHERS.replace(*change), "teachers.toml")


def test_a_teacher_entry_must_run_the_seeds_of_its_viper_cells() -> None:
    text = TEACHERS.replace("budget = 2048\n", "budget = 2048\nseeds = [1, 2]\n")
    with pytest.raises(KarelError, match=r"does not run seed\(s\) 2"):
        parse_experiment(text, "teachers.toml")


def test_the_seeds_of_a_viper_entry_are_one_table_entry_though_their_teachers_differ(
    tmp_path,
) -> None:
    experiment = parse_experiment(TEACHERS.replace("seeds = [1]", "seeds = [0, 1, 2]"))
    vipers = [c for c in experiment.cells() if c.label == "VIPER"]
    assert len({c.params["config"]["teacher"] for c in vipers}) == 3  # a teacher per seed
    store = Store(tmp_path)
    for cell, final in zip(vipers, (0.8, 0.6, 0.6), strict=True):
        metrics = {"final_return": final, "evaluations": 2048, "wall_time": 10.0}
        store.write_done({"cell": cell.to_json(), "source": "ran", "metrics": metrics})
    (entry,) = [g for g in groups(store, experiment) if g.label == "VIPER"]
    assert (entry.status, entry.n, entry.expected) == (RAN, 3, 3)
    assert entry.mean == pytest.approx(2 / 3)
    assert "teacher" not in entry.key["config"]
    # The DRL cells are missing, and judged by nothing: the VIPER seeds are all done.
    assert forecast(store, experiment.cells()) == Forecast(0.0, 0, 0, 3)
