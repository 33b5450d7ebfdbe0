"""One table of the latent strategies on both suites, from `benchmarks/search.py` JSON results.

Reads `RESULTS/search_<suite>_<method>.json` for the suites hprl and lelis and the methods
best-sampled, cem and cebs (whichever exist) and prints, per task, the final mean ± std over
seeds of each, with the published number (where there is one) in parentheses:

    .venv/bin/python benchmarks/latent_table.py [--results benchmarks/results]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

SUITES = ("hprl", "lelis")
METHODS = ("best-sampled", "cem", "cebs")


def _cell(row: dict | None) -> str:
    if row is None:
        return "–"
    text = f"{row['final_mean']:.2f} ± {row['final_std']:.2f}"
    if row.get("published_final") is not None:
        text += f" ({row['published_final']:.2f})"
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--results", default="benchmarks/results", help="directory of the search JSON files"
    )
    args = parser.parse_args(argv)
    tables: dict[tuple[str, str], dict[str, dict]] = {}
    meta: list[str] = []
    tasks: list[str] = []
    for suite in SUITES:
        for method in METHODS:
            path = Path(args.results) / f"search_{suite}_{method}.json"
            if not path.exists():
                continue
            data = json.loads(path.read_text(encoding="utf-8"))
            rows = {row["task"]: row for row in data["rows"]}
            tables[(suite, method)] = rows
            tasks += [task for task in rows if task not in tasks]
            seeds = len(data.get("seeds", []))
            meta.append(f"{suite} {method}: budget {data['budget']:,}, {seeds} seeds")
    if not tables:
        print(f"no search_<suite>_<method>.json files in {args.results}", file=sys.stderr)
        return 1
    columns = [key for key in ((s, m) for s in SUITES for m in METHODS) if key in tables]
    header = ["task", *[f"{suite}: {method}" for suite, method in columns]]
    print(" | ".join(header))
    print(" | ".join("---" for _ in header))
    for task in tasks:
        print(" | ".join([task, *[_cell(tables[key].get(task)) for key in columns]]))
    print()
    print("; ".join(meta))
    return 0


if __name__ == "__main__":
    sys.exit(main())
