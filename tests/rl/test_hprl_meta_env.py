"""HPRL's meta environment over a stub decoder: known rewards, horizon, early end, invalid
sub-programs, episodic reward, composed-program equality, seeding, check_env, the VecEnv."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env

from karel_lang import parse
from karel_lang.ast import Program
from karel_lang.interpreter import compile_program
from karel_lang.samplers import DatasetSampler
from karel_lang.semantics import Counting
from rl.evaluate import evaluate
from rl.hprl import MetaBatch, MetaEnv, MetaEnvConfig, MetaVecEnv, VaeDecoder
from rl.hprl.config import INVALID_REWARD
from rl.hprl.decoders import SubProgram, as_program
from rl.hprl.meta_env import composed_program
from rl.tasks import get_task, task_names

CLIMB = parse("DEF run m( WHILE c( noMarkersPresent c) w( turnLeft move turnRight move w) m)")
PICK = parse("DEF run m( pickMarker m)")
MOVE_PICK = parse("DEF run m( move pickMarker m)")
TURN = parse("DEF run m( turnLeft m)")


class StubDecoder:
    """Latent row -> programs[argmax(row)]: a one-hot action picks a known sub-program."""

    def __init__(self, programs: list[Program | None]) -> None:
        self.programs = programs
        self.latent = len(programs)

    def decode(self, latents: np.ndarray) -> list[Program | None]:
        return [self.programs[int(np.argmax(row))] for row in latents]

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


def _batch(task, programs, n_envs=1, **config) -> tuple[MetaBatch, StubDecoder]:
    decoder = StubDecoder(programs)
    config.setdefault("squash", False)
    return MetaBatch(task, n_envs, decoder, MetaEnvConfig(**config), seed=3), decoder


def _pick(batch: MetaBatch, *choices: int) -> np.ndarray:
    actions = np.full((batch.n_envs, batch.decoder.latent), -1.0)
    actions[np.arange(batch.n_envs), list(choices)] = 1.0
    return actions


def test_dense_rewards_are_the_sub_programs_rewards():
    batch, _ = _batch("Harvester", [PICK, MOVE_PICK, TURN])
    batch.reset_all()
    first = batch.step(_pick(batch, 0))
    assert first.rewards[0] == pytest.approx(1 / 36, abs=1e-15)
    again = batch.step(_pick(batch, 0))  # the cell is empty now: the world carried over
    assert again.rewards[0] == 0.0
    third = batch.step(_pick(batch, 1))
    assert third.rewards[0] == pytest.approx(1 / 36, abs=1e-15)
    assert batch.agent[0, 1] == 2  # moved one cell east of the start (h-2, 1)
    assert not (first.terminated.any() or third.truncated.any())


def test_horizon_truncates_and_reports_the_episode():
    batch, _ = _batch("Harvester", [TURN], horizon=3)
    batch.reset_all()
    for step in range(3):
        out = batch.step(_pick(batch, 0))
        assert out.truncated[0] == (step == 2)
        assert not out.terminated[0]
    assert out.infos[0]["episode"] == {"r": 0.0, "l": 3}
    assert out.infos[0]["programs"] == (TURN, TURN, TURN)
    with pytest.raises(Exception, match="reset"):
        batch.step(_pick(batch, 0))


def test_the_episode_ends_early_when_the_task_is_done():
    batch, _ = _batch("StairClimber", [CLIMB])
    batch.reset_all()
    out = batch.step(_pick(batch, 0))
    assert out.rewards[0] == 1.0
    assert out.terminated[0] and not out.truncated[0]
    assert out.infos[0]["episode"]["l"] == 1


def test_invalid_sub_program_scores_minus_0_001_and_leaves_the_world():
    batch, _ = _batch("Harvester", [None, PICK], horizon=5)
    batch.reset_all()
    before = [a.copy() for a in (batch.walls, batch.markers, batch.agent, batch.tstate)]
    out = batch.step(_pick(batch, 0))
    assert out.rewards[0] == INVALID_REWARD
    after = (batch.walls, batch.markers, batch.agent, batch.tstate)
    assert all(np.array_equal(x, y) for x, y in zip(before, after, strict=True))
    assert out.infos[0]["reason"] == "invalid"
    for _ in range(4):
        out = batch.step(_pick(batch, 0))
    assert out.truncated[0]  # invalid programs use up their macro steps
    assert out.infos[0]["episode"]["r"] == pytest.approx(5 * INVALID_REWARD)


def test_episodic_reward_is_zero_until_the_end_then_the_dense_sum():
    choices = (1, 0, 2, 1, 1)
    totals = {}
    for mode in ("dense", "episodic"):
        batch, _ = _batch("Harvester", [None, PICK, MOVE_PICK], reward=mode)
        batch.reset_all()
        rewards = [batch.step(_pick(batch, c)).rewards[0] for c in choices]
        totals[mode] = rewards
    assert totals["episodic"][:-1] == [0.0] * 4
    assert totals["episodic"][-1] == pytest.approx(sum(totals["dense"]), abs=1e-12)
    # pick (1/36), invalid, move+pick (1/36), then two picks on the emptied cell (0 each)
    assert sum(totals["dense"]) == pytest.approx(2 / 36 + INVALID_REWARD, abs=1e-12)


@pytest.mark.parametrize("task", task_names("hprl"))
def test_macro_rewards_sum_to_the_composed_programs_return(task):
    sampler = DatasetSampler(seed=7)
    programs: list[Program | None] = [*sampler.programs(7), None]
    batch, _ = _batch(task, programs, n_envs=4)
    rng = np.random.default_rng(11)
    batch.reset_all()
    seeds = batch.config_seeds.copy()
    totals = np.zeros(4)
    ended = [None] * 4
    while any(e is None for e in ended):
        out = batch.step(_pick(batch, *rng.integers(0, len(programs), size=4)))
        for env in range(4):
            if ended[env] is None:
                totals[env] += out.rewards[env]
                if "episode" in out.infos[env]:
                    ended[env] = out.infos[env]["programs"]
        for env in range(4):  # keep finished envs stepping on a fresh episode
            if ended[env] is not None and batch.steps[env] >= batch.config.horizon:
                batch.reset_env(env)
    for env in range(4):
        history = ended[env]
        invalid = sum(p is None for p in history)
        composed = composed_program(history)
        expected = invalid * INVALID_REWARD
        if composed is not None:
            result = evaluate(composed, task, "hprl", seeds=[int(seeds[env])])
            expected += float(result.returns[0])
        assert totals[env] == pytest.approx(expected, abs=1e-12), (task, history)


def test_each_env_has_its_own_configuration_stream_and_seeds_reproduce():
    programs = [TURN]
    first, _ = _batch("Maze", programs, n_envs=8)
    first.reset_all()
    assert len(set(first.config_seeds.tolist())) == 8  # not one shared seed
    second, _ = _batch("Maze", programs, n_envs=8)
    second.reset_all()
    assert np.array_equal(first.config_seeds, second.config_seeds)
    assert np.array_equal(first.walls, second.walls)
    second.seed(4)
    second.reset_all()
    assert not np.array_equal(first.config_seeds, second.config_seeds)


def test_state_observation_is_the_world_and_open_loop_marks_the_step():
    task = get_task("DoorKey")
    batch, _ = _batch(task, [PICK], n_envs=2, observation="state")
    obs = batch.reset_all()
    for env in range(2):
        world = task.generate(int(batch.config_seeds[env])).world()
        assert np.array_equal(obs[env], world.to_lelis(8).astype(np.uint8))
    open_loop, _ = _batch(task, [PICK], n_envs=1)
    images = [open_loop.reset_all()[0]]
    for _ in range(4):
        images.append(open_loop.step(_pick(open_loop, 0)).observations[0])
    for step, image in enumerate(images):
        assert image[1].sum() == step and image[6].sum() == step  # agent East + 1 marker
        assert image[4, 0].all() and image[4, -1].all() and image[4, 1:-1, 1:-1].sum() == 0


@pytest.mark.parametrize("squash", [False, True])
def test_check_env_passes_on_the_single_env(squash):
    env = MetaEnv("StairClimber", StubDecoder([None, TURN, CLIMB]), MetaEnvConfig(squash=squash))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # SB3's advice about image sizes and action ranges
        check_env(env, warn=False)
    obs, info = env.reset(seed=1, options={"config_seed": 5})
    assert info["config_seed"] == 5 and env.observation_space.contains(obs)


def test_vec_env_resets_finished_envs_and_keeps_the_terminal_observation():
    decoder = StubDecoder([TURN, CLIMB])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3 warns when a VecEnv has no render_mode
        env = MetaVecEnv(MetaBatch("StairClimber", 2, decoder, MetaEnvConfig(squash=False)))
    assert env.render_mode is None
    env.reset()
    actions = np.array([[1.0, -1.0], [-1.0, 1.0]])  # env 0 turns, env 1 solves
    obs, rewards, dones, infos = env.step(actions)
    assert rewards.tolist() == [0.0, 1.0] and dones.tolist() == [False, True]
    assert infos[1]["TimeLimit.truncated"] is False
    assert infos[1]["terminal_observation"][1].sum() == 1  # step 1 marked
    assert obs[1][1].sum() == 0  # the new episode's first image
    assert env.batch.steps[1] == 0


def test_squashing_decodes_tanh_of_the_action():
    seen = []

    class Recorder(StubDecoder):
        def decode(self, latents):
            seen.append(latents.copy())
            return super().decode(latents)

    batch = MetaBatch("Maze", 1, Recorder([TURN, PICK]), MetaEnvConfig(squash=True))
    batch.reset_all()
    batch.step(np.array([[3.0, -0.5]]))
    assert np.allclose(seen[0], np.tanh([[3.0, -0.5]]), atol=1e-7)


class AstDecoder:
    """The VAE decoder's sub-programs handed over as ASTs (compiled from the AST, not ids)."""

    def __init__(self, inner: VaeDecoder) -> None:
        self.inner = inner
        self.latent = inner.latent

    def decode(self, latents: np.ndarray) -> list[Program | None]:
        return [None if p is None else as_program(p) for p in self.inner.decode(latents)]

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


@pytest.mark.parametrize("task", ["CleanHouse", "DoorKey", "Seeder"])
def test_vae_sub_programs_compiled_from_ids_run_like_their_asts(task):
    """The meta env runs the VAE's sub-programs from code compiled straight from their token
    ids (statement counting for the hprl suite); running their ASTs instead changes nothing."""
    decoder = VaeDecoder()
    rng = np.random.default_rng(5)
    fast = MetaBatch(task, 8, decoder, MetaEnvConfig(), seed=2)
    slow = MetaBatch(task, 8, AstDecoder(decoder), MetaEnvConfig(), seed=2)
    fast.reset_all()
    slow.reset_all()
    for _ in range(3):
        actions = rng.normal(size=(8, decoder.latent))
        a, b = fast.step(actions), slow.step(actions)
        assert np.array_equal(a.rewards, b.rewards)
        assert [i["reason"] for i in a.infos] == [i["reason"] for i in b.infos]
        for name in ("walls", "markers", "agent", "tstate"):
            assert np.array_equal(getattr(fast, name), getattr(slow, name))
        for info in a.infos:
            sub = info["sub_program"]
            assert isinstance(sub, SubProgram)
            assert np.array_equal(
                sub.compiled(Counting.STATEMENTS).code,
                compile_program(sub.program, Counting.STATEMENTS).code,
            )
        for env in np.flatnonzero(a.terminated | a.truncated):
            fast.reset_env(int(env))
            slow.reset_env(int(env))
