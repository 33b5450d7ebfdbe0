"""Running one cell into its store folder: resumable, atomic, with provenance.

`run_cell` is what every backend calls (in a pool process, or as a Ray task on any node). It
takes a lease on the folder, resumes from the cell's checkpoint when there is one, writes the
result, curve, program and provenance, and last of all `done.json`. Running a cell that is done
returns its record without running anything, so a retried task (a lost Ray worker) is harmless.
"""

from __future__ import annotations

import json
import os
import socket
import statistics
import time
from pathlib import Path
from typing import Any

from karel_lang.errors import KarelError
from karel_lang.fileio import atomic_write_json, atomic_write_text
from rl.experiments.provenance import now, provenance
from rl.experiments.spec import Cell
from rl.experiments.store import DONE_FILE, LEASE_FILE, Store, hold_cell

__all__ = ["EVALUATIONS", "run_cell"]

EVALUATIONS = "program evaluations"


def _search_metrics(result: dict[str, Any], suite: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """The metrics and the learning curve of a finished search run's result.json."""
    from rl.tasks.table import SUITES

    report = result.get("report", {})
    unit = report.get("budget_unit", EVALUATIONS)
    # One evaluation runs the program on every configuration of the suite; a macro step runs
    # one sub-program on one state.
    per_unit = SUITES[suite].n_configs if unit == EVALUATIONS else 1
    metrics = {
        "final_return": result["best_return"],
        "solved": int(bool(result["solved"])),
        "evaluations": result["evaluations"],
        "evaluations_to_solve": result["evaluations_to_solve"],
        "budget_unit": unit,
        "executions_per_unit": per_unit,
        "executions": result["evaluations"] * per_unit,
        "wall_time": result["wall_time"],
    }
    if report.get("curve"):
        # An RL strategy's own curve: the evaluation return against its budget unit (macro
        # steps for the hprl strategies, env steps for the deep-RL baselines).
        x = unit.replace(" ", "_")
        curve = {
            "x": x,
            "y": "evaluation_return",
            "points": [[point.get(x), point.get("evaluation_return")] for point in report["curve"]],
            "training": [[point.get(x), point.get("training_return")] for point in report["curve"]],
        }
    else:
        curve = {"x": unit, "y": "best_return", "points": result["history"]}
    return metrics, curve


def _run_search(cell: Cell, directory: Path) -> tuple[dict[str, Any], dict[str, Any], str | None]:
    from rl.evaluate import Evaluator
    from synth.runner import CHECKPOINT_FILE, RESULT_FILE, RunSpec, run_search

    params = cell.params
    run_dir = directory / "run"
    result_path = run_dir / RESULT_FILE
    if not result_path.exists():  # else: it ended but was killed before done.json
        evaluator = Evaluator(params["task"], params["suite"])
        config = dict(params["config"])
        store_root = directory.parent.parent
        teacher = config.get("teacher")
        if teacher and not Path(teacher).is_absolute():  # an experiment's teacher cell
            config["teacher"] = str(store_root / teacher)
        model = config.get("model")
        if model and _names_a_required_cell(model, cell):  # a VAE experiment's model cell
            folder = store_root / model
            if not (folder / "model.pt").is_file():
                raise KarelError(
                    f"{folder}: the model this cell searches with is not there (a cell imported "
                    "as a summary keeps no model; delete its done.json to train it)"
                )
            config["model"] = str(folder)
        spec = RunSpec(
            params["method"], evaluator.search_problem(), params["budget"], params["seed"],
            config,
        )  # fmt: skip
        resume = (run_dir / CHECKPOINT_FILE).exists()
        run_search(spec, evaluator, out_dir=run_dir, resume=resume, progress=False)
    result = json.loads(result_path.read_text(encoding="utf-8"))
    metrics, curve = _search_metrics(result, params["suite"])
    return metrics, curve, result.get("best_program")


def _names_a_required_cell(path: str, cell: Cell) -> bool:
    """Whether `path` is a store-relative `cells/ID/...` folder of a cell `cell` requires."""
    parts = Path(path).parts
    return len(parts) >= 2 and parts[0] == "cells" and parts[1] in cell.requires


def _run_vae(cell: Cell, directory: Path) -> tuple[dict[str, Any], dict[str, Any], None]:
    from synth.vae.checkpoint import LAST_FILE
    from synth.vae.config import ModelConfig, TrainConfig, preset
    from synth.vae.data import load_splits
    from synth.vae.train import train_vae

    params = cell.params
    chosen = preset(params.get("preset", "hprl"))
    model_values = dict(chosen.model)
    if model_values.get("compressed") == 0:  # LEAPS: one size for the latent and the GRUs
        model_values |= dict.fromkeys(("latent", "hidden", "executor_hidden"), params["latent"])
    else:
        sizes = ("latent", "compressed", "executor_hidden")
        model_values |= {k: params[k] for k in sizes if params[k]}
    model_config = ModelConfig(**model_values)
    train_config = TrainConfig(
        **{
            **chosen.train,
            "epochs": params["epochs"],
            "seed": params["seed"],
            "threads": 1,
            "train_programs": params["train_programs"],
            "validation_programs": params["validation_programs"],
        }
    )
    splits = load_splits(
        params["data"],
        max_len=model_config.max_len,
        train_programs=params["train_programs"],
        validation_programs=params["validation_programs"],
    )
    model_dir = directory / "model"
    result = train_vae(
        splits,
        model_dir,
        model_config,
        train_config,
        resume=(model_dir / LAST_FILE).exists(),
        progress=False,
        log=lambda line: None,
    )
    if result.interrupted or result.best is None:
        raise KarelError(f"{model_dir}: training stopped before its first epoch ended")
    best = result.best
    metrics = {
        "program_accuracy": best["program_accuracy"],
        "execution_accuracy": best["execution_accuracy"],
        "best_epoch": result.best_epoch,
        "wall_time": sum(row["epoch_seconds"] for row in result.history),
        "budget_unit": "epochs",
    }
    curve = {
        "x": "epoch",
        "y": "program_accuracy",
        "points": [[row["epoch"], row["program_accuracy"]] for row in result.history],
        "execution": [[row["epoch"], row["execution_accuracy"]] for row in result.history],
    }
    return metrics, curve, None


def _run_reconstruction(cell: Cell, directory: Path) -> tuple[dict[str, Any], dict[str, Any], None]:
    """One (model, method, length, seed) of HPRL's Table 3: each target's program and scores.

    Each target's result is written to `targets/NNN.json` as soon as it is known, so an
    interrupted cell continues with the next target.
    """
    import torch

    from karel_lang.parser import parse
    from karel_lang.printer import to_line
    from synth.vae.ood import make_targets, reconstruct, score

    # One thread, as every cell: a pool worker forked from a process whose OpenMP threads
    # were running would otherwise wait forever on them in its first parallel operation.
    torch.set_num_threads(1)
    params = cell.params
    clock = time.perf_counter()
    targets = make_targets(params["length"], params["targets"], params["seed"])
    folder = directory / "targets"
    results: list[dict[str, Any]] = []
    for index, target in enumerate(targets):
        path = folder / f"{index:03d}.json"
        if path.exists():
            results.append(json.loads(path.read_text(encoding="utf-8")))
            continue
        (program,) = reconstruct(
            params["method"], params["model"], [target], budget=params["budget"] or 1,
            seed=params["seed"] * 1_000 + index, reward=params["reward"],
        )  # fmt: skip
        scores = score(program, target)
        entry: dict[str, Any] = {
            "target": to_line(target.program),
            "program": to_line(program),
            "actions": scores.actions,
            "states": scores.states,
        }
        assert score(parse(entry["program"]), target) == scores  # the text is the program
        atomic_write_json(path, entry)
        results.append(entry)
    actions = [r["actions"] for r in results]
    states = [r["states"] for r in results]
    metrics = {
        "action_similarity": statistics.fmean(actions),
        "action_std": statistics.pstdev(actions),
        "state_similarity": statistics.fmean(states),
        "state_std": statistics.pstdev(states),
        "targets": len(results),
        "wall_time": time.perf_counter() - clock,
        "budget_unit": "evaluations per target" if params["method"] == "cem" else "targets",
    }
    curve = {
        "x": "target",
        "y": "action_similarity",
        "points": [[i, a] for i, a in enumerate(actions)],
        "states": [[i, v] for i, v in enumerate(states)],
    }
    return metrics, curve, None


def run_cell(store_root: str, cell_json: dict[str, Any], backend: str = "local") -> dict[str, Any]:
    """Run one cell into `store_root` (or return its record if it is done); the record."""
    store = Store(store_root)
    cell = Cell.from_json(cell_json)
    done = store.read_done(cell.id)
    if done is not None:
        return done
    directory = store.cell_dir(cell.id)
    with hold_cell(directory):  # CellBusy: another run has it
        # The other run may have finished the cell between our first look and the lock.
        done = store.read_done(cell.id)
        if done is not None:
            return done
        return _run_held(cell, directory, backend)


def _run_held(cell: Cell, directory: Path, backend: str) -> dict[str, Any]:
    """`run_cell` once this process holds the cell's lock."""
    atomic_write_json(directory / "cell.json", cell.to_json())
    lease = directory / LEASE_FILE
    started = now()
    atomic_write_json(lease, {"host": socket.gethostname(), "pid": os.getpid(), "since": started})
    clock = time.perf_counter()
    try:
        if cell.kind == "search":
            metrics, curve, program = _run_search(cell, directory)
        elif cell.kind == "vae":
            metrics, curve, program = _run_vae(cell, directory)
        elif cell.kind == "reconstruction":
            metrics, curve, program = _run_reconstruction(cell, directory)
        else:
            raise KarelError(f"{directory}: unknown cell kind {cell.kind!r}")
        record = {
            "cell": cell.to_json(),
            "source": "ran",
            "metrics": metrics,
            "provenance": provenance(started, time.perf_counter() - clock, backend),
        }
        atomic_write_json(directory / "curve.json", curve)
        if program is not None:
            atomic_write_text(directory / "best.karel", program + "\n")
        atomic_write_json(directory / "provenance.json", record["provenance"])
        atomic_write_json(directory / DONE_FILE, record)  # last: now the cell counts as done
        return record
    finally:
        lease.unlink(missing_ok=True)
