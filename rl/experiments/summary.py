"""From stored cells to table entries: mean ± std over the seeds an experiment asks for.

A group is one (method entry, suite, task, budget) of a search experiment, one (model entry,
latent) of a VAE experiment, or one (model entry, target length) of a reconstruction
experiment. It is `ran` when every seed's cell is done, `imported` when no
complete set of cells is there but an imported aggregate of exactly those seeds is, `partial`
when some seeds are done (the numbers then cover only those, and say so), `missing` otherwise.
A group also counts its unfinished cells, started and not done (interrupted: a checkpoint is
there; or running now): their numbers never enter the mean, but the report says how many seeds
are on the way.
Standard deviations are over seeds, population form (divide by n), as the earlier benchmark
scripts computed them.
"""

from __future__ import annotations

import json
import math
import statistics
from dataclasses import dataclass, field
from typing import Any

from rl.experiments.spec import Cell, Experiment
from rl.experiments.store import CellState, Store

__all__ = ["Group", "best_at", "groups"]

RAN, IMPORTED, PARTIAL, MISSING = "ran", "imported", "partial", "missing"


def best_at(points: list[list[float]], x: float) -> float | None:
    """The best value at or before `x` on a curve of (x, value) points. A search's curve holds
    its best so far already; an RL trainer's (`hprl-ppo`, `drl`, ...) holds each evaluation's
    return, which can fall, so this takes the running maximum."""
    best = None
    for used, value in points:
        if used is None or value is None or used > x:
            break
        best = value if best is None else max(best, value)
    return best


@dataclass
class Group:
    """One table entry of an experiment and the runs behind it."""

    experiment: str
    label: str
    key: dict[str, Any]  # method, suite, task, budget / latent, epochs
    expected: int  # seeds the experiment asks for
    status: str = MISSING
    n: int = 0
    unfinished: int = 0  # cells started and not done: interrupted or running
    mean: float | None = None
    std: float | None = None
    metrics: dict[str, Any] = field(default_factory=dict)
    source: str | None = None  # an imported aggregate's source
    records: list[dict[str, Any]] = field(default_factory=list)  # the per-seed done.json
    curves: list[dict[str, Any]] = field(default_factory=list)  # their curve.json


def _read_curve(store: Store, cell_id: str) -> dict[str, Any] | None:
    try:
        return json.loads((store.cell_dir(cell_id) / "curve.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None


def _aggregate_key(params: dict[str, Any]) -> str:
    keep = {k: v for k, v in params.items() if k != "seed"}
    return json.dumps(keep, sort_keys=True)


def _last_training_return(curve: dict[str, Any]) -> float | None:
    values = [y for _, y in curve.get("training") or [] if y is not None]
    return values[-1] if values else None


def _search_stats(group: Group, records: list[dict[str, Any]], checkpoints: tuple[int, ...]):
    finals = [r["metrics"]["final_return"] for r in records]
    group.n = len(records)
    group.mean = statistics.fmean(finals)
    group.std = statistics.pstdev(finals)
    to_solve = [r["metrics"].get("evaluations_to_solve") for r in records]
    median = statistics.median([math.inf if n is None else n for n in to_solve])
    rates = [
        r["metrics"]["evaluations"] / r["metrics"]["wall_time"]
        for r in records
        if r["metrics"].get("wall_time")
    ]
    at: dict[str, float] = {}
    budget = group.key["budget"]
    for checkpoint in checkpoints:
        if checkpoint > budget or not group.curves:
            continue
        values = [best_at(curve["points"], checkpoint) for curve in group.curves]
        reached = [v for v in values if v is not None]
        if len(group.curves) == len(records) and len(reached) == len(values):
            at[str(checkpoint)] = statistics.fmean(reached)
    # The RL strategies' curves also carry the authors' logged metric (mean return of the
    # last 10 training episodes); its value at the end of each run, when every run has one.
    last_training = [_last_training_return(curve) for curve in group.curves]
    logged = [v for v in last_training if v is not None]
    complete = bool(logged) and len(logged) == len(group.curves) == len(records)
    group.metrics = {
        "training_return": statistics.fmean(logged) if complete else None,
        "solved": sum(int(r["metrics"].get("solved", 0)) for r in records),
        "median_evaluations_to_solve": None if math.isinf(median) else median,
        "evaluations_per_second": statistics.fmean(rates) if rates else None,
        "mean_best_at": at,
        "budget_unit": records[0]["metrics"].get("budget_unit"),
        "evaluations": statistics.fmean(r["metrics"]["evaluations"] for r in records),
        "executions": statistics.fmean(r["metrics"].get("executions") or 0 for r in records),
        "to_solve": to_solve,
    }


def groups(store: Store, experiment: Experiment) -> list[Group]:
    """The table entries of `experiment`, in grid order, from what `store` holds."""
    aggregates: dict[str, dict[str, Any]] = {}
    for record in store.done_records():
        cell = record["cell"]
        if cell["kind"] == "aggregate":
            aggregates[_aggregate_key(cell["params"])] = record
    by_group: dict[tuple[str, str], list[Cell]] = {}
    for cell in experiment.cells():
        key = json.dumps(cell.across_seeds, sort_keys=True)
        by_group.setdefault((cell.label, key), []).append(cell)
    result: list[Group] = []
    for (label, _), cells in by_group.items():
        params = cells[0].across_seeds
        group = Group(experiment.name, label, params, expected=len(cells))
        records = [r for r in (store.read_done(c.id) for c in cells) if r is not None]
        group.records = records
        done = {r["cell"]["id"] for r in records}  # their done.json is read already
        group.unfinished = sum(
            store.state(c) in (CellState.INTERRUPTED, CellState.RUNNING)
            for c in cells
            if c.id not in done
        )
        group.curves = [
            c for c in (_read_curve(store, r["cell"]["id"]) for r in records) if c is not None
        ]
        seeds = [c.seed for c in cells]
        imported = aggregates.get(
            _aggregate_key({**params, "kind_of": cells[0].kind, "seeds": seeds})
        )
        if records and (len(records) == len(cells) or imported is None):
            group.status = RAN if len(records) == len(cells) else PARTIAL
            if cells[0].kind == "search":
                _search_stats(group, records, experiment.checkpoints)
            elif cells[0].kind == "reconstruction":
                _reconstruction_stats(group, records)
            else:
                _vae_stats(group, records)
        elif imported is not None:
            group.status = IMPORTED
            metrics = imported["metrics"]
            group.n = metrics["n"]
            group.mean = metrics.get("final_return")
            group.std = metrics.get("std_return")
            group.metrics = dict(metrics)
            group.source = imported["source"]
        result.append(group)
    return result


def _vae_stats(group: Group, records: list[dict[str, Any]]) -> None:
    program = [r["metrics"]["program_accuracy"] for r in records]
    execution = [r["metrics"]["execution_accuracy"] for r in records]
    group.n = len(records)
    group.mean = statistics.fmean(program)
    group.std = statistics.pstdev(program)
    group.metrics = {
        "program_accuracy": group.mean,
        "program_std": group.std,
        "execution_accuracy": statistics.fmean(execution),
        "execution_std": statistics.pstdev(execution),
        "wall_time": statistics.fmean(r["metrics"].get("wall_time") or 0 for r in records),
        "sources": sorted({r.get("source", "ran") for r in records}),
    }


def _reconstruction_stats(group: Group, records: list[dict[str, Any]]) -> None:
    """Means and stds over every target of every seed (the targets are the samples)."""
    actions = [point[1] for curve in group.curves for point in curve["points"]]
    states = [point[1] for curve in group.curves for point in curve.get("states", [])]
    if len(group.curves) != len(records) or not actions:  # a curve file is missing
        actions = [r["metrics"]["action_similarity"] for r in records]
        states = [r["metrics"]["state_similarity"] for r in records]
    group.n = len(records)
    group.mean = statistics.fmean(actions)
    group.std = statistics.pstdev(actions)
    group.metrics = {
        "action_similarity": group.mean,
        "action_std": group.std,
        "state_similarity": statistics.fmean(states),
        "state_std": statistics.pstdev(states),
        "targets": len(actions),
        "wall_time": statistics.fmean(r["metrics"].get("wall_time") or 0 for r in records),
    }
