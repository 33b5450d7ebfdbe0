"""Every node kind, action and perception of the grammar reaches every part that handles them.

The checklist in CONTRIBUTING.md ("Adding a statement", "Adding a perception") points here:
a construct added to `grammars/karel.lark` but forgotten in one of the consumers fails one of
these tests by name. The per-consumer property tests (printer/parser round trips, the core
against the reference interpreter, masks against the parser) then check the details.
"""

from __future__ import annotations

import lark
import numpy as np
import pytest
from hypothesis import given, settings

from karel_lang import testing as kst
from karel_lang.ast import (
    NODE_TYPES,
    Action,
    ActionKind,
    ComposedProgram,
    If,
    IfElse,
    Not,
    Perception,
    PerceptionKind,
    Program,
    Repeat,
    While,
)
from karel_lang.grammar import grammar_text, terminals
from karel_lang.interpreter import reference, run
from karel_lang.metrics import measure
from karel_lang.parser import parse
from karel_lang.printer import to_indented, to_line
from karel_lang.samplers import DatasetSampler, LelisSampler
from karel_lang.semantics import Semantics
from karel_lang.visitor import iter_nodes
from karel_lang.vocab import decode, encode
from karel_lang.world import random_world

# The grammar's statement rules and the AST node each one builds.
STATEMENT_RULES = {
    "action": Action,
    "while_stmt": While,
    "repeat_stmt": Repeat,
    "if_stmt": If,
    "ifelse_stmt": IfElse,
}


def _alternatives(rule: str) -> list[list[str]]:
    parser = lark.Lark(grammar_text(), parser="lalr", start=["program", "composed"])
    return [[s.name for s in r.expansion] for r in parser.rules if r.origin.name == rule]


def test_statement_rules_of_the_grammar_are_the_ast_statements() -> None:
    assert sorted(name for (name,) in _alternatives("stmt")) == sorted(STATEMENT_RULES)
    assert set(STATEMENT_RULES.values()) <= set(NODE_TYPES)


def test_actions_and_perceptions_of_the_grammar_are_the_enums() -> None:
    text = {t.name: t.text for t in terminals()}
    actions = [text[name] for (name,) in _alternatives("action")]
    perceptions = [text[name] for (name,) in _alternatives("perception")]
    assert sorted(actions) == sorted(kind.value for kind in ActionKind)
    assert sorted(perceptions) == sorted(kind.value for kind in PerceptionKind)


def _everything() -> Program:
    """One program holding every node kind, every action and every perception."""
    body = [Action(kind) for kind in ActionKind]
    for i, kind in enumerate(PerceptionKind):
        cond: Perception | Not = Perception(kind)
        if i % 2:
            cond = Not(Perception(kind))
        body.append(
            IfElse(cond, (Action(ActionKind.MOVE),), (Action(ActionKind.TURN_LEFT),))
            if i % 3 == 0
            else If(cond, (Repeat(2, (Action(ActionKind.PUT_MARKER),)),))
        )
    body.append(While(Perception(PerceptionKind.FRONT_IS_CLEAR), (Action(ActionKind.MOVE),)))
    return Program(tuple(body))


def test_the_all_kinds_program_holds_every_kind() -> None:
    nodes = list(iter_nodes(_everything()))
    assert {type(n) for n in nodes} >= set(NODE_TYPES) - {ComposedProgram}
    assert {n.kind for n in nodes if isinstance(n, Action)} == set(ActionKind)
    assert {n.kind for n in nodes if isinstance(n, Perception)} == set(PerceptionKind)


def test_language_consumers_handle_every_kind() -> None:
    program = _everything()
    assert parse(to_line(program)) == program
    assert parse(to_indented(program)) == program
    for vocab in ("hprl", "leaps"):
        assert decode(encode(program, vocab), vocab) == program
    metrics = measure(program)
    assert metrics.tokens == len(to_line(program).split())


def test_the_core_and_the_reference_agree_on_every_kind() -> None:
    program = _everything()
    semantics = Semantics.preset("lelis")
    rng = np.random.default_rng(0)
    for _ in range(20):
        world = random_world(rng, 8, 8, max_markers=3)
        fast = run(program, world, semantics)
        slow = reference.run(program, world, semantics)
        assert fast.world == slow.world and fast.reason == slow.reason
        assert (fast.actions, fast.calls) == (slow.actions, slow.calls)


def test_program_space_search_handles_every_kind() -> None:
    from synth.dataset.reference import reference_run
    from synth.neighbourhood import ProgramNeighbourhood

    program = _everything()
    sampler = LelisSampler(seed=0)
    neighbourhood = ProgramNeighbourhood(program, sampler)
    neighbours = [neighbourhood.neighbour() for _ in range(50)]
    assert any(n != program for n in neighbours)
    reference_run(program, random_world(np.random.default_rng(1), 8, 8))


@pytest.mark.parametrize("sampler", [DatasetSampler(seed=0), LelisSampler(seed=0)])
def test_samplers_draw_every_kind(sampler) -> None:
    seen_nodes: set[type] = set()
    seen_actions: set[ActionKind] = set()
    seen_perceptions: set[PerceptionKind] = set()
    for program in sampler.programs(300):
        for node in iter_nodes(program):
            seen_nodes.add(type(node))
            if isinstance(node, Action):
                seen_actions.add(node.kind)
            if isinstance(node, Perception):
                seen_perceptions.add(node.kind)
    assert set(STATEMENT_RULES.values()) | {Not, Perception} <= seen_nodes
    assert seen_actions == set(ActionKind) and seen_perceptions == set(PerceptionKind)


def test_hypothesis_strategies_cover_every_kind() -> None:
    seen: set[type] = set()

    @settings(max_examples=300, database=None)
    @given(kst.programs(max_depth=3))
    def collect(program: Program) -> None:
        seen.update(type(node) for node in iter_nodes(program))

    collect()
    assert set(STATEMENT_RULES.values()) | {Not, Perception, Program} <= seen
