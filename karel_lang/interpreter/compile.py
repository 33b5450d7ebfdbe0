"""Compiling an AST into the flat instruction array the compiled core executes.

Each program is compiled once (cached by AST value) into rows of four int32 values
`(opcode, a, b, jump)`; jumps are relative to the instruction, so a compiled fragment can be
placed anywhere and the compiler is a plain bottom-up `Visitor` that concatenates its
children's fragments. Layouts (offsets count instructions):

    action         ACT kind
    IF c body      COND c (-> after body) ; body
    IFELSE c t e   COND c (-> e) ; t ; JUMP (-> after e) ; e
    WHILE c body   COND c (-> after) ; LOOP slot ; body ; JUMP (-> COND)
    REPEAT n body  RINIT slot n ; RNEXT slot (-> after) ; body ; JUMP (-> RNEXT)
    program        body ; END

A composed program is its sub-programs' code one after another; `starts` holds where each one
begins. Every WHILE and REPEAT occurrence gets its own slot (loop-detector memory, repeat
counter), numbered across the whole composed program, so two equal loops at different places
never share memory.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from karel_lang.ast import (
    Action,
    ComposedProgram,
    If,
    IfElse,
    Not,
    Perception,
    Program,
    Repeat,
    While,
)
from karel_lang.errors import KarelValueError
from karel_lang.visitor import Visitor

__all__ = [
    "OP_ACT",
    "OP_COND",
    "OP_END",
    "OP_JUMP",
    "OP_LOOP",
    "OP_RINIT",
    "OP_RNEXT",
    "CompiledProgram",
    "compile_program",
]

# Opcodes. Operands: a, b; the last column is a relative jump.
OP_END = 0  # end of a (sub-)program
OP_ACT = 1  # a = world action index; one call
OP_COND = 2  # a = perception index, b = 1 if negated; jump when false; one call
OP_JUMP = 3  # unconditional relative jump
OP_LOOP = 4  # a = WHILE slot: the repeat detector's check at the start of an iteration
OP_RINIT = 5  # a = REPEAT slot, b = count
OP_RNEXT = 6  # a = REPEAT slot: jump out when the counter is 0, else decrement it

_NAMES = {
    OP_END: "END",
    OP_ACT: "ACT",
    OP_COND: "COND",
    OP_JUMP: "JUMP",
    OP_LOOP: "LOOP",
    OP_RINIT: "RINIT",
    OP_RNEXT: "RNEXT",
}

Instr = tuple[int, int, int, int]
Fragment = list[Instr]


@dataclass(frozen=True, slots=True, eq=False)
class CompiledProgram:
    """A program's instruction array, ready for `karel_lang.interpreter.run_batch`."""

    program: Program | ComposedProgram
    """The source AST."""
    code: np.ndarray
    """int32 (N, 4): (opcode, a, b, relative jump) per instruction; read-only."""
    starts: np.ndarray
    """int64 (P,): index of each sub-program's first instruction; read-only."""
    n_while: int
    """WHILE slots (loop-detector memories)."""
    n_repeat: int
    """REPEAT slots (counters)."""

    def disassemble(self) -> str:
        """The instructions, one per line with absolute jump targets, for debugging."""
        lines = []
        starts = {int(s): i for i, s in enumerate(self.starts)}
        for pc, (op, a, b, jump) in enumerate(self.code.tolist()):
            if pc in starts:
                lines.append(f"; program {starts[pc]}")
            name = _NAMES[op]
            target = f" -> {pc + jump}" if op in (OP_COND, OP_JUMP, OP_RNEXT) else ""
            lines.append(f"{pc:4d} {name:<5} {a:3d} {b:3d}{target}")
        return "\n".join(lines)


class _Compiler(Visitor[Any]):
    """Bottom-up: statements become fragments; conditions become (perception index, negated)."""

    def __init__(self) -> None:
        self.n_while = 0
        self.n_repeat = 0

    def visit_Perception(self, node: Perception) -> tuple[int, int]:
        return node.kind.index, 0

    def visit_Not(self, node: Not, perception: tuple[int, int]) -> tuple[int, int]:
        return perception[0], 1

    def visit_Action(self, node: Action) -> Fragment:
        return [(OP_ACT, node.kind.index, 0, 0)]

    def visit_If(self, node: If, cond: tuple[int, int], body: tuple[Fragment, ...]) -> Fragment:
        code = _concat(body)
        return [(OP_COND, cond[0], cond[1], len(code) + 1), *code]

    def visit_IfElse(
        self,
        node: IfElse,
        cond: tuple[int, int],
        then_body: tuple[Fragment, ...],
        else_body: tuple[Fragment, ...],
    ) -> Fragment:
        then_code, else_code = _concat(then_body), _concat(else_body)
        return [
            (OP_COND, cond[0], cond[1], len(then_code) + 2),
            *then_code,
            (OP_JUMP, 0, 0, len(else_code) + 1),
            *else_code,
        ]

    def visit_While(
        self, node: While, cond: tuple[int, int], body: tuple[Fragment, ...]
    ) -> Fragment:
        slot = self.n_while
        self.n_while += 1
        code = _concat(body)
        return [
            (OP_COND, cond[0], cond[1], len(code) + 3),
            (OP_LOOP, slot, 0, 0),
            *code,
            (OP_JUMP, 0, 0, -(len(code) + 2)),
        ]

    def visit_Repeat(self, node: Repeat, body: tuple[Fragment, ...]) -> Fragment:
        slot = self.n_repeat
        self.n_repeat += 1
        code = _concat(body)
        return [
            (OP_RINIT, slot, node.count, 0),
            (OP_RNEXT, slot, 0, len(code) + 2),
            *code,
            (OP_JUMP, 0, 0, -(len(code) + 1)),
        ]

    def visit_Program(self, node: Program, body: tuple[Fragment, ...]) -> Fragment:
        return [*_concat(body), (OP_END, 0, 0, 0)]

    def generic_visit(self, node: Any, *fields: Any) -> Any:
        raise KarelValueError(
            f"cannot compile a {type(node).__name__} node; pass a Program or ComposedProgram"
        )


def _concat(fragments: Sequence[Fragment]) -> Fragment:
    return [instr for fragment in fragments for instr in fragment]


def compile_program(program: Program | ComposedProgram) -> CompiledProgram:
    """The instruction array of `program` (cached by AST value: equal programs share it)."""
    try:
        return _compile_cached(program)
    except RecursionError:
        # Hashing an AST nested more than ~900 levels deep exceeds Python's recursion limit
        # (dataclass __hash__ recurses); such a program is compiled, just not cached.
        return _compile(program)


@lru_cache(maxsize=200_000)
def _compile_cached(program: Program | ComposedProgram) -> CompiledProgram:
    return _compile(program)


def _compile(program: Program | ComposedProgram) -> CompiledProgram:
    if isinstance(program, ComposedProgram):
        programs: tuple[Program, ...] = program.programs
    elif isinstance(program, Program):
        programs = (program,)
    else:
        raise KarelValueError(
            f"compile_program needs a Program or ComposedProgram, got {type(program).__name__}"
        )
    compiler = _Compiler()
    code: Fragment = []
    starts = []
    for sub in programs:
        starts.append(len(code))
        code.extend(compiler.visit(sub))
    array = np.array(code, dtype=np.int32).reshape(-1, 4)
    array.flags.writeable = False
    start_array = np.array(starts, dtype=np.int64)
    start_array.flags.writeable = False
    return CompiledProgram(program, array, start_array, compiler.n_while, compiler.n_repeat)
