"""Throughput of the language core: parsing, printing, metrics and the two samplers.

    .venv/bin/python benchmarks/language.py [--programs 2000] [--tokens 40] [--repeats 5] \
        [--seed 0] [--json PATH]

The corpus is --programs distinct random programs (lelis sampler, fresh programs) whose length
is within 2 tokens of --tokens. Each row times one operation over the whole corpus, --repeats
times, and reports the median as programs per second and microseconds per program. Sampler
rows time --programs calls of the sampler. One thread, wall clock (`time.perf_counter`), or
with `--clock cpu` the process's CPU time (`time.process_time`), which on a shared machine
leaves out the time other jobs hold the core.

Parse rows: `parse` (the fast path: lark's LALR table in a compiled loop, falling back to lark
on errors only) on the one-line and the indented form, `lark_parse` (lark alone, what `parse`
was before; the error path) on the one-line form, and the two routes that skip text or ASTs:
`vocab.decode` of the programs' leaps ids and `from_tokens.compile_words` (words straight to
the interpreter's code, no AST; its compile cache-free by construction). The table ends with
the fast path's speedup over lark and the 50,000 programs/s target of issue 10.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from karel_lang.ast import Program
from karel_lang.interpreter.from_tokens import compile_words
from karel_lang.metrics import measure
from karel_lang.parser import lark_parse, parse
from karel_lang.printer import to_indented, to_line, to_tokens
from karel_lang.samplers import DatasetSampler, LelisSampler
from karel_lang.vocab import LEAPS, decode, encode

PARSE_TARGET = 50_000  # programs/s at 40 tokens, one core (issue 10)


def corpus(n: int, tokens: int, seed: int) -> list[Program]:
    """`n` distinct lelis programs of `tokens` ± 2 tokens."""
    sampler = LelisSampler(seed=seed)
    seen: dict[str, Program] = {}
    while len(seen) < n:
        program = sampler.program()
        if abs(measure(program).tokens - tokens) <= 2:
            seen.setdefault(to_line(program), program)
    return list(seen.values())


CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


def timed(operation: Callable[[], object], repeats: int, clock: str = "wall") -> float:
    """Median seconds of `operation()` over `repeats` runs, on `clock` (wall or cpu)."""
    now = CLOCKS[clock]
    times = []
    for _ in range(repeats):
        start = now()
        operation()
        times.append(now() - start)
    return statistics.median(times)


def run(n: int, tokens: int, repeats: int, seed: int, clock: str = "wall") -> dict[str, object]:
    programs = corpus(n, tokens, seed)
    lines = [to_line(p) for p in programs]
    indented = [to_indented(p) for p in programs]
    words = [line.split() for line in lines]
    ids = [encode(p, LEAPS) for p in programs]
    for line, program in zip(lines, programs, strict=True):  # the rows time correct parses
        assert parse(line) == lark_parse(line) == program
    mean_tokens = statistics.fmean(len(to_tokens(p)) for p in programs)
    dataset = DatasetSampler("hprl", seed=seed)
    lelis = LelisSampler(seed=seed)

    def each(function: Callable[[object], object], items: Sequence[object]) -> Callable[[], None]:
        def loop() -> None:
            for item in items:
                function(item)

        return loop

    def calls(function: Callable[[], object]) -> Callable[[], None]:
        def loop() -> None:
            for _ in range(n):
                function()

        return loop

    operations: list[tuple[str, Callable[[], None]]] = [
        ("parse (one-line form)", each(parse, lines)),
        ("parse (indented form)", each(parse, indented)),
        ("lark_parse (one-line form)", each(lark_parse, lines)),
        ("decode (leaps ids)", each(lambda row: decode(row, LEAPS), ids)),
        ("compile_words (no AST)", each(compile_words, words)),
        ("print to_line", each(to_line, programs)),
        ("print to_indented", each(to_indented, programs)),
        ("print to_tokens", each(to_tokens, programs)),
        ("metrics.measure", each(measure, programs)),
        ("DatasetSampler(hprl).program", calls(dataset.program)),
        ("LelisSampler.program (4/6)", calls(lelis.program)),
        ("LelisSampler.sequence (2/4)", calls(lelis.sequence)),
        ("LelisSampler.statement (2/4)", calls(lelis.statement)),
    ]
    rows = []
    for name, operation in operations:
        seconds = timed(operation, repeats, clock)
        rows.append(
            {
                "operation": name,
                "per_second": n / seconds,
                "us_per_program": seconds / n * 1e6,
            }
        )
    return {
        "programs": n,
        "mean_tokens": mean_tokens,
        "repeats": repeats,
        "clock": clock,
        "seed": seed,
        "python": sys.version.split()[0],
        "machine": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        # Other jobs on the machine slow every row; say how many there were.
        "load_average": list(os.getloadavg()),
        "rows": rows,
    }


def print_table(result: dict[str, object]) -> None:
    print(
        f"{result['programs']} programs, {result['mean_tokens']:.1f} tokens on average, "
        f"median of {result['repeats']} runs, {result['clock']} clock (Python {result['python']})"
    )
    print(f"{'operation':32} {'programs/s':>12} {'us/program':>11}")
    rate = {row["operation"]: row["per_second"] for row in result["rows"]}  # type: ignore[attr-defined]
    for row in result["rows"]:  # type: ignore[attr-defined]
        print(f"{row['operation']:32} {row['per_second']:12,.0f} {row['us_per_program']:11.1f}")
    fast, lark = rate["parse (one-line form)"], rate["lark_parse (one-line form)"]
    print(
        f"parse: fast path {fast / lark:.1f}x lark; {fast:,.0f} programs/s against the "
        f"{PARSE_TARGET:,} target: {'met' if fast >= PARSE_TARGET else 'NOT met'}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--programs", type=int, default=2000, help="corpus size (default 2000)")
    parser.add_argument("--tokens", type=int, default=40, help="program length (default 40)")
    parser.add_argument("--repeats", type=int, default=5, help="runs per row (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="corpus and sampler seed")
    parser.add_argument(
        "--clock", choices=sorted(CLOCKS), default="wall", help="wall (default) or cpu time"
    )
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the result here")
    args = parser.parse_args(argv)
    result = run(args.programs, args.tokens, args.repeats, args.seed, args.clock)
    print_table(result)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
