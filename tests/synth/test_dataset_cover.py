"""HPRL's generator in the mode it really runs (`cover_branches=True`, issue 11).

1. The recorder's kernel against the reference's trial loop restated in Python: the branch
   tracer (`tests/dsl_executor_oracle.py`, `dsl_parse_and_trace.py`'s rules, 500 statement
   calls, coverage accumulated over every try, failed ones included) and the acceptance test of
   `generator_option_key2door.py` with its float coverage ratios, on sampled programs and
   random start states. A planted bug in that loop must be caught.
2. A few thousand programs (1,500 per mode): construct shares, token lengths, demonstration lengths
   and branch coverage follow each mode's rules, and the modes differ the way the reference's
   output differs from the earlier recipe's (demonstrations with no action, demonstrations that
   end where they started, programs whose demonstrations miss a branch).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from dsl_executor_oracle import OracleProgram

from karel_lang import parse
from karel_lang.printer import to_line, to_tokens
from karel_lang.samplers import DatasetSampler
from karel_lang.world import World
from synth.dataset import (
    DatasetConfig,
    Demonstrations,
    DemoRecorder,
    Rejection,
    WorldStream,
    generate_dataset,
    random_start_states,
)
from synth.dataset.loader import open_dataset
from synth.dataset.stats import dataset_stats

# -- 1. the kernel against the reference loop -------------------------------------------------


def _reference_loop(text, walls, markers, agent, uniforms, config, mutation=None):
    """`generator_option_key2door.py`'s loop for one program in the branch-coverage mode.

    Returns ("demos" | "no_actions", tries) or (picked start indices, their action lists)."""
    oracle = OracleProgram(text, limit=500, trace=True)
    previous = ratio = oracle.coverage()  # 0.0, or None without branches
    picked, actions = [], []
    trial = 0
    while len(picked) < config.demos and trial < config.max_tries:
        run = oracle.run(
            walls[trial], markers[trial], *(int(v) for v in agent[trial]),
            rule="hprl", cap=1, crash_on_block=True,
        )  # fmt: skip
        if run.ok and not run.crashed:
            ratio = oracle.coverage()
            states = len(run.actions) + 1
            short = config.min_states if mutation != "min_1" else 1
            if ratio is None:
                accept = short <= states <= config.max_states
            else:
                coin = uniforms[trial] < 0.5
                accept = (
                    states <= config.max_states
                    and (states >= short or ratio > previous or (ratio == 1.0 and coin))
                    and (ratio > previous or ratio >= 1.0 or mutation == "no_gain_rule")
                )
            if accept:
                picked.append(trial)
                actions.append(run.actions)
                previous = ratio
        trial += 1
    if len(picked) < config.demos:
        return "demos", config.max_tries
    if max(len(a) for a in actions) + 1 < 2:
        return "no_actions", trial
    return picked, actions


def _outcomes(count: int, seed: int, mutation=None):
    """(kernel, reference loop) outcomes of `count` sampled programs."""
    config = DatasetConfig()
    sampler = DatasetSampler("hprl", seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(count):
        program = sampler.program()
        if len(to_tokens(program)) >= config.token_limit:
            continue
        walls, markers, agent = random_start_states(rng, config.max_tries)
        flips = np.random.default_rng(int(rng.integers(1 << 30)))
        uniforms = np.random.default_rng(flips.integers(1 << 30)).random(config.max_tries)
        recorder = DemoRecorder(config, WorldStream.replay(walls, markers, agent), _Fixed(uniforms))
        ours = recorder.record(program)
        theirs = _reference_loop(to_line(program), walls, markers, agent, uniforms, config,
                                 mutation)  # fmt: skip
        yield program, ours, theirs, (walls, markers, agent)


class _Fixed:
    """An rng whose `random(n)` hands out given numbers (the reference loop's coin flips)."""

    def __init__(self, values: np.ndarray) -> None:
        self.values = values

    def random(self, count: int) -> np.ndarray:
        return self.values[:count]


def _agrees(ours, theirs, states) -> bool:
    if isinstance(ours, Rejection):
        return (ours is Rejection.DEMOS and theirs[0] == "demos") or (
            ours is Rejection.NO_ACTIONS and theirs[0] == "no_actions"
        )
    if isinstance(theirs[0], str):
        return False
    picked, actions = theirs
    walls, markers, agent = states
    if ours.tries != picked[-1] + 1:
        return False
    for d, (start, acts) in enumerate(zip(picked, actions, strict=True)):
        world = World(walls[start], markers[start], *(int(v) for v in agent[start]))
        if not np.array_equal(ours.s_h[d, 0], world.to_leaps(8)):
            return False
        if ours.a_h_len[d] != len(acts) or tuple(ours.a_h[d, : len(acts)]) != tuple(acts):
            return False
    return True


def test_kernel_matches_the_reference_loop() -> None:
    kept = dropped = one_state = 0
    for program, ours, theirs, states in _outcomes(250, seed=21):
        assert _agrees(ours, theirs, states), to_line(program)
        if isinstance(ours, Demonstrations):
            kept += 1
            one_state += int((ours.s_h_len == 1).any())
        else:
            dropped += 1
    assert kept > 50 and dropped > 20 and one_state > 5


@pytest.mark.parametrize("mutation", ["min_1", "no_gain_rule"])
def test_a_planted_bug_in_the_loop_is_caught(mutation: str) -> None:
    caught = any(
        not _agrees(ours, theirs, states)
        for _, ours, theirs, states in _outcomes(250, seed=21, mutation=mutation)
    )
    assert caught, mutation


def test_coverage_counts_failed_tries_and_budget_checks() -> None:
    """The tracer's quirks the kernel must share: a try that crashes still adds the branches
    it evaluated, and a condition whose counter check fails records False."""
    config = DatasetConfig()
    # IF's True branch is only ever seen by tries that then crash (move into the wall).
    program = parse("DEF run m( IF c( frontIsClear c) i( move move move move move move i) m)")
    world_free = World.empty(8, 8, 3, 1, 1)  # facing East: frontIsClear, then the wall
    world_blocked = World.empty(8, 8, 3, 6, 1)  # facing the border: IF false, nothing runs
    worlds = [world_free] + [world_blocked] * 99
    stream = WorldStream.replay(
        np.stack([w.walls for w in worlds]),
        np.stack([w.markers for w in worlds]),
        np.array([w.agent for w in worlds]),
    )
    demos = DemoRecorder(config, stream, _Fixed(np.zeros(100))).record(program)
    # Try 0 crashes but covers True; try 1 covers False (coverage 1.0): accepted although it
    # has one state; then every try is accepted at full coverage (coin flips 0 < 0.5).
    assert isinstance(demos, Rejection) and demos is Rejection.NO_ACTIONS
    walls = np.stack([w.walls for w in worlds])
    markers = np.stack([w.markers for w in worlds])
    agent = np.array([w.agent for w in worlds])
    assert (
        _reference_loop(to_line(program), walls, markers, agent, np.zeros(100), config)[0]
        == "no_actions"
    )


# -- 2. a few thousand programs per mode ------------------------------------------------------


def _kept_coverage_misses(dataset, programs: int) -> tuple[int, int]:
    """(programs with branches, those whose 10 demonstrations miss a branch) among the first
    `programs`, replaying each demonstration with the tracer from its start state."""
    with_branches = missing = 0
    for index in range(programs):
        text = dataset.text(index)
        oracle = OracleProgram(text, limit=500, trace=True)
        if oracle.coverage() is None:
            continue
        with_branches += 1
        example = dataset.example(index)
        for d in range(len(example.s_h_len)):
            world = World.from_leaps(example.s_h[d, 0])
            oracle.run(world.walls, world.markers, *world.agent, rule="hprl", cap=1,
                       crash_on_block=True)  # fmt: skip
        missing += oracle.coverage() < 1.0
    return with_branches, missing


@pytest.fixture(scope="module")
def both_modes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = {}
    for mode in ("cover", "plain"):
        directory = tmp_path_factory.mktemp(mode)
        config = DatasetConfig(n=1500, seed=7, chunk_size=750, cover_branches=mode == "cover")
        assert generate_dataset(config, directory, progress=False).programs == 1500
        out[mode] = directory
    return out


@pytest.mark.slow
def test_each_mode_follows_its_rules_on_thousands_of_programs(both_modes) -> None:
    measured = {}
    for mode, directory in both_modes.items():
        with open_dataset(directory) as dataset:
            stats = dataset_stats(dataset)
            no_action = ends_at_start = 0
            for index in range(len(dataset)):
                example = dataset.example(index)
                lengths, states = example.s_h_len, example.s_h
                no_action += int((lengths == 1).any())
                ends_at_start += int(
                    any(
                        np.array_equal(states[d, 0], states[d, lengths[d] - 1])
                        for d in range(len(lengths))
                    )
                )
            branches, missing = _kept_coverage_misses(dataset, 400)
        measured[mode] = {
            "no_action": no_action / 1500,
            "ends_at_start": ends_at_start / 1500,
            "missing_branch": missing / branches,
            "contains": stats.contains,
        }
        assert stats.tokens.maximum < 40 and stats.tokens.minimum >= 5
        assert stats.demo_states.maximum <= 50
        if mode == "plain":
            # Every demonstration has 2..50 states and changes the state.
            assert stats.demo_states.minimum >= 2 and no_action == 0 and ends_at_start == 0
    cover, plain = measured["cover"], measured["plain"]

    # The reference's own output (issue 11): 29% of programs have a demonstration with no
    # action, 37% one that ends where it started, 26% of those with branches miss a branch;
    # the earlier recipe 0%, 0% and 49%.
    assert 0.15 < cover["no_action"] < 0.45, cover
    assert 0.2 < cover["ends_at_start"] < 0.55, cover
    assert cover["missing_branch"] < plain["missing_branch"], measured
    for construct in ("IFELSE", "IF", "WHILE", "REPEAT"):
        assert 0.05 < cover["contains"][construct] < 0.8, measured
