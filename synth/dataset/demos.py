"""Recording a program's demonstrations with the compiled interpreter (SPEC §4).

For each program the reference generator tries fresh random states one after another until
`demos` demonstrations succeed or `max_tries` states were tried. A try fails when the run is an
error (a blocked move, or the call budget exhausted), when its length is outside
`min_states..max_states` states (start state included), or (`unchanged=demo`, the reference)
when its end state equals its start state. The program is dropped if fewer than `demos` tries
succeed.

Here the tries run as batches through `karel_lang.interpreter.run_batch` without traces: first
the next `first_stage` states, then (only if that did not give enough demonstrations) the rest
of the `max_tries`; a program that can no longer reach `demos` successes stops early. Only the
chosen states (the first `demos` successes, in order) are then run again with traces. The
stream of states advances by exactly as many states as the reference would have tried, so the
staging changes the speed, never the dataset.

The budget counts actions + conditions (the interpreter's rule) where the reference counts
executed statements; a kept demonstration has at most 49 actions, and on random programs the
two decide every try alike (`reference.py` restates the reference; the tests compare them).

A demonstration is stored in HPRL's layout: `s_h` the one-hot H×W×8 states (the start state,
then the state after each action), `a_h` the world action indices (0 move, 1 turnLeft,
2 turnRight, 3 pickMarker, 4 putMarker), zero-padded to the program's longest demonstration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from karel_lang.ast import Program
from karel_lang.interpreter import (
    CompiledProgram,
    Termination,
    WorldBatch,
    compile_program,
    run_batch,
)
from karel_lang.world import COUNT_CHANNEL_OFFSET, HPRL_CHANNELS, WALL_CHANNEL
from synth.dataset.config import DatasetConfig, UnchangedRule
from synth.dataset.rules import Rejection
from synth.dataset.worlds import WorldStream, valid_batch

__all__ = ["DemoRecorder", "Demonstrations"]

_FINISHED = int(Termination.FINISHED)


@dataclass(frozen=True, slots=True, eq=False)
class Demonstrations:
    """One program's demonstrations, in the reference HDF5 layout."""

    s_h: np.ndarray
    """bool (D, T, H, W, 8): states, all-False after each demonstration's end."""
    a_h: np.ndarray
    """int8 (D, T - 1): actions, 0 after each demonstration's end (as the reference stores)."""
    s_h_len: np.ndarray
    """int16 (D,): states per demonstration."""
    a_h_len: np.ndarray
    """int16 (D,): actions per demonstration (`s_h_len - 1`)."""
    tries: int
    """Start states the reference generator would have tried for them."""


@numba.njit(cache=True)
def _encode(walls, markers, agent, steps_agent, steps_markers, steps_actions, offsets, s_h, a_h):
    """Write demonstration d's states and actions into `s_h[d]` / `a_h[d]`.

    `walls`, `markers`, `agent`: the D start states; `steps_*`: every executed action and the
    state after it, demonstration after demonstration (d's are `offsets[d]:offsets[d + 1]`).
    `s_h` / `a_h` start all-zero.
    """
    demos, height, width = walls.shape
    for d in range(demos):
        first = offsets[d]
        for t in range(offsets[d + 1] - first + 1):
            if t == 0:
                cells = markers[d]
                row, col, direction = agent[d, 0], agent[d, 1], agent[d, 2]
            else:
                k = first + t - 1
                cells = steps_markers[k]
                row, col, direction = steps_agent[k, 0], steps_agent[k, 1], steps_agent[k, 2]
                a_h[d, t - 1] = steps_actions[k]
            for y in range(height):
                for x in range(width):
                    s_h[d, t, y, x, COUNT_CHANNEL_OFFSET + cells[y, x]] = True
                    if walls[d, y, x]:
                        s_h[d, t, y, x, WALL_CHANNEL] = True
            s_h[d, t, row, col, direction] = True


class DemoRecorder:
    """Records demonstrations for programs, drawing start states from one `WorldStream`."""

    def __init__(self, config: DatasetConfig, stream: WorldStream, *, first_stage: int = 32):
        self.config = config
        self.stream = stream
        self.semantics = config.semantics()
        self.first_stage = max(1, min(first_stage, config.max_tries))
        self.runs = 0
        """`run_batch` calls made so far (for profiling)."""

    def record(self, program: Program) -> Demonstrations | Rejection:
        """The program's demonstrations, or why it has none (DEMOS, or UNCHANGED)."""
        config = self.config
        need, tries = config.demos, config.max_tries
        min_actions, max_actions = config.min_states - 1, config.max_states - 1
        check_change = config.unchanged is UnchangedRule.DEMO
        # Compiled once here: passing the AST would hash it for the compile cache on every run.
        compiled = compile_program(program)
        chosen: list[np.ndarray] = []
        found = 0
        start = 0
        stages = (self.first_stage, tries) if self.first_stage < tries else (tries,)
        for stop in stages:
            batch = self.stream.batch(start, stop)
            result = run_batch(compiled, batch, self.semantics)
            self.runs += 1
            good = (
                (result.reasons == _FINISHED)
                & (result.actions >= min_actions)
                & (result.actions <= max_actions)
            )
            if check_change:
                good &= _changed(batch, result.agent, result.markers)
            hits = np.flatnonzero(good)
            chosen.append(hits + start)
            found += hits.size
            if found >= need or found + (tries - stop) < need:
                break
            start = stop
        if found < need:
            self.stream.advance(tries)
            return Rejection.DEMOS
        picked = np.concatenate(chosen)[:need]
        used = int(picked[-1]) + 1
        walls, markers, agent = self.stream.peek(used)
        selected = valid_batch(walls[picked], markers[picked], agent[picked])
        self.stream.advance(used)
        return self._trace(compiled, selected, used)

    def _trace(
        self, compiled: CompiledProgram, batch: WorldBatch, tries: int
    ) -> Demonstrations | Rejection:
        result = run_batch(compiled, batch, self.semantics, trace=True)
        self.runs += 1
        if (
            self.config.unchanged is UnchangedRule.PROGRAM
            and not _changed(batch, result.agent, result.markers).any()
        ):
            return Rejection.UNCHANGED
        traces = result.traces
        assert traces is not None
        demos, height, width = batch.walls.shape
        actions = np.array([len(trace) for trace in traces], dtype=np.int64)
        longest = int(actions.max()) + 1
        offsets = np.zeros(demos + 1, dtype=np.int64)
        np.cumsum(actions, out=offsets[1:])
        s_h = np.zeros((demos, longest, height, width, HPRL_CHANNELS), dtype=bool)
        a_h = np.zeros((demos, longest - 1), dtype=np.int8)
        _encode(
            batch.walls,
            batch.markers,
            batch.agent,
            np.concatenate([trace.agent for trace in traces]),
            np.concatenate([trace.markers for trace in traces]),
            np.concatenate([trace.actions for trace in traces]),
            offsets,
            s_h,
            a_h,
        )
        states = actions + 1
        return Demonstrations(
            s_h=s_h,
            a_h=a_h,
            s_h_len=states.astype(np.int16),
            a_h_len=actions.astype(np.int16),
            tries=tries,
        )


def _changed(batch: WorldBatch, agent: np.ndarray, markers: np.ndarray) -> np.ndarray:
    """Per world: does the end state differ from the start state (agent or any marker)?"""
    return (agent != batch.agent).any(axis=1) | (markers != batch.markers).any(axis=(1, 2))
