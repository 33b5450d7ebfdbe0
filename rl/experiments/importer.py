"""Bringing results measured before the store existed into it, with honest provenance.

The earlier benchmark scripts kept only per-task summaries of their search runs
(`benchmarks/results/search_<suite>_<method>.json`: mean, std, solved count and median over the
seeds, best-so-far means at 10^2..10^6), so each becomes an *aggregate* cell that the report
uses until the per-seed cells are run. The embedding-dimension ablation
(`vae_ablation.json`) and the shipped model's training (`metrics.csv`) were single trainings,
so they become ordinary VAE cells. Every imported record names the file it came from and the
commit that last changed it.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from karel_lang.errors import KarelError
from karel_lang.fileio import atomic_write_json
from rl.experiments.cells import EVALUATIONS
from rl.experiments.provenance import file_commit, now
from rl.experiments.spec import Cell, cell_id
from rl.experiments.store import Store

__all__ = ["import_benchmarks", "import_vae_run"]


def _provenance(path: Path, command: str | None) -> dict[str, Any]:
    return {
        **file_commit(path),
        "imported_from": str(path),
        "imported": now(),
        **({"command": command} if command else {}),
        "finished": None,
    }


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as error:
        raise KarelError(f"{path}: cannot read results: {error}") from None


def _search_file(store: Store, path: Path, shown: str) -> int:
    data = _read_json(path)
    if "seeds" not in data or "rows" not in data:
        return 0  # a throughput table: not a grid of runs
    count = 0
    for row in data["rows"]:
        params = {
            "kind_of": "search",
            "method": data["method"],
            "suite": data["suite"],
            "task": row["task"],
            "budget": data["budget"],
            "config": data.get("config", {}),
            "seeds": data["seeds"],
        }
        metrics = {
            "n": row["seeds"],
            "final_return": row["final_mean"],
            "std_return": row["final_std"],
            "solved": row["solved"],
            "median_evaluations_to_solve": row["median_evaluations_to_solve"],
            "mean_best_at": row["mean_best_at"],
            "evaluations_per_second": row.get("evaluations_per_second"),
            "budget_unit": EVALUATIONS,
        }
        record = {
            "cell": {
                "kind": "aggregate",
                "params": params,
                "label": data["method"],
                "id": cell_id("aggregate", params),
            },
            "source": f"imported from {shown} (a per-task summary; the per-seed runs were "
            "not kept)",
            "metrics": metrics,
            "provenance": _provenance(path, None),
        }
        store.write_done(record)
        count += 1
    return count


def import_vae_run(
    store: Store, params: dict[str, Any], metrics: dict[str, Any], curve: dict | None,
    path: Path, shown: str,
) -> None:  # fmt: skip
    """Store one VAE training measured earlier as a done cell."""
    cell = Cell("vae", params, "vae")
    record = {
        "cell": cell.to_json(),
        "source": f"imported from {shown}",
        "metrics": metrics,
        "provenance": _provenance(path, None),
    }
    if curve is not None:
        atomic_write_json(store.cell_dir(cell.id) / "curve.json", curve)
    store.write_done(record)


def _ablation(store: Store, path: Path, shown: str) -> int:
    data = _read_json(path)
    for row in data["rows"]:
        latent = row["latent"]
        params = {
            "data": data["data"],
            "latent": latent,
            "compressed": latent,
            "executor_hidden": latent,
            "epochs": data["epochs"],
            "train_programs": data["train_programs"],
            "validation_programs": data["validation_programs"],
            "seed": 0,  # the script never set --seed: train-vae's default
        }
        metrics = {
            "program_accuracy": row["program_accuracy"],
            "execution_accuracy": row["execution_accuracy"],
            "best_epoch": row["best_epoch"],
            "wall_time": row["train_seconds"],
            "budget_unit": "epochs",
        }
        import_vae_run(store, params, metrics, None, path, shown)
    return len(data["rows"])


def _model_folder(store: Store, folder: Path, shown: str) -> int:
    config = _read_json(folder / "config.json")
    try:
        with open(folder / "metrics.csv", encoding="utf-8", newline="") as file:
            history = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(file)]
    except OSError as error:
        raise KarelError(f"{folder}: cannot read metrics.csv: {error.strerror}") from None
    model, train = config["model"], config["train"]
    params = {
        "data": config["data"]["directory"],
        "latent": model["latent"],
        "compressed": model["compressed"],
        "executor_hidden": model["executor_hidden"],
        "epochs": train["epochs"],
        "train_programs": train["train_programs"],
        "validation_programs": train["validation_programs"],
        "seed": train["seed"],
    }
    best = max(history, key=lambda r: (r["program_accuracy"], r["execution_accuracy"]))
    metrics = {
        "program_accuracy": best["program_accuracy"],
        "execution_accuracy": best["execution_accuracy"],
        "best_epoch": int(best["epoch"]),
        "wall_time": sum(r["epoch_seconds"] for r in history),
        "budget_unit": "epochs",
    }
    curve = {
        "x": "epoch",
        "y": "program_accuracy",
        "points": [[int(r["epoch"]), r["program_accuracy"]] for r in history],
        "execution": [[int(r["epoch"]), r["execution_accuracy"]] for r in history],
    }
    import_vae_run(store, params, metrics, curve, folder / "metrics.csv", shown)
    return 1


def import_benchmarks(
    store: Store, results: str | Path, models: tuple[str | Path, ...] = (), root: Path | None = None
) -> int:
    """Import every search and ablation result file in `results` and each trained model folder
    in `models`; returns the number of records written. `root` shortens the paths shown."""

    def shown(path: Path) -> str:
        try:
            return str(path.resolve().relative_to((root or Path.cwd()).resolve()))
        except ValueError:
            return str(path)

    folder = Path(results)
    if not folder.is_dir():
        raise KarelError(f"{folder}: not a folder of benchmark results")
    count = 0
    for path in sorted(folder.glob("search_*.json")):
        count += _search_file(store, path, shown(path))
    ablation = folder / "vae_ablation.json"
    if ablation.exists():
        count += _ablation(store, ablation, shown(ablation))
    for model in models:
        count += _model_folder(store, Path(model), shown(Path(model) / "metrics.csv"))
    return count
