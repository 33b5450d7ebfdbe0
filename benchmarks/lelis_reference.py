"""Timing the lelis reference's own parse + evaluate (lelis-research/prog_policies).

The reference is not part of this project and none of its code is copied here: this module
imports it from a checkout the user names (`benchmarks/evaluate.py --reference PATH`, PATH
holding the `prog_policies` package) and times, per task, what a reference search does with a
program text: `KarelDSL().parse_str_to_node(text)`, then `task.evaluate_program(program)` on
each of the 16 task instances of seeds 0..15 (`task_cls(env_args, seed)`, as its
`base_search.py` builds them), summed left to right and divided by 16. The environment
arguments are the lelis suite's: our grid size per task, blocked moves turn around
(`leaps_behaviour=True`), no crashes, 10,000 calls; StairClimber and Maze are the reference's
sparse classes (SPEC §3.2).
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

__all__ = ["ReferenceSuite"]

_CLASSES = {"StairClimber": "StairClimberSparse", "Maze": "MazeSparse"}


class ReferenceSuite:
    """The reference's DSL and task classes, imported from `checkout`."""

    def __init__(self, checkout: str | Path) -> None:
        root = Path(checkout).resolve()
        if not (root / "prog_policies" / "karel").is_dir():
            raise SystemExit(f"--reference {checkout}: no prog_policies/karel package there")
        sys.path.insert(0, str(root))
        from prog_policies.karel import KarelDSL
        from prog_policies.karel_tasks import get_task_cls

        self._dsl = KarelDSL()
        self._task_cls = get_task_cls

    def instances(self, task: str, height: int, width: int) -> list:
        args = {
            "env_height": height,
            "env_width": width,
            "crashable": False,
            "leaps_behaviour": True,
            "max_calls": 10_000,
        }
        cls = self._task_cls(_CLASSES.get(task, task))
        return [cls(args, seed) for seed in range(16)]

    def mean_return(self, text: str, instances: list) -> float:
        program = self._dsl.parse_str_to_node(text)
        total = 0.0
        for instance in instances:
            total += instance.evaluate_program(program)
        return total / len(instances)

    def seconds_per_program(
        self, texts: list[str], instances: list, repeats: int
    ) -> tuple[float, float]:
        """Median seconds per program of parse + evaluate, and of parse alone."""
        both, parse = [], []
        for _ in range(repeats):
            start = time.perf_counter()
            for text in texts:
                self.mean_return(text, instances)
            both.append((time.perf_counter() - start) / len(texts))
            start = time.perf_counter()
            for text in texts:
                self._dsl.parse_str_to_node(text)
            parse.append((time.perf_counter() - start) / len(texts))
        return statistics.median(both), statistics.median(parse)
