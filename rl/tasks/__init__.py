"""Karel tasks: the `hprl` (default) and `lelis` suites of SPEC §3, defined once in a table.

    >>> from rl.tasks import get_task, start_states
    >>> task = get_task("Maze", "lelis")
    >>> len(start_states(task))
    16

A task is a start-state generator plus a compiled step rule that the interpreter calls after
every action (see `rl.tasks.table` for the hook's signature and the table itself).
"""

from rl.tasks._common import StartState
from rl.tasks.states import StartStates, start_states
from rl.tasks.table import (
    DEFAULT_SUITE,
    SUITES,
    TASKS,
    Param,
    SuiteSpec,
    Task,
    TaskSpec,
    get_spec,
    get_task,
    resolve_suite,
    resolve_task_name,
    task_names,
)

__all__ = [
    "DEFAULT_SUITE",
    "SUITES",
    "TASKS",
    "Param",
    "StartState",
    "StartStates",
    "SuiteSpec",
    "Task",
    "TaskSpec",
    "get_spec",
    "get_task",
    "resolve_suite",
    "resolve_task_name",
    "start_states",
    "task_names",
]
