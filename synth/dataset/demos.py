"""Recording a program's demonstrations (SPEC §4), in one kernel call per program.

For each program the reference generator tries fresh random states one after another until
`demos` demonstrations are accepted or `max_tries` states were tried, and drops the program if
fewer are accepted. Which tries are accepted depends on the mode (`DatasetConfig.cover_branches`,
see `kernel.py`): HPRL's real mode keeps a try when it adds branch coverage (or all branches
are covered), under the branch tracer's 500-statement budget; the other mode keeps tries of
`min_states..max_states` states whose end state differs from the start (`unchanged=demo`).

`kernel.record_tries` runs the whole trial loop for one program in compiled code, sequentially
like the reference, recording the accepted tries' states as it goes; `kernel.encode_states`
writes them in HPRL's layout. The stream of states advances by exactly as many states as the
reference would have tried (up to the last accepted one, or all `max_tries`).

A demonstration is stored in HPRL's layout: `s_h` the one-hot H×W×8 states (the start state,
then the state after each action), `a_h` the world action indices (0 move, 1 turnLeft,
2 turnRight, 3 pickMarker, 4 putMarker), zero-padded to the program's longest demonstration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from karel_lang.ast import Program
from karel_lang.interpreter import compile_program
from karel_lang.semantics import Counting
from karel_lang.world import HPRL_CHANNELS
from synth.dataset.config import DatasetConfig, UnchangedRule
from synth.dataset.kernel import STATUS_FOUND, STATUS_USED, encode_states, record_tries
from synth.dataset.rules import Rejection
from synth.dataset.worlds import WorldStream

__all__ = ["DemoRecorder", "Demonstrations"]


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


class DemoRecorder:
    """Records demonstrations for programs, drawing start states from one `WorldStream`.

    `rng` draws the uniform numbers of the branch-coverage mode's coin flip (the reference
    uses numpy's global generator there); it is only used with `cover_branches`.
    """

    def __init__(
        self,
        config: DatasetConfig,
        stream: WorldStream,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.config = config
        self.stream = stream
        self.semantics = config.semantics()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.runs = 0
        """Kernel calls made so far (for profiling)."""
        height, width = config.height, config.width
        keep = config.max_states + 1
        self._markers = np.empty((height, width), np.int16)
        self._agent = np.zeros((config.demos, keep, 3), np.int64)
        self._cells = np.zeros((config.demos, keep, height, width), np.int16)
        self._actions = np.zeros((config.demos, keep), np.int8)
        self._states = np.zeros(config.demos, np.int64)
        self._picked = np.zeros(config.demos, np.int64)
        self._status = np.zeros(4, np.int64)
        self._scratch(64)
        self._no_uniforms = np.ones(config.max_tries, np.float64)

    def _scratch(self, size: int) -> None:
        self._counters = np.zeros(size, np.int64)
        self._slots = np.zeros(size, np.int64)
        self._seen = np.zeros((size, 2), np.bool_)

    def record(self, program: Program) -> Demonstrations | Rejection:
        """The program's demonstrations, or why it has none (DEMOS, NO_ACTIONS, UNCHANGED)."""
        config = self.config
        cover = config.cover_branches
        need, tries = config.demos, config.max_tries
        code = compile_program(program, self.semantics.counting).code
        if code.shape[0] > self._counters.shape[0]:
            self._scratch(2 * code.shape[0])
        walls, markers, agent = self.stream.peek(tries)
        uniforms = self.rng.random(tries) if cover else self._no_uniforms
        status = self._status
        record_tries(
            code,
            self.semantics.counting is Counting.STATEMENTS,
            self.semantics.max_calls,
            self.semantics.marker_cap,
            cover,
            not cover and config.unchanged is UnchangedRule.DEMO,
            need,
            config.min_states,
            config.max_states,
            walls,
            markers,
            agent,
            uniforms,
            self._counters,
            self._slots,
            self._seen,
            self._markers,
            self._agent,
            self._cells,
            self._actions,
            self._states,
            self._picked,
            status,
        )
        self.runs += 1
        if status[STATUS_FOUND] < need:
            self.stream.advance(tries)
            return Rejection.DEMOS
        used = int(status[STATUS_USED])
        self.stream.advance(used)
        states = self._states
        if cover and states.max() < 2:
            return Rejection.NO_ACTIONS
        picked = self._picked
        if not cover and config.unchanged is UnchangedRule.PROGRAM:
            last = states - 1
            rows = np.arange(need)
            moved = (self._agent[rows, last] != agent[picked]).any(axis=1)
            changed = moved | (self._cells[rows, last] != markers[picked]).any(axis=(1, 2))
            if not changed.any():
                return Rejection.UNCHANGED
        longest = int(states.max())
        height, width = walls.shape[1], walls.shape[2]
        s_h = np.zeros((need, longest, height, width, HPRL_CHANNELS), dtype=bool)
        a_h = np.zeros((need, longest - 1), dtype=np.int8)
        encode_states(walls, picked, self._agent, self._cells, self._actions, states, s_h, a_h)
        lengths = states.astype(np.int16)
        return Demonstrations(s_h=s_h, a_h=a_h, s_h_len=lengths, a_h_len=lengths - 1, tries=used)
