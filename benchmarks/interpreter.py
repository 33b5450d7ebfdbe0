"""Speed of the shared interpreter: the compiled core, the reference, and start-up times.

    .venv/bin/python benchmarks/interpreter.py [--repeats 5] [--min-time 0.2] [--seed 0] \
        [--random-programs 200] [--startup] [--json PATH]

Each row runs one program on a batch of worlds with `run_batch` (the call the evaluator makes)
and reports the median over --repeats measurements of the wall-clock time per call, including
the Python wrapper, as microseconds per batch call and as executed actions per second. Each
measurement repeats the call until --min-time seconds have passed. Rows:

- `while-heavy`: `WHILE c( noMarkersPresent c) w( WHILE c( frontIsClear c) w( move w)
  turnRight w)` on 16 open 12×12 worlds (border walls only, seeded agent cells), lelis
  semantics with the loop detector off (it runs the full 10,000-call budget) and on (the
  detector ends each run after one lap), and with the detector off plus a small task hook;
- `short`: straight-line and REPEAT programs on 16 random 8×8 worlds (the evaluator's case);
- `random-lelis`: --random-programs fresh programs of the lelis sampler on 16 random 8×8
  worlds under lelis semantics, one call per program (the hill-climbing workload); `[bound]`:
  the same through `BoundBatch.mean_return`, the evaluator's path (mean return only);
- `reference`: the reference interpreter on the while-heavy (detector off) and random rows.

`--startup` also measures, in fresh processes, the first call with an empty numba cache
(compiling the core) and with the cache filled, and the wall time of `karel run` in both
cases. The cold measurements use a temporary NUMBA_CACHE_DIR, so the checkout's cache is
neither used nor disturbed. Single thread throughout (the kernel does not parallelise).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np

from karel_lang.ast import Program
from karel_lang.interpreter import (
    NO_TASK,
    BoundBatch,
    TaskHook,
    WorldBatch,
    compile_program,
    reference,
    run_batch,
)
from karel_lang.kworld import format_kworld
from karel_lang.parser import parse
from karel_lang.printer import to_line
from karel_lang.samplers import LelisSampler
from karel_lang.semantics import Semantics
from karel_lang.world import World, random_world

WHILE_HEAVY = (
    "DEF run m( WHILE c( noMarkersPresent c) w( WHILE c( frontIsClear c) w( move w) turnRight w) m)"
)
SHORT = {
    "short-4": "DEF run m( move turnLeft putMarker move m)",
    "short-if": "DEF run m( IF c( frontIsClear c) i( move i) turnRight IFELSE c( markersPresent c) "
    "i( pickMarker i) ELSE e( putMarker e) move m)",
    "short-repeat": "DEF run m( REPEAT R=5 r( move turnRight move turnLeft r) m)",
}
ROOT = Path(__file__).resolve().parent.parent


@numba.njit(cache=True)
def _count_moves(walls, markers, agent, tstate, params, action):
    """A small task: counts moves in tstate[0] and rewards each with 1/1000."""
    if action == 0:
        tstate[0] += 1
        return 0.001, False
    return 0.0, False


COUNT_MOVES = TaskHook(_count_moves, name="count-moves", mutates_markers=False)


def open_worlds(n: int, size: int, seed: int) -> WorldBatch:
    rng = np.random.default_rng(seed)
    worlds = []
    for _ in range(n):
        row, col = (int(v) for v in rng.integers(1, size - 1, 2))
        worlds.append(World.empty(size, size, row, col, int(rng.integers(0, 4))))
    return WorldBatch.from_worlds(worlds)


def random_worlds(n: int, size: int, seed: int) -> WorldBatch:
    rng = np.random.default_rng(seed)
    return WorldBatch.from_worlds([random_world(rng, size, size) for _ in range(n)])


def measure(call: Callable[[], int], repeats: int, min_time: float) -> tuple[float, int]:
    """Median seconds per call over `repeats` measurements, and the actions of one call."""
    actions = call()  # warm up (and load the numba cache)
    per_call = []
    for _ in range(repeats):
        count = 0
        start = time.perf_counter()
        while True:
            call()
            count += 1
            elapsed = time.perf_counter() - start
            if elapsed >= min_time:
                break
        per_call.append(elapsed / count)
    return statistics.median(per_call), actions


def row(
    name: str, worlds: int, semantics: str, seconds: float, actions: float
) -> dict[str, object]:
    return {
        "program": name,
        "worlds": worlds,
        "semantics": semantics,
        "actions_per_call": actions,
        "us_per_call": seconds * 1e6,
        "actions_per_s": actions / seconds if seconds > 0 else float("nan"),
    }


def compiled_rows(repeats: int, min_time: float, seed: int, n_random: int) -> list[dict]:
    rows = []
    lelis = Semantics.lelis()
    no_detector = lelis.replace(loop_detector=False)
    heavy = compile_program(parse(WHILE_HEAVY))
    open12 = open_worlds(16, 12, seed)
    for label, semantics, hook in (
        ("lelis, detector off", no_detector, NO_TASK),
        ("lelis, detector on", lelis, NO_TASK),
        ("lelis, detector off, task hook", no_detector, COUNT_MOVES),
    ):
        tstate = np.zeros((len(open12), 1), np.int64) if hook is COUNT_MOVES else None

        def call(semantics: Semantics = semantics, hook: TaskHook = hook, tstate=tstate) -> int:
            return int(run_batch(heavy, open12, semantics, hook, tstate).actions.sum())

        seconds, actions = measure(call, repeats, min_time)
        rows.append(row("while-heavy", len(open12), label, seconds, actions))

    random8 = random_worlds(16, 8, seed)
    for name, text in SHORT.items():
        program = parse(text)
        for label, semantics in (("lelis", lelis), ("hprl", Semantics.hprl())):

            def call(program: Program = program, semantics: Semantics = semantics) -> int:
                return int(run_batch(program, random8, semantics).actions.sum())

            seconds, actions = measure(call, repeats, min_time)
            rows.append(row(name, len(random8), label, seconds, actions))

    programs = LelisSampler(seed=seed).programs(n_random)
    for program in programs:
        compile_program(program)  # the evaluator's cache is warm in a search

    def call_all() -> int:
        return sum(int(run_batch(p, random8, lelis).actions.sum()) for p in programs)

    seconds, actions = measure(call_all, repeats, min_time)
    rows.append(row("random-lelis", len(random8), "lelis", seconds / n_random, actions / n_random))

    # The evaluator's path: the batch bound once, one mean return per program.
    bound = BoundBatch(random8, lelis)
    compiled = [compile_program(p) for p in programs]

    def call_bound() -> int:
        for program in compiled:
            bound.mean_return(program)
        return int(actions)

    seconds, _ = measure(call_bound, repeats, min_time)
    rows.append(
        row("random-lelis [bound]", len(random8), "lelis", seconds / n_random, actions / n_random)
    )
    return rows


def reference_rows(repeats: int, min_time: float, seed: int, n_random: int) -> list[dict]:
    """The reference on two workloads, each next to the compiled core on the same one."""
    rows = []
    open12 = open_worlds(16, 12, seed)
    heavy = parse(WHILE_HEAVY)
    no_detector = Semantics.lelis().replace(loop_detector=False)
    lelis = Semantics.lelis()
    random8 = random_worlds(16, 8, seed)
    programs = LelisSampler(seed=seed).programs(max(1, n_random // 10))
    workloads = (
        ("while-heavy", "lelis, detector off", [heavy], open12, no_detector),
        (f"random-lelis ({len(programs)})", "lelis", programs, random8, lelis),
    )
    for name, label, group, batch, semantics in workloads:

        def slow(group: list = group, batch: WorldBatch = batch, semantics=semantics) -> int:
            return sum(r.actions for p in group for r in reference.run_batch(p, batch, semantics))

        def fast(group: list = group, batch: WorldBatch = batch, semantics=semantics) -> int:
            return sum(int(run_batch(p, batch, semantics).actions.sum()) for p in group)

        slow_seconds, actions = measure(slow, max(1, repeats // 2), 0.0)
        fast_seconds, _ = measure(fast, repeats, min_time)
        n = len(group)
        entry = row(f"{name} [reference]", len(batch), label, slow_seconds / n, actions / n)
        entry["speedup_of_compiled"] = slow_seconds / fast_seconds
        rows.append(entry)
    return rows


def _timed_process(args: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    subprocess.run(args, env=env, check=True, capture_output=True, cwd=ROOT)
    return time.perf_counter() - start


def startup_rows() -> dict[str, float]:
    """Fresh-process times with an empty and with a filled numba cache."""
    out: dict[str, float] = {}
    first_call = (
        "import time; t = time.perf_counter();"
        "from karel_lang.interpreter import run; from karel_lang.parser import parse;"
        "from karel_lang.semantics import Semantics; from karel_lang.world import World;"
        "run(parse('DEF run m( move m)'), World.empty(4, 4), Semantics.lelis());"
        "print(time.perf_counter() - t)"
    )
    with tempfile.TemporaryDirectory() as folder:
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(folder) / "numba"))
        program, world = Path(folder) / "p.karel", Path(folder) / "w.kworld"
        program.write_text(WHILE_HEAVY + "\n")
        world.write_text(format_kworld(World.empty(12, 12), framed=True))
        for label in ("cold", "warm"):
            result = subprocess.run(
                [sys.executable, "-c", first_call],
                env=env,
                check=True,
                capture_output=True,
                text=True,
                cwd=ROOT,
            )
            out[f"import_and_first_call_s_{label}"] = float(result.stdout.strip())
        # `karel run` itself, cold (its own cache directory) and then warm.
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(folder) / "numba-cli"))
        karel = str(Path(sys.executable).parent / "karel")
        command = [karel, "run", str(program), "--world", str(world)]
        out["karel_run_s_cold"] = _timed_process(command, env)
        out["karel_run_s_warm"] = _timed_process(command, env)
    return out


def print_table(rows: list[dict]) -> None:
    header = f"{'program':<26} {'worlds':>6}  {'semantics':<31} {'actions/call':>12} "
    header += f"{'µs/call':>10} {'actions/s':>12}"
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r['program']:<26} {r['worlds']:>6}  {r['semantics']:<31} "
            f"{r['actions_per_call']:>12.1f} {r['us_per_call']:>10.1f} {r['actions_per_s']:>12.3g}"
            + (
                f"   (compiled: {r['speedup_of_compiled']:.0f}x faster)"
                if "speedup_of_compiled" in r
                else ""
            )
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="measurements per row (median)")
    parser.add_argument("--min-time", type=float, default=0.2, help="seconds per measurement")
    parser.add_argument("--seed", type=int, default=0, help="worlds and sampled programs")
    parser.add_argument("--random-programs", type=int, default=200, help="random-lelis row size")
    parser.add_argument("--no-reference", action="store_true", help="skip the reference rows")
    parser.add_argument("--startup", action="store_true", help="also time cold/warm start-up")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args(argv)

    rows = compiled_rows(args.repeats, args.min_time, args.seed, args.random_programs)
    if not args.no_reference:
        rows += reference_rows(args.repeats, args.min_time, args.seed, args.random_programs)
    print_table(rows)
    startup = startup_rows() if args.startup else {}
    for key, value in startup.items():
        print(f"{key}: {value:.2f} s")
    if args.json:
        payload = {
            "rows": rows,
            "startup": startup,
            "while_heavy_program": WHILE_HEAVY,
            "short_programs": SHORT,
            "random_programs_example": [
                to_line(p) for p in LelisSampler(seed=args.seed).programs(3)
            ],
            "python": sys.version.split()[0],
            "numba": numba.__version__,
            "numpy": np.__version__,
            "machine": platform.machine(),
            "processor": platform.processor(),
            "args": vars(args),
        }
        Path(args.json).write_text(json.dumps(payload, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
