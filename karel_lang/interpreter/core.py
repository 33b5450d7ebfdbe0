"""The compiled core: one numba-jitted loop runs one compiled program over a batch of worlds.

`run_batch` is the entry point every synthesis strategy reaches through the evaluator, so the
Python side is kept thin: the program's instruction array comes from `compile_program`'s cache,
the semantics are pre-packed into an int64 array, the worlds come stacked in a `WorldBatch`.

The rules are exactly those of `karel_lang.interpreter.reference` (SPEC §2, `Semantics`); the
differential tests compare the two on random programs, worlds and settings.

The kernel is compiled once, for every task, and cached on disk (`cache=True`), so later
processes load it in milliseconds. Task step rules reach it as two machine addresses
(`TaskHook.addresses`) that an intrinsic turns into a first-class function value: numba cannot
cache a kernel that takes a jitted function as an argument (it specialises on the function
object, and the cache misses in every new process), and typing such an argument costs
microseconds per call. Calling through the address also means a changed task is never served
from a stale kernel cache.

WHILE repeat detector: each check hashes the state (agent cell and direction, marker counts,
WHILE slot) with an incremental linear hash of the marker grid, looks it up in an open
addressing table, and compares the full stored state on every hash match, so a detection is
exact. Each check follows a condition call, so a sub-program stores at most `max_calls`
states. That memory, like the trace buffers, belongs to the caller: the kernel never
allocates inside its loop (a reassigned array there makes numba keep the loop's state in
memory, about ten times slower), and when either is too small the wrapper enlarges it and
reruns the batch, which gives the same results because the inputs are only read. The loop
memory is reused across calls (module-level scratch; the kernel holds the GIL, so calls never
overlap), with table entries stamped by an ever-growing generation number instead of cleared.
"""

from __future__ import annotations

import itertools
from typing import Any

import numba
import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from karel_lang.ast import ComposedProgram, Program
from karel_lang.errors import KarelValueError
from karel_lang.interpreter.batch import WorldBatch
from karel_lang.interpreter.compile import (
    OP_ACT,
    OP_COND,
    OP_JUMP,
    OP_LOOP,
    OP_RINIT,
    OP_RNEXT,
    CompiledProgram,
    compile_program,
)
from karel_lang.interpreter.hooks import NO_TASK, STEP_TYPE, TaskHook
from karel_lang.interpreter.results import BatchResult, RunResult, Trace
from karel_lang.semantics import Semantics
from karel_lang.world import World

__all__ = ["perceive", "run", "run_batch"]

# Termination codes (karel_lang.interpreter.results.Termination), as kernel constants.
_FINISHED = 0
_BUDGET = 1
_ACTION_LIMIT = 2
_CRASH = 3
_LOOP = 4
_TASK_DONE = 5

# Semantics.packed codes.
_TURN_AROUND = 0
_MOVE_CRASH = 1
_MARKER_CRASH = 1

_DR = (-1, 0, 1, 0)
_DC = (0, 1, 0, -1)

# Offsets that keep the hash keys of agent states and WHILE slots apart from the cells'.
_AGENT_KEY_BASE = 1 << 40
_SLOT_KEY_BASE = 1 << 50


@intrinsic
def _step_function(typingctx, c_address, jit_address):
    """A first-class step-rule value from its C-wrapper and numba-ABI addresses."""

    def codegen(context, builder, signature, args):
        value = cgutils.create_struct_proxy(STEP_TYPE)(context, builder)
        pointer = context.get_value_type(types.voidptr)
        value.c_addr = builder.inttoptr(args[0], pointer)
        value.py_addr = pointer(None)
        value.jit_addr = builder.inttoptr(args[1], pointer)
        return value._getvalue()

    return STEP_TYPE(types.int64, types.int64), codegen


@numba.njit(cache=True)
def _mix(x):
    z = np.uint64(x) + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True)
def perceive(kind, walls, markers, row, col, direction):
    """Perception `kind` (0 front, 1 left, 2 right is clear, 3 markersPresent,
    4 noMarkersPresent) of an agent at (row, col) facing `direction`; the core's own rule."""
    if kind == 3:
        return markers[row, col] > 0
    if kind == 4:
        return markers[row, col] == 0
    d = direction
    if kind == 1:
        d = (direction + 3) % 4
    elif kind == 2:
        d = (direction + 1) % 4
    r = row + _DR[d]
    c = col + _DC[d]
    return 0 <= r < walls.shape[0] and 0 <= c < walls.shape[1] and not walls[r, c]


# rl/envs.py imports the private name; `perceive` is the supported one.
_perceive = perceive


@numba.njit(cache=True)
def _marker_hash(markers, keys):
    height, width = markers.shape
    h = np.uint64(0)
    for r in range(height):
        for c in range(width):
            h += np.uint64(markers[r, c]) * keys[r * width + c]
    return h


@numba.njit(cache=True)
def _execute(
    code,
    starts,
    n_while,
    n_repeat,
    sem,
    walls_in,
    markers_in,
    agent_in,
    tstate_in,
    params,
    step_c_address,
    step_jit_address,
    mutates_markers,
    counters,
    cell_keys,
    pool_key,
    pool_slot,
    pool_agent,
    pool_markers,
    table_entry,
    table_gen,
    generation_box,
    t_actions,
    t_rewards,
    t_agent,
    t_markers,
    t_walls,
    t_programs,
):
    """Run the program on every world. All scratch memory comes from the caller and nothing is
    reallocated here: an array reassigned inside the loop makes numba keep the loop's state in
    memory and slows every instruction about tenfold. When the loop-detector pool is too small
    the kernel stops and reports `overflow`; steps beyond the trace buffers' capacity are
    counted (`offsets[-1]`) but not recorded. Either way the caller reruns with more room,
    which gives the same results: the inputs are only read."""
    step = _step_function(step_c_address, step_jit_address)
    n_worlds, height, width = walls_in.shape
    blocked_move = sem[0]
    invalid_marker = sem[1]
    marker_cap = sem[2]
    max_calls = sem[3]
    max_actions = sem[4]
    detect = sem[5] != 0 and n_while > 0
    pool_size = pool_key.shape[0]
    mask = np.uint64(table_entry.shape[0] - 1)
    trace_size = t_actions.shape[0]
    record = trace_size > 0

    walls = walls_in.copy()
    markers = markers_in.copy()
    agent = agent_in.copy()
    tstate = tstate_in.copy()
    # Per world: actions, calls, termination reason, sub-programs started.
    out_counts = np.zeros((n_worlds, 4), np.int64)
    out_returns = np.zeros(n_worlds, np.float64)
    offsets = np.zeros(n_worlds + 1, np.int64)
    generation = generation_box[0]
    n_steps = 0
    overflow = False

    for b in range(n_worlds):
        w = walls[b]
        m = markers[b]
        ag = agent[b]
        ts = tstate[b]
        ret = 0.0
        total_actions = 0
        total_calls = 0
        n_programs = 0
        reason = _FINISHED
        marker_hash = np.uint64(0)
        stale = False
        if detect:
            marker_hash = _marker_hash(m, cell_keys)
        offsets[b] = n_steps

        for p in range(starts.shape[0]):
            n_programs += 1
            pc = starts[p]
            calls = 0
            actions = 0
            # The WHILE slots of one sub-program are its own, so its memory starts empty.
            generation += 1
            n_seen = 0
            while True:
                op = code[pc, 0]
                if op == OP_ACT:
                    calls += 1
                    crossing = calls > max_calls
                    action = np.int64(code[pc, 1])
                    row = ag[0]
                    col = ag[1]
                    direction = ag[2]
                    crashed = False
                    if action == 0:
                        nrow = row + _DR[direction]
                        ncol = col + _DC[direction]
                        clear = 0 <= nrow < height and 0 <= ncol < width and not w[nrow, ncol]
                        if clear and not crossing:
                            ag[0] = nrow
                            ag[1] = ncol
                        elif not clear and blocked_move == _MOVE_CRASH:
                            crashed = True
                        elif blocked_move == _TURN_AROUND:
                            ag[2] = (direction + 2) % 4
                    elif action == 1:
                        ag[2] = (direction + 3) % 4
                    elif action == 2:
                        ag[2] = (direction + 1) % 4
                    elif action == 3:
                        if m[row, col] > 0:
                            m[row, col] -= 1
                            if detect:
                                marker_hash -= cell_keys[row * width + col]
                        elif invalid_marker == _MARKER_CRASH:
                            crashed = True
                    else:
                        if m[row, col] < marker_cap:
                            m[row, col] += 1
                            if detect:
                                marker_hash += cell_keys[row * width + col]
                        elif invalid_marker == _MARKER_CRASH:
                            crashed = True
                    actions += 1
                    reward, done = step(w, m, ag, ts, params, action)
                    ret += reward
                    if mutates_markers:
                        stale = True
                    if record and n_steps < trace_size:
                        t_actions[n_steps] = action
                        t_rewards[n_steps] = reward
                        t_programs[n_steps] = p
                        t_agent[n_steps, 0] = ag[0]
                        t_agent[n_steps, 1] = ag[1]
                        t_agent[n_steps, 2] = ag[2]
                        for r in range(height):
                            for c in range(width):
                                t_markers[n_steps, r, c] = m[r, c]
                                t_walls[n_steps, r, c] = w[r, c]
                    n_steps += 1
                    if crashed:
                        reason = _CRASH
                        break
                    if done:
                        reason = _TASK_DONE
                        break
                    if crossing:
                        reason = _BUDGET
                        break
                    if max_actions >= 0 and actions >= max_actions:
                        reason = _ACTION_LIMIT
                        break
                    pc += 1
                elif op == OP_COND:
                    calls += 1
                    kind = code[pc, 1]
                    row = ag[0]
                    col = ag[1]
                    if kind == 3:
                        value = m[row, col] > 0
                    elif kind == 4:
                        value = m[row, col] == 0
                    else:
                        d = ag[2]
                        if kind == 1:
                            d = (d + 3) % 4
                        elif kind == 2:
                            d = (d + 1) % 4
                        nrow = row + _DR[d]
                        ncol = col + _DC[d]
                        value = 0 <= nrow < height and 0 <= ncol < width and not w[nrow, ncol]
                    if code[pc, 2] != 0:
                        value = not value
                    if calls > max_calls:
                        reason = _BUDGET
                        break
                    if value:
                        pc += 1
                    else:
                        pc += code[pc, 3]
                elif op == OP_JUMP:
                    pc += code[pc, 3]
                elif op == OP_RNEXT:
                    slot = code[pc, 1]
                    if counters[slot] == 0:
                        pc += code[pc, 3]
                    else:
                        counters[slot] -= 1
                        pc += 1
                elif op == OP_RINIT:
                    counters[code[pc, 1]] = code[pc, 2]
                    pc += 1
                elif op == OP_LOOP:
                    if detect:
                        if stale:
                            marker_hash = _marker_hash(m, cell_keys)
                            stale = False
                        slot = np.int64(code[pc, 1])
                        row = ag[0]
                        col = ag[1]
                        direction = ag[2]
                        key = (
                            marker_hash
                            ^ _mix(_AGENT_KEY_BASE + (row * width + col) * 4 + direction)
                            ^ _mix(_SLOT_KEY_BASE + slot)
                        )
                        index = np.int64(key & mask)
                        seen = False
                        while table_gen[index] == generation:
                            e = table_entry[index]
                            if (
                                pool_key[e] == key
                                and pool_slot[e] == slot
                                and pool_agent[e, 0] == row
                                and pool_agent[e, 1] == col
                                and pool_agent[e, 2] == direction
                            ):
                                same = True
                                for r in range(height):
                                    for c in range(width):
                                        if pool_markers[e, r * width + c] != m[r, c]:
                                            same = False
                                            break
                                    if not same:
                                        break
                                if same:
                                    seen = True
                                    break
                            index = np.int64((np.uint64(index) + np.uint64(1)) & mask)
                        if seen:
                            reason = _LOOP
                            break
                        if n_seen == pool_size:
                            overflow = True
                            break
                        pool_key[n_seen] = key
                        pool_slot[n_seen] = slot
                        pool_agent[n_seen, 0] = row
                        pool_agent[n_seen, 1] = col
                        pool_agent[n_seen, 2] = direction
                        for r in range(height):
                            for c in range(width):
                                pool_markers[n_seen, r * width + c] = m[r, c]
                        table_gen[index] = generation
                        table_entry[index] = n_seen
                        n_seen += 1
                    pc += 1
                else:  # OP_END
                    reason = _FINISHED
                    break
            total_calls += calls
            total_actions += actions
            if overflow or reason in (_CRASH, _TASK_DONE):
                break
        if overflow:
            break

        out_counts[b, 0] = total_actions
        out_counts[b, 1] = total_calls
        out_counts[b, 2] = reason
        out_counts[b, 3] = n_programs
        out_returns[b] = ret
    offsets[n_worlds] = n_steps
    generation_box[0] = generation

    return (
        walls,
        markers,
        agent,
        tstate,
        out_counts,
        out_returns,
        offsets,
        overflow,
    )


@numba.njit(cache=True)
def _cell_keys(cells):
    """The random key of each cell in the linear marker hash."""
    keys = np.empty(cells, np.uint64)
    for i in range(cells):
        keys[i] = _mix(i + 1)
    return keys


class _LoopMemory:
    """Reusable scratch for the WHILE repeat detector of worlds with `cells` cells.

    `capacity` states per sub-program (each detector check follows a condition call, so
    `max_calls` states always suffice); the hash table has twice as many power-of-two slots.
    Reused across calls; the kernel stamps table entries with a generation number that only
    grows, so nothing is cleared between episodes.
    """

    def __init__(self, cells: int, capacity: int) -> None:
        self.capacity = capacity
        self.cell_keys = _cell_keys(cells)
        table = 1 << max(1, (2 * capacity - 1).bit_length())
        self.key = np.empty(capacity, np.uint64)
        self.slot = np.empty(capacity, np.int64)
        self.agent = np.empty((capacity, 3), np.int64)
        self.markers = np.empty((capacity, cells), np.int16)
        self.entry = np.empty(table, np.int64)
        self.gen = np.zeros(table, np.int64)
        self.generation = np.zeros(1, np.int64)

    def arrays(self) -> tuple[np.ndarray, ...]:
        return (
            self.cell_keys,
            self.key,
            self.slot,
            self.agent,
            self.markers,
            self.entry,
            self.gen,
            self.generation,
        )


_INITIAL_CAPACITY = 512
# REPEAT counters, shared by all calls (the kernel holds the GIL, so calls never overlap).
_COUNTERS = [np.zeros(64, np.int64)]
_LOOP_MEMORY: dict[int, _LoopMemory] = {}
_NO_LOOP_MEMORY = _LoopMemory(1, 1)


def _loop_memory(cells: int, capacity: int) -> _LoopMemory:
    memory = _LOOP_MEMORY.get(cells)
    if memory is None or memory.capacity < capacity:
        memory = _LOOP_MEMORY[cells] = _LoopMemory(cells, capacity)
    return memory


def _trace_buffers(steps: int, height: int, width: int) -> tuple[np.ndarray, ...]:
    return (
        np.empty(steps, np.int8),
        np.empty(steps, np.float64),
        np.empty((steps, 3), np.int64),
        np.empty((steps, height, width), np.int16),
        np.empty((steps, height, width), np.bool_),
        np.empty(steps, np.int16),
    )


_NO_TRACE = _trace_buffers(0, 1, 1)


_EMPTY_TSTATE: dict[int, np.ndarray] = {}
_EMPTY_PARAMS = np.zeros(0, np.int64)


def _task_array(value: np.ndarray, ndim: int, what: str) -> np.ndarray:
    array = np.require(value, dtype=np.int64, requirements=("C", "A", "W"))
    if array.ndim != ndim:
        raise KarelValueError(f"{what} must be a {ndim}-D int64 array, got shape {array.shape}")
    return array


# The kernel's compiled entry point, taken from the dispatcher after its first call. Calling
# it skips numba's typing of 27 arguments (over a microsecond a call). Safe because run_batch
# always passes the same numba types: the program's read-only int arrays and Python ints, the
# read-only packed semantics, the WorldBatch's and the task arrays' C-contiguous aligned
# writeable arrays (made so by np.require), Python bools, and the module's own scratch arrays.
_ENTRY_POINT: list[Any] = []


def _call_kernel(*args: Any) -> tuple:
    if _ENTRY_POINT:
        return _ENTRY_POINT[0](*args)
    out = _execute(*args)
    overload = _execute.overloads.get(tuple(numba.typeof(a) for a in args))
    if overload is not None:
        _ENTRY_POINT.append(overload.entry_point)
    return out


def run_batch(
    program: Program | ComposedProgram | CompiledProgram,
    batch: WorldBatch,
    semantics: Semantics,
    hook: TaskHook = NO_TASK,
    tstate: np.ndarray | None = None,
    params: np.ndarray | None = None,
    *,
    trace: bool = False,
) -> BatchResult:
    """Run `program` on every world of `batch` under `semantics`, with `hook`'s task rule.

    Args:
        program: an AST (compiled and cached on first use) or a `CompiledProgram`.
        batch: the start states; never modified.
        semantics: the execution rules.
        hook: the task's step rule (default: no task, return 0).
        tstate: int64 (B, T) initial task state per world (default: T = 0).
        params: int64 (P,) task parameters (default: none).
        trace: also record every step (action, reward, state after it).
    """
    compiled = program if isinstance(program, CompiledProgram) else compile_program(program)
    n_worlds = batch.walls.shape[0]
    if tstate is None:
        tstate = _EMPTY_TSTATE.get(n_worlds)
        if tstate is None:
            tstate = _EMPTY_TSTATE.setdefault(n_worlds, np.zeros((n_worlds, 0), np.int64))
    else:
        tstate = _task_array(tstate, 2, "tstate")
        if tstate.shape[0] != n_worlds:
            raise KarelValueError(
                f"tstate has {tstate.shape[0]} rows but the batch has {n_worlds} worlds; give "
                "one initial task state per world"
            )
    params = _EMPTY_PARAMS if params is None else _task_array(params, 1, "params")
    step_c_address, step_jit_address = hook.addresses()
    _, height, width = batch.walls.shape
    detect = semantics.loop_detector and compiled.n_while > 0
    capacity = min(semantics.max_calls, _INITIAL_CAPACITY)
    if trace:
        # Exact when the action limit bounds the run; otherwise a guess, refined below.
        per_program = semantics.max_actions or 256
        steps = n_worlds * len(compiled.starts) * per_program
    else:
        steps = 0
    counters = _COUNTERS[0]
    if counters.shape[0] < compiled.n_repeat:
        counters = _COUNTERS[0] = np.zeros(2 * compiled.n_repeat, np.int64)
    while True:
        memory = _loop_memory(height * width, capacity) if detect else _NO_LOOP_MEMORY
        buffers = _trace_buffers(steps, height, width) if trace else _NO_TRACE
        out = _call_kernel(
            compiled.code,
            compiled.starts,
            compiled.n_while,
            compiled.n_repeat,
            semantics.packed,
            batch.walls,
            batch.markers,
            batch.agent,
            tstate,
            params,
            step_c_address,
            step_jit_address,
            bool(hook.mutates_markers),
            counters,
            *memory.arrays(),
            *buffers,
        )
        if out[7]:  # the loop-detector memory overflowed: rerun with more (at most max_calls)
            if memory.capacity >= semantics.max_calls:
                raise RuntimeError("loop-detector memory overflow with max_calls states (a bug)")
            capacity = min(semantics.max_calls, 4 * memory.capacity)
            continue
        if trace and int(out[6][-1]) > steps:  # the trace did not fit: rerun, exact size
            steps = int(out[6][-1])
            continue
        break
    traces = None
    if trace:
        offsets = out[6].tolist()
        traces = tuple(
            Trace(*(array[start:end] for array in buffers))
            for start, end in itertools.pairwise(offsets)
        )
    walls, markers, agent, final_tstate, counts, returns = out[:6]
    return BatchResult(
        walls=walls,
        markers=markers,
        agent=agent,
        tstate=final_tstate,
        actions=counts[:, 0],
        calls=counts[:, 1],
        reasons=counts[:, 2],
        returns=returns,
        programs=counts[:, 3],
        traces=traces,
    )


def run(
    program: Program | ComposedProgram | CompiledProgram,
    world: World,
    semantics: Semantics,
    hook: TaskHook = NO_TASK,
    tstate: np.ndarray | None = None,
    params: np.ndarray | None = None,
    *,
    trace: bool = False,
) -> RunResult:
    """Run `program` on one world (a batch of one); `tstate` is that world's (T,) task state."""
    batch = WorldBatch.from_worlds([world])
    batch_tstate = None if tstate is None else np.asarray(tstate, dtype=np.int64).reshape(1, -1)
    return run_batch(program, batch, semantics, hook, batch_tstate, params, trace=trace).result(0)
