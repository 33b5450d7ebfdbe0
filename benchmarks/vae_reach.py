"""Are known solutions in the latent space? Reach of solving programs, per task and model.

    .venv/bin/python benchmarks/vae_reach.py [--store results] [--suite hprl]
        [--methods hc chc] [--tasks CleanHouse TopOff] [--model hprl-64 leaps-256]
        [--steps 400] [--lr 0.05] [--check-every 10] [FILE.karel ...]
        [--json benchmarks/results/vae_reach.json]

A latent search (LEAPS's CEM, HPRL's meta-policy) can only return what some latent decodes to.
This takes the programs that solved a task in the results store (the `best.karel` of every done
cell of `--methods` on `--suite` whose record says solved; a composed program counts with each
of its parts) and any FILEs given, and for each model and task counts, over the distinct
programs (`synth.vae.reach`):

- `outside`: programs no latent can produce (a token the model's vocabulary lacks, such as
  HPRL's `R=6` and above; or more tokens than its decoder's max_len);
- `embedding`: decoded exactly from their own embedding;
- `fitted`: decoded exactly from a latent fitted by at most `--steps` Adam steps on the
  decoder's likelihood (with the median number of steps);
- `not reached`: neither (not proof that no latent decodes to them).

`solutions reached` counts the solving programs (composed ones whole) every part of which is
reached. When a latent search misses a task whose solutions are reached, the miss is the
search's, not the embedding's.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import torch

from karel_lang.ast import ComposedProgram, Program
from karel_lang.parser import parse_any
from karel_lang.printer import to_line
from rl.experiments.store import Store
from synth.vae.checkpoint import load_model
from synth.vae.reach import latent_reach, why_inexpressible
from synth.vae.shipped import DEFAULT_MODEL, model_directory


def _parts(program: Program | ComposedProgram) -> tuple[str, ...]:
    """The one-line text of each single program of a (composed) program."""
    singles = program.programs if isinstance(program, ComposedProgram) else (program,)
    return tuple(to_line(single) for single in singles)


def solutions_from_store(
    store: Store, suite: str, methods: set[str], tasks: set[str] | None
) -> dict[str, set[tuple[str, ...]]]:
    """Task -> the distinct solving programs (each a tuple of its parts) of the store's cells."""
    found: dict[str, set[tuple[str, ...]]] = defaultdict(set)
    for record in store.done_records():
        cell = record.get("cell", {})
        params = cell.get("params", {})
        if cell.get("kind") != "search" or params.get("suite") != suite:
            continue
        if params.get("method") not in methods or not record.get("metrics", {}).get("solved"):
            continue
        if tasks is not None and params.get("task") not in tasks:
            continue
        file = store.cell_dir(cell["id"]) / "best.karel"
        if file.is_file():
            found[params["task"]].add(_parts(parse_any(file.read_text(), filename=str(file))))
    return found


def reach_table(
    model_name: str, solutions: dict[str, set[tuple[str, ...]]], args: argparse.Namespace
) -> list[dict[str, Any]]:
    """One row per task: the counts of the module docstring, for one model."""
    model = load_model(model_directory(model_name))
    rows = []
    for task in sorted(solutions):
        programs = sorted({part for solution in solutions[task] for part in solution})
        reasons = {p: why_inexpressible(model, p) for p in programs}
        outside = {p for p, reason in reasons.items() if reason is not None}
        too_long = {p for p, reason in reasons.items() if reason and reason.kind == "length"}
        candidates = [p for p in programs if p not in outside]
        began = time.process_time()
        found = latent_reach(
            model, candidates, steps=args.steps, lr=args.lr, check_every=args.check_every
        )
        reaches = dict(zip(candidates, found, strict=True))
        seconds = time.process_time() - began
        fitted = [r.found_at for r in reaches.values() if r.found_at]
        reached = {p for p, r in reaches.items() if r.reached}
        rows.append({
            "model": model_name,
            "task": task,
            "solutions": len(solutions[task]),
            "programs": len(programs),
            "outside": len(outside),
            "outside_vocabulary": len(outside - too_long),
            "outside_length": len(too_long),
            "embedding": sum(1 for r in reaches.values() if r.found_at == 0),
            "fitted": len(fitted),
            "median_steps": statistics.median(fitted) if fitted else None,
            "not_reached": len(candidates) - len(reached),
            "solutions_reached": sum(
                1 for solution in solutions[task] if all(p in reached for p in solution)
            ),
            "cpu_seconds": round(seconds, 2),
        })  # fmt: skip
    return rows


def _print(rows: list[dict[str, Any]], steps: int) -> None:
    header = (
        "| model | task | solutions | programs | outside (vocabulary + length) | embedding "
        f"| fitted (median steps) | not reached in {steps} | solutions reached |"
    )
    print(header)
    print("|" + "---|" * header.count(" | ") + "---|")
    for row in rows:
        median = "" if row["median_steps"] is None else f" ({row['median_steps']:g})"
        print(
            f"| {row['model']} | {row['task']} | {row['solutions']} | {row['programs']} "
            f"| {row['outside']} ({row['outside_vocabulary']} + {row['outside_length']}) "
            f"| {row['embedding']} | {row['fitted']}{median} "
            f"| {row['not_reached']} | {row['solutions_reached']} |"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", metavar="FILE.karel",
                        help="more programs, each file one program or composed program "
                        "(its own row, named after the file)")  # fmt: skip
    parser.add_argument("--store", default="results", help="results store (default: results)")
    parser.add_argument("--suite", default="hprl", help="suite of the cells (default: hprl)")
    parser.add_argument("--methods", nargs="*", default=["hc", "chc"],
                        help="methods whose solving cells count (default: hc chc); "
                        "none: --methods with no value reads no store")  # fmt: skip
    parser.add_argument("--tasks", nargs="+", help="only these tasks (default: all)")
    parser.add_argument("--model", nargs="+", default=[DEFAULT_MODEL],
                        help="shipped model names or model directories "
                        f"(default: {DEFAULT_MODEL})")  # fmt: skip
    parser.add_argument("--steps", type=int, default=400, help="Adam steps per latent (400)")
    parser.add_argument("--lr", type=float, default=0.05, help="Adam's step size (0.05)")
    parser.add_argument("--check-every", type=int, default=10,
                        help="decode the latents every this many steps (10)")  # fmt: skip
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1)")
    parser.add_argument("--json", metavar="PATH", help="also write the rows as JSON")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    solutions: dict[str, set[tuple[str, ...]]] = defaultdict(set)
    if args.methods:
        tasks = set(args.tasks) if args.tasks else None
        store = Store(args.store)
        solutions.update(solutions_from_store(store, args.suite, set(args.methods), tasks))
    for name in args.files:
        solutions[Path(name).name].add(_parts(parse_any(Path(name).read_text(), filename=name)))
    if not solutions:
        print("no solving programs: check --store, --suite, --methods and --tasks", file=sys.stderr)
        return 1
    rows = [row for model in args.model for row in reach_table(model, solutions, args)]
    _print(rows, args.steps)
    if args.json:
        given = sys.argv[1:] if argv is None else argv
        out = {
            "command": " ".join(["benchmarks/vae_reach.py", *given]),
            "machine": platform.platform(),
            "settings": {"steps": args.steps, "lr": args.lr, "check_every": args.check_every},
            "rows": rows,
        }  # fmt: skip
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
