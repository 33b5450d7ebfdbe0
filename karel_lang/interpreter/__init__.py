"""The shared interpreter: one semantics (`karel_lang.semantics`), two implementations.

- `run_batch` / `run` (the compiled core, `core.py`): a program compiled once into a flat
  instruction array (`compile.py`) and executed by a numba loop over a batch of worlds;
  `BoundBatch` binds a batch and its task once for many mean-return evaluations.
- `reference.run` / `reference.run_batch`: the AST-walking reference the core is tested against.

Tasks plug in through `TaskHook` (the contract is in `hooks.py`); results are `BatchResult` /
`RunResult` with a `Termination` reason and an optional `Trace`.
"""

from karel_lang.interpreter import reference
from karel_lang.interpreter.batch import WorldBatch
from karel_lang.interpreter.compile import CompiledProgram, compile_program
from karel_lang.interpreter.core import BoundBatch, run, run_batch
from karel_lang.interpreter.hooks import ALL_ACTIONS, NO_TASK, TaskHook
from karel_lang.interpreter.results import BatchResult, RunResult, Termination, Trace

__all__ = [
    "ALL_ACTIONS",
    "NO_TASK",
    "BatchResult",
    "BoundBatch",
    "CompiledProgram",
    "RunResult",
    "TaskHook",
    "Termination",
    "Trace",
    "WorldBatch",
    "compile_program",
    "reference",
    "run",
    "run_batch",
]
