"""Experiment files, the results store, resuming cells, importing and the shipped experiments."""

from __future__ import annotations

import json
import os
import shutil
import socket
import tomllib
from pathlib import Path

import pytest

from karel_lang.errors import KarelError
from rl.evaluate import Evaluator
from rl.experiments import CellState, RunOptions, Store, load_experiment, parse_experiment
from rl.experiments.backends import run_cells
from rl.experiments.cells import run_cell
from rl.experiments.forecast import Forecast, forecast
from rl.experiments.importer import import_benchmarks
from rl.experiments.published import published_rows
from rl.experiments.report import build_report
from rl.experiments.store import CellBusy, hold_cell
from rl.experiments.summary import IMPORTED, MISSING, PARTIAL, RAN, best_at, groups
from synth.runner import RunSpec, run_search

ROOT = Path(__file__).resolve().parents[2]

TINY = """
name = "tiny"
seeds = "0-1"
suites = ["lelis"]
tasks = ["StairClimber", "Maze"]
checkpoints = [10, 100]

[[methods]]
label = "HC"
method = "hc"
budget = 200
compare = ["carvalho2024-hc"]
"""


def test_cells_cover_the_grid_with_stable_unique_ids() -> None:
    text = TINY + '\n[[methods]]\nmethod = "random"\nbudgets = [50, 80]\nseeds = [3]\n'
    experiment = parse_experiment(text)
    cells = list(experiment.cells())
    assert len(cells) == 2 * 2 + 2 * 2 * 1  # HC: tasks x seeds; random: tasks x budgets
    assert len({cell.id for cell in cells}) == len(cells)
    assert [c.id for c in parse_experiment(text).cells()] == [c.id for c in cells]
    first = cells[0]
    assert first.params == {
        "method": "hc", "suite": "lelis", "task": "StairClimber", "budget": 200, "seed": 0,
        "config": {},
    }  # fmt: skip
    assert first.id.startswith("hc_lelis_StairClimber_b200_s0_")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (('method = "hc"', 'method = "hcc"'), "did you mean"),
        (("budget = 200", "budget = 0"), "positive"),
        (('seeds = "0-1"', 'seeds = "x"'), "not a seed"),
        (('tasks = ["StairClimber", "Maze"]', 'tasks = ["Mazes"]'), "not a task"),
        (("checkpoints", "checkpointz"), "unknown key"),
        (('name = "tiny"', 'name = "a b"'), "name"),
        (("budget = 200", "budget = 200\nconfig = { kk = 3 }"), "config fields: k, "),
        (("budget = 200", "budget = 200\nconfig = { k = 0 }"), "k must be >= 1, got 0"),
    ],
)
def test_bad_experiment_files_say_what_is_wrong(change, message) -> None:
    with pytest.raises(KarelError, match=message):
        parse_experiment(TINY.replace(*change), "tiny.toml")


def _stopped_run(store: Store, cell) -> None:
    """Leave the cell as a killed worker would: a checkpoint and no done.json."""
    evaluator = Evaluator(cell.params["task"], "lelis")
    spec = RunSpec("hc", evaluator.search_problem(), cell.params["budget"], cell.seed, {})
    directory = store.cell_dir(cell.id)
    run_search(spec, evaluator, out_dir=directory / "run", progress=False, stop_after_steps=1)


def test_interrupted_cell_resumes_to_the_uninterrupted_result(tmp_path) -> None:
    experiment = parse_experiment(TINY)
    cells = [c for c in experiment.cells() if c.params["task"] == "StairClimber"]
    store, fresh = Store(tmp_path / "a"), Store(tmp_path / "b")
    _stopped_run(store, cells[0])
    assert store.state(cells[0]) == CellState.INTERRUPTED
    assert store.read_done(cells[0].id) is None  # a checkpoint never counts as done
    options = RunOptions(workers=1, progress=False)
    assert run_cells(store, cells, options).ran == 2
    run_cells(fresh, cells, options)
    for cell in cells:
        resumed, straight = store.read_done(cell.id), fresh.read_done(cell.id)
        assert resumed["metrics"]["final_return"] == straight["metrics"]["final_return"]
        assert resumed["metrics"]["evaluations"] == straight["metrics"]["evaluations"]
        assert store.state(cell) == CellState.DONE
        assert (store.cell_dir(cell.id) / "best.karel").read_text().startswith("DEF run")
    provenance = store.read_done(cells[0].id)["provenance"]
    assert provenance["host"] == socket.gethostname()
    assert provenance["packages"]["numpy"]
    assert "git_commit" in provenance
    # Done cells are not run again.
    assert run_cells(store, cells, options).ran == 0


def test_half_written_and_stale_cells_do_not_count(tmp_path) -> None:
    experiment = parse_experiment(TINY)
    cell = next(experiment.cells())
    store = Store(tmp_path)
    folder = store.cell_dir(cell.id)
    folder.mkdir(parents=True)
    (folder / "done.json").write_text('{"cell": ', encoding="utf-8")  # cut short
    assert store.state(cell) == CellState.MISSING
    (folder / "done.json").unlink()
    dead = {"host": socket.gethostname(), "pid": 2**22 + 12345, "since": "x"}
    (folder / "running.json").write_text(json.dumps(dead), encoding="utf-8")
    assert store.state(cell) == CellState.MISSING
    alive = {**dead, "pid": os.getpid()}
    (folder / "running.json").write_text(json.dumps(alive), encoding="utf-8")
    assert store.state(cell) == CellState.RUNNING
    assert store.reindex() == 0


def test_a_cell_another_run_holds_is_skipped_then_runs_once_free(tmp_path, capsys) -> None:
    from karel_cli import main

    path = tmp_path / "tiny.toml"
    path.write_text(TINY, encoding="utf-8")
    cells = list(load_experiment(path).cells())
    store = Store(tmp_path / "store")
    held = cells[0]
    run = ["experiment", "run", str(path), "--store", str(store.root), "--no-progress"]
    with hold_cell(store.cell_dir(held.id)):  # as a second `karel experiment run` would
        assert store.state(held) == CellState.RUNNING
        with pytest.raises(CellBusy):
            run_cell(str(store.root), held.to_json())
        assert main([*run, "--workers", "1"]) == 0  # the worker is another process
        err = capsys.readouterr().err
        assert f"cell {held.id} skipped: another run is running it" in err
        assert f"{len(cells) - 1} cells ran; 1 left to the other run" in err
        assert store.read_done(held.id) is None
        assert all(store.read_done(cell.id) is not None for cell in cells[1:])
    assert store.state(held) == CellState.MISSING  # the lock went with its holder
    assert main([*run, "--workers", "1"]) == 0
    assert f"1 cells ran; all {len(cells)} done" in capsys.readouterr().err


def test_the_forecast_judges_missing_cells_by_done_cells_of_their_entry(tmp_path) -> None:
    text = TINY + '\n[[methods]]\nlabel = "R"\nmethod = "random"\nbudget = 50\n'
    cells = list(parse_experiment(text).cells())
    hc = {(c.params["task"], c.seed): c for c in cells if c.label == "HC"}
    store = Store(tmp_path)

    def finish(cell, seconds: float, evaluations: int = 200) -> None:
        metrics = {"wall_time": seconds, "evaluations": evaluations}
        store.write_done({"cell": cell.to_json(), "source": "ran", "metrics": metrics})

    assert forecast(store, cells).describe() == (
        "no estimate: none of the 8 cells left has a like cell done"
    )
    finish(hc["StairClimber", 0], 10.0)
    finish(hc["StairClimber", 1], 30.0)
    # Maze's HC cells go by the longest StairClimber one; R's cells have nothing to go by.
    assert forecast(store, cells) == Forecast(2 * 30.0, 0, 2, 4)
    # ... scaled to the whole budget of 200 where it solved early.
    finish(hc["StairClimber", 1], 30.0, evaluations=50)
    assert forecast(store, cells) == Forecast(2 * 120.0, 0, 2, 4)
    finish(hc["Maze", 0], 100.0)
    late = forecast(store, cells)
    assert late == Forecast(100.0, 1, 0, 4)
    assert late.describe() == (
        "about 0.0 hours of one worker for 1 of the 5 cells left "
        "(4 with no like cell done to go by)"
    )
    # An interrupted cell counts for the part of its budget its checkpoint has not spent.
    assert store.progress(hc["Maze", 1]) is None
    _stopped_run(store, hc["Maze", 1])
    spent = json.loads((store.cell_dir(hc["Maze", 1].id) / "run" / "checkpoint.json").read_text())
    progress = store.progress(hc["Maze", 1])
    assert 0 < progress < 1 and progress == spent["evaluator"]["evaluations"] / 200
    assert forecast(store, cells) == Forecast((1 - progress) * 100.0, 1, 0, 4)


def test_imported_summaries_reproduce_the_benchmark_files(tmp_path) -> None:
    store = Store(tmp_path / "store")
    count = import_benchmarks(
        store, ROOT / "benchmarks/results", (ROOT / "synth/vae/pretrained/hprl-64",), ROOT
    )
    # nine search grids of 10 tasks (search_hprl_hc_1e5.json: HC under the exact hprl budget,
    # issue 11), 5 latents, the model
    assert count == 9 * 10 + 5 + 1
    source = json.loads((ROOT / "benchmarks/results/search_lelis_hc.json").read_text())
    expected = {row["task"]: row for row in source["rows"]}
    entries = groups(store, load_experiment(ROOT / "experiments/lelis-carvalho.toml"))
    hc = [g for g in entries if g.label == "HC"]
    assert {g.status for g in hc} == {IMPORTED}
    for group in hc:
        row = expected[group.key["task"]]
        assert (group.mean, group.std, group.n) == (row["final_mean"], row["final_std"], 8)
        assert "benchmarks/results/search_lelis_hc.json" in group.source
    assert {g.status for g in entries if g.label == "SHC"} == {MISSING}
    imported = ("ablation-60k", "shipped")  # ("for HPRL" and its searches were never imported)
    vae = [
        g
        for g in groups(store, load_experiment(ROOT / "experiments/table4-latent.toml"))
        if g.label in imported
    ]
    assert [g.status for g in vae] == [RAN] * 6
    shipped = vae[-1]
    assert shipped.curves[0]["points"][-1] == [5, 0.8984]
    rows = store.query("SELECT COUNT(*) AS n FROM cells WHERE kind = 'aggregate'")
    assert rows == [{"n": 90}]  # one aggregate per task of each search grid


def test_partial_groups_say_how_many_seeds(tmp_path) -> None:
    experiment = parse_experiment(TINY)
    cells = [c for c in experiment.cells() if c.params["task"] == "Maze"][:1]
    store = Store(tmp_path)
    run_cells(store, cells, RunOptions(workers=1, progress=False))
    entries = {g.key["task"]: g for g in groups(store, experiment)}
    assert entries["Maze"].status == PARTIAL and (entries["Maze"].n, entries["Maze"].expected) == (
        1,
        2,
    )
    assert entries["StairClimber"].status == MISSING
    store.save_experiment(experiment)
    build_report(store, tmp_path / "report")
    text = (tmp_path / "report" / "results.md").read_text(encoding="utf-8")
    assert "(n=1 of 2)" in text
    assert "\nStairClimber | missing |" in text
    assert "unfinished" not in text
    # Interrupted cells are counted beside the done ones, never scored.
    maze_1, stair_0 = cells_of(experiment, "Maze")[1], cells_of(experiment, "StairClimber")[0]
    _stopped_run(store, maze_1)
    _stopped_run(store, stair_0)
    entries = {g.key["task"]: g for g in groups(store, experiment)}
    assert (entries["Maze"].n, entries["Maze"].unfinished) == (1, 1)
    assert (entries["StairClimber"].status, entries["StairClimber"].unfinished) == (MISSING, 1)
    assert entries["Maze"].mean == store.read_done(cells[0].id)["metrics"]["final_return"]
    build_report(store, tmp_path / "report")
    text = (tmp_path / "report" / "results.md").read_text(encoding="utf-8")
    assert "(n=1 of 2; 1 unfinished)" in text
    assert "\nStairClimber | missing (1 unfinished) |" in text
    assert "unfinished: seeds started and not done" in text


def test_an_entry_with_no_done_cell_counts_its_unfinished_ones(tmp_path) -> None:
    experiment = parse_experiment(TINY)
    store = Store(tmp_path)
    store.save_experiment(experiment)
    _stopped_run(store, cells_of(experiment, "Maze")[0])
    build_report(store, tmp_path / "report")
    text = (tmp_path / "report" / "results.md").read_text(encoding="utf-8")
    assert "No cell done yet, of 4; 1 unfinished (interrupted or running)." in text
    assert "`karel experiment status experiments/tiny.toml` lists them" in text


def cells_of(experiment, task: str) -> list:
    return [c for c in experiment.cells() if c.params["task"] == task]


def test_every_shipped_experiment_parses_and_compares_with_known_rows() -> None:
    rows = published_rows()
    files = sorted((ROOT / "experiments").glob("*.toml"))
    assert {f.stem for f in files} >= {
        "lelis-carvalho", "hprl-tables-1-2", "table4-latent", "dense-vs-episodic", "table3-ood",
    }  # fmt: skip
    for path in files:
        experiment = load_experiment(path)
        assert experiment.name == path.stem
        assert list(experiment.cells())
        for entry in (*experiment.methods, *experiment.models, *experiment.reconstructions):
            for row_id in entry.compare:
                assert row_id in rows, f"{path.name}: unknown published row {row_id}"


def test_published_numbers_name_their_sources() -> None:
    data = tomllib.loads((ROOT / "rl/experiments/published.toml").read_text(encoding="utf-8"))
    rows = published_rows()
    assert len(rows) == len(data["rows"])
    for row in rows.values():
        assert row.paper and row.table and row.row and row.values
        assert row.provenance in ("ran", "copied")
    leaps = rows["hprl-leaps"]
    assert leaps.provenance_of("Maze") == "copied" and leaps.provenance_of("DoorKey") == "ran"
    assert rows["carvalho2024-hc-median"].value("Seeder") == 16723


def test_the_committed_report_is_generated_from_the_committed_store(tmp_path, monkeypatch) -> None:
    import matplotlib.pyplot as plt

    from rl.experiments import figures

    # The markdown is the check; rendering its 65 figures (three quarters of the time) is not,
    # so each figure is closed unsaved and its file left empty (the figure tests draw theirs).
    def close_unsaved(figure, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"")
        plt.close(figure)

    monkeypatch.setattr(figures, "_save", close_unsaved)
    store_copy = tmp_path / "results"
    shutil.copytree(ROOT / "results", store_copy)
    build_report(Store(store_copy), tmp_path / "docs", shown_store="results")
    generated = (tmp_path / "docs" / "results.md").read_text(encoding="utf-8")
    committed = (ROOT / "docs" / "results.md").read_text(encoding="utf-8")
    assert generated == committed, "regenerate: karel experiment report results --out docs"


def test_no_solve_figure_when_no_seed_solved(tmp_path) -> None:
    from rl.experiments.figures import solve_distribution
    from rl.experiments.summary import Group

    unsolved = Group("e", "chc", {"task": "Snake"}, 2, RAN, 2, metrics={"to_solve": [None, None]})
    assert solve_distribution([unsolved], tmp_path / "f.png", "t") is None
    assert not (tmp_path / "f.png").exists()
    solved = Group("e", "chc", {"task": "Maze"}, 2, RAN, 2, metrics={"to_solve": [40, None]})
    assert solve_distribution([unsolved, solved], tmp_path / "f.png", "t") is not None
    assert (tmp_path / "f.png").exists()


TINY_VAE = """
name = "tiny-table4"
kind = "vae"
data = "{data}"
seeds = [0]

[[models]]
label = "tiny"
latents = [8, 16]
epochs = 1
train_programs = 24
validation_programs = 8

[[methods]]
label = "CEM"
method = "cem"
model = "tiny"
suites = ["lelis"]
tasks = ["Maze"]
budget = 64
compare = ["hprl-t4-cleanhouse"]
"""


def test_a_vae_experiments_searches_use_the_models_its_cells_trained(tmp_path) -> None:
    from karel_cli import main
    from synth.dataset import DatasetConfig, generate_dataset

    data = tmp_path / "data"
    generate_dataset(DatasetConfig(n=40, seed=3, chunk_size=40), data, progress=False)
    path = tmp_path / "tiny-table4.toml"
    path.write_text(TINY_VAE.format(data=data), encoding="utf-8")
    experiment = load_experiment(path)
    vae_8, vae_16, cem_8, cem_16 = experiment.cells()
    assert (vae_8.kind, cem_8.kind) == ("vae", "search")
    for vae, cem in ((vae_8, cem_8), (vae_16, cem_16)):
        assert cem.requires == (vae.id,) and cem.params["latent"] == vae.params["latent"]
        assert cem.params["config"] == {"model": f"cells/{vae.id}/model"}
    assert cem_8.id.startswith("cem_lelis_Maze_b64_z8_s0_")

    store_dir = tmp_path / "store"
    run = ["experiment", "run", str(path), "--store", str(store_dir), "--no-progress"]
    assert main([*run, "--workers", "2"]) == 0  # the searches wait for their models
    store = Store(store_dir)
    for vae, cem in ((vae_8, cem_8), (vae_16, cem_16)):
        result = json.loads((store.cell_dir(cem.id) / "run" / "result.json").read_text())
        assert result["config"]["model"] == str(store.cell_dir(vae.id) / "model")
        assert store.read_done(cem.id)["metrics"]["final_return"] == result["best_return"]
    out = tmp_path / "report"
    assert main(["experiment", "report", str(store_dir), "--out", str(out)]) == 0
    markdown = (out / "results.md").read_text(encoding="utf-8")
    header = next(line for line in markdown.splitlines() if line.startswith("latent |"))
    assert "| CEM: Maze |" in header and "paper: HPRL on CleanHouse" in header
    row_16 = next(line for line in markdown.splitlines() if line.startswith("16 |"))
    assert "(n=1)" in row_16.split(" | ")[4] and row_16.split(" | ")[5] == "0.47"

    # A model cell imported as a summary has no model to search with: its searches say so.
    bare = Store(tmp_path / "bare")
    for vae in (vae_8, vae_16):
        metrics = {"program_accuracy": 0.5, "execution_accuracy": 0.5}
        bare.write_done({"cell": vae.to_json(), "source": "imported", "metrics": metrics})
    summary = run_cells(bare, [cem_8], RunOptions(workers=1, progress=False))
    [(cell_id, reason)] = summary.failed
    assert cell_id == cem_8.id and "the model this cell searches with is not there" in reason


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            ('model = "tiny"\nsuites', 'model = "big"\nsuites'),
            "no \\[\\[models\\]\\] entry is labelled 'big'",
        ),
        (('model = "tiny"\nsuites', "suites"), "model: missing"),
        (('method = "cem"', 'method = "random"'), "random searches no program embedding"),
        (('label = "CEM"', 'label = "tiny"'), "also a \\[\\[models\\]\\] entry's label"),
    ],
)
def test_bad_searches_of_a_vae_experiment_say_what_is_wrong(change, message) -> None:
    with pytest.raises(KarelError, match=message):
        parse_experiment(TINY_VAE.format(data="d").replace(*change), "t.toml")


def test_a_search_experiment_has_no_model_entries_to_name() -> None:
    text = TINY.replace('method = "hc"', 'method = "cem"\nmodel = "tiny"')
    with pytest.raises(KarelError, match='names a \\[\\[models\\]\\] entry of a kind = "vae"'):
        parse_experiment(text, "t.toml")


def test_a_vae_grid_trains_each_cell_and_reports_its_reconstruction(tmp_path, capsys) -> None:
    from karel_cli import main
    from synth.dataset import DatasetConfig, generate_dataset

    data = tmp_path / "data"
    generate_dataset(DatasetConfig(n=40, seed=3, chunk_size=40), data, progress=False)
    path = tmp_path / "tiny-vae.toml"
    path.write_text(
        f"""
name = "tiny-vae"
title = "A tiny latent-size grid"
kind = "vae"
data = "{data}"
seeds = [0]

[[models]]
label = "tiny"
latents = [8, 16]
epochs = 2
train_programs = 24
validation_programs = 8
compare = ["hprl-t4-program"]
""",
        encoding="utf-8",
    )
    store_dir = tmp_path / "store"
    run = ["experiment", "run", str(path), "--store", str(store_dir), "--no-progress"]
    assert main([*run, "--workers", "1"]) == 0
    assert "2 cells ran" in capsys.readouterr().err
    store, experiment = Store(store_dir), load_experiment(path)
    cells = list(experiment.cells())
    assert [c.params["latent"] for c in cells] == [8, 16]
    for cell in cells:
        record = store.read_done(cell.id)
        assert record is not None and record["metrics"]["budget_unit"] == "epochs"
        assert 0.0 <= record["metrics"]["program_accuracy"] <= 1.0
        curve = json.loads((store.cell_dir(cell.id) / "curve.json").read_text())
        assert [epoch for epoch, _ in curve["points"]] == [1, 2]
        # The cell's model folder is a complete `karel train-vae` output.
        assert (store.cell_dir(cell.id) / "model" / "metrics.csv").exists()
    group_8, group_16 = groups(store, experiment)
    assert group_8.status == RAN and group_8.n == 1 and group_16.status == RAN
    first = store.read_done(cells[0].id)
    assert first is not None and group_8.mean == first["metrics"]["program_accuracy"]
    out = tmp_path / "report"
    assert main(["experiment", "report", str(store_dir), "--out", str(out)]) == 0
    markdown = (out / "results.md").read_text(encoding="utf-8")
    assert "A tiny latent-size grid" in markdown and "(n=1)" in markdown


def test_a_reconstruction_grid_scores_each_target_and_reports_table_3(tmp_path, capsys) -> None:
    import torch

    from karel_cli import main
    from synth.vae.checkpoint import MODEL_FILE, save_checkpoint
    from synth.vae.config import ModelConfig
    from synth.vae.model import ProgramVAE
    from synth.vae.ood import make_targets, score

    torch.manual_seed(0)
    model_dir = tmp_path / "model"
    save_checkpoint(model_dir / MODEL_FILE, ProgramVAE(ModelConfig(hidden=16, latent=8)))
    path = tmp_path / "tiny-ood.toml"
    path.write_text(
        f"""
name = "tiny-ood"
title = "A tiny Table 3"
kind = "reconstruction"
seeds = [0, 1]

[[models]]
label = "tiny, encode"
model = "{model_dir}"
lengths = [25, 50]
targets = 2
compare = ["hprl-t3-leaps"]

[[models]]
label = "tiny, cem"
model = "{model_dir}"
method = "cem"
lengths = [25]
targets = 1
budget = 20
reward = "states"
""",
        encoding="utf-8",
    )
    experiment = load_experiment(path)
    cells = list(experiment.cells())
    assert [(c.params["method"], c.params["length"], c.seed) for c in cells] == [
        ("encode", 25, 0), ("encode", 25, 1), ("encode", 50, 0), ("encode", 50, 1), ("cem", 25, 0),
        ("cem", 25, 1),
    ]  # fmt: skip
    assert cells[0].id.startswith("ood_encode_L25_s0_") and cells[0].params["budget"] is None
    store_dir = tmp_path / "store"
    run = ["experiment", "run", str(path), "--store", str(store_dir), "--no-progress"]
    assert main([*run, "--workers", "1"]) == 0
    assert "6 cells ran" in capsys.readouterr().err
    store = Store(store_dir)
    record = store.read_done(cells[2].id)
    assert record is not None and record["metrics"]["targets"] == 2
    # The stored scores are those of the stored programs on the regenerated targets.
    targets = make_targets(50, 2, seed=0)
    folder = store.cell_dir(cells[2].id) / "targets"
    from karel_lang.parser import parse

    for index, target in enumerate(targets):
        entry = json.loads((folder / f"{index:03d}.json").read_text())
        assert tuple(score(parse(entry["program"]), target)) == (entry["actions"], entry["states"])
    encode_25, encode_50, cem_25 = groups(store, experiment)
    assert encode_25.status == RAN and encode_25.metrics["targets"] == 4
    assert encode_50.metrics["targets"] == 4
    assert cem_25.metrics["targets"] == 2
    out = tmp_path / "report"
    assert main(["experiment", "report", str(store_dir), "--out", str(out)]) == 0
    markdown = (out / "results.md").read_text(encoding="utf-8")
    assert "A tiny Table 3" in markdown and "\n25 | " in markdown and "0.59" in markdown
    # A retrained model makes new cells.
    save_checkpoint(model_dir / MODEL_FILE, ProgramVAE(ModelConfig(hidden=16, latent=4)))
    assert next(iter(load_experiment(path).cells())).id != cells[0].id
    bad = path.read_text().replace('reward = "states"', 'reward = "tokens"')
    with pytest.raises(KarelError, match="reward: expected one of actions, states"):
        parse_experiment(bad)
    with pytest.raises(KarelError, match="only the cem method"):
        parse_experiment(path.read_text().replace("targets = 2", "targets = 2\nbudget = 5"))


HPRL_TINY = """
name = "hprl-tiny"
seeds = [1]
suites = ["hprl"]
tasks = ["Maze"]
checkpoints = [100]

[[methods]]
label = "PPO"
method = "hprl-ppo"
budget = 1024
"""


def test_an_rl_grid_reports_the_evaluation_return_and_the_authors_logged_metric(tmp_path):
    experiment = parse_experiment(HPRL_TINY)
    store = Store(tmp_path)
    cells = list(experiment.cells())
    run_cells(store, cells, RunOptions(workers=1, progress=False))
    curve = json.loads((store.cell_dir(cells[0].id) / "curve.json").read_text())
    logged = [y for _, y in curve["training"] if y is not None]
    assert logged, "1,024 macro steps end some training episodes"
    store.save_experiment(experiment)
    build_report(store, tmp_path / "report")
    text = (tmp_path / "report" / "results.md").read_text(encoding="utf-8")
    lines = text.splitlines()
    at = next(i for i, line in enumerate(lines) if line.startswith("task | @1e2"))
    assert lines[at].endswith("| last-10 training return")
    row = next(line for line in lines[at:] if line.startswith("Maze | "))
    assert row.endswith(f"| {logged[-1]:.3f}")
    assert "the authors' logged metric" in text


REWARDS_TINY = """
name = "rewards-tiny"
title = "Dense against episodic, tiny"
seeds = [1]
suites = ["hprl"]
tasks = ["Maze"]

[[methods]]
label = "dense"
method = "hprl-ppo"
budget = 1024

[[methods]]
label = "episodic"
method = "hprl-ppo"
budget = 1024
config = { reward = "episodic" }
"""


def test_the_dense_against_episodic_figure_draws_both_rewards(tmp_path, monkeypatch):
    """An entry that sets no reward has the default one, dense."""
    from rl.experiments import figures

    experiment = parse_experiment(REWARDS_TINY)
    store = Store(tmp_path)
    run_cells(store, list(experiment.cells()), RunOptions(workers=1, progress=False))
    store.save_experiment(experiment)
    drawn: list[list[str]] = []
    plot = figures.dense_vs_episodic

    def spy(groups, path, title):
        drawn.append(sorted(figures.reward_of(g) for g in groups))
        return plot(groups, path, title)

    monkeypatch.setattr(figures, "dense_vs_episodic", spy)
    build_report(store, tmp_path / "report")
    assert drawn == [["dense", "episodic"]]
    text = (tmp_path / "report" / "results.md").read_text(encoding="utf-8")
    assert text.count("with dense and with episodic reward") == 2  # the image and its caption
    figure = tmp_path / "report" / "figures" / "rewards-tiny-reward.png"
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "figures/rewards-tiny-reward.png" in text


def test_best_at_is_the_best_so_far_also_on_a_curve_that_falls():
    # An RL trainer's curve holds each evaluation's return (hprl-ppo's TopOff fell from 0.43
    # to 0.10); a search's holds its best so far. The table's @N and the figures read both.
    falling = [[512, 0.31], [1024, 0.43], [1536, 0.10], [2048, 0.24]]
    assert [best_at(falling, x) for x in (100, 512, 1536, 4096)] == [None, 0.31, 0.43, 0.43]
    rising = [[1, 0.2], [5, 0.5], [9, 0.9]]
    assert [best_at(rising, x) for x in (4, 5, 100)] == [0.2, 0.5, 0.9]
