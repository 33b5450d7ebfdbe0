"""`DelayedActorSAC` (HPRL's SAC schedule on SB3) on a small continuous env, gradient step by
gradient step: the actor and the temperature change exactly on the steps whose number in the
run is a multiple of the actor interval, the critic on every step, the target critic on the
multiples of its interval; one `train` call of K steps equals K calls of one; interval 1 is
SB3's SAC bit for bit (parameters and logged losses); SB3's save/load keeps the counter."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import configure

from karel_lang.errors import KarelValueError
from rl.hprl.delayed_sac import DelayedActorSAC

FILL = 40  # transitions collected before the gradient steps under test (no training in them)
BATCH = 16


def _model(cls=DelayedActorSAC, *, seed: int = 3, fill: bool = True, **kwargs):
    model = cls(
        "MlpPolicy", "Pendulum-v1", learning_starts=FILL, batch_size=BATCH, buffer_size=500,
        policy_kwargs={"net_arch": [8, 8]}, seed=seed, device="cpu", verbose=0, **kwargs,
    )  # fmt: skip
    if fill:
        model.learn(FILL)  # num_timesteps == learning_starts: collected, never trained
        assert model._n_updates == 0
    return model


def _reseed() -> None:
    """The same draws for each of two models trained one after the other (the replay buffer
    samples with numpy's global generator, the actor with torch's)."""
    torch.manual_seed(7)
    np.random.seed(7)


def _flat(parameters) -> torch.Tensor:
    return torch.cat([p.detach().flatten().clone() for p in parameters])


def _snapshot(model) -> dict[str, torch.Tensor]:
    return {
        "actor": _flat(model.actor.parameters()),
        "critic": _flat(model.critic.parameters()),
        "target": _flat(model.critic_target.parameters()),
        "temperature": model.log_ent_coef.detach().clone(),
    }


def _same_state(a, b) -> bool:
    first, second = a.policy.state_dict(), b.policy.state_dict()
    return first.keys() == second.keys() and all(torch.equal(first[k], second[k]) for k in first)


def _attribute(model, dotted: str):
    for name in dotted.split("."):
        model = getattr(model, name)
    return model


def _same_optimizer(a: torch.optim.Optimizer, b: torch.optim.Optimizer) -> bool:
    """Equal per-parameter state (Adam's moments and step counts) and hyper-parameters."""
    first, second = a.state_dict(), b.state_dict()
    if (
        first["param_groups"] != second["param_groups"]
        or first["state"].keys() != second["state"].keys()
    ):
        return False
    return all(
        first["state"][i].keys() == second["state"][i].keys()
        and all(torch.equal(first["state"][i][k], second["state"][i][k]) for k in first["state"][i])
        for i in first["state"]
    )


def _changed_on(model, steps: int) -> dict[str, list[int]]:
    """The gradient steps (numbered in the run) on which each part's parameters changed."""
    changed: dict[str, list[int]] = {"actor": [], "critic": [], "target": [], "temperature": []}
    for _ in range(steps):
        number = model._n_updates
        before = _snapshot(model)
        model.train(gradient_steps=1, batch_size=BATCH)
        after = _snapshot(model)
        for part, values in before.items():
            if not torch.equal(values, after[part]):
                changed[part].append(number)
    return changed


def test_each_part_changes_exactly_on_its_interval():
    model = _model(actor_update_interval=3, target_update_interval=4)
    changed = _changed_on(model, 13)
    assert changed["actor"] == [0, 3, 6, 9, 12]
    assert changed["temperature"] == [0, 3, 6, 9, 12]  # it goes with the actor, as in HPRL
    assert changed["critic"] == list(range(13))
    assert changed["target"] == [0, 4, 8, 12]
    # The optimisers stepped exactly as often (Adam counts its own steps).
    adam_steps = {
        name: int(next(iter(optimizer.state.values()))["step"])
        for name, optimizer in [
            ("actor", model.actor.optimizer),
            ("critic", model.critic.optimizer),
            ("temperature", model.ent_coef_optimizer),
        ]
    }
    assert adam_steps == {"actor": 5, "critic": 13, "temperature": 5}
    assert model._n_updates == 13


def test_one_call_of_k_steps_equals_k_calls_of_one():
    # The intervals count over the run, not inside one `train` call (SB3's target interval
    # restarts at every call).
    whole, pieces = (_model(actor_update_interval=3, target_update_interval=4) for _ in range(2))
    _reseed()
    whole.train(gradient_steps=11, batch_size=BATCH)
    _reseed()
    for _ in range(11):
        pieces.train(gradient_steps=1, batch_size=BATCH)
    assert whole._n_updates == pieces._n_updates == 11
    assert _same_state(whole, pieces)
    assert torch.equal(whole.log_ent_coef, pieces.log_ent_coef)


@pytest.mark.parametrize(
    ("gradient_steps", "target_update_interval"),
    [(1, 1), (4, 2)],  # SB3 counts its target interval inside a call: these agree with ours
)
def test_interval_one_is_sb3s_sac(gradient_steps, target_update_interval):
    settings = {"gradient_steps": gradient_steps, "target_update_interval": target_update_interval}
    # Each is built (which seeds the global generators) and trained before the next.
    plain = _model(SAC, fill=False, **settings)
    plain.learn(FILL + 32 // gradient_steps)
    delayed = _model(actor_update_interval=1, fill=False, **settings)
    delayed.learn(FILL + 32 // gradient_steps)
    assert plain._n_updates == delayed._n_updates == 32
    assert _same_state(plain, delayed)
    assert torch.equal(plain.log_ent_coef, delayed.log_ent_coef)
    for optimizer in ["actor.optimizer", "critic.optimizer", "ent_coef_optimizer"]:
        assert _same_optimizer(_attribute(plain, optimizer), _attribute(delayed, optimizer))
    logged = [
        "train/actor_loss", "train/critic_loss", "train/ent_coef", "train/ent_coef_loss",
        "train/n_updates",
    ]  # fmt: skip
    # The last `train` call's records (nothing was dumped: no episode ended).
    assert {k: plain.logger.name_to_value[k] for k in logged} == {
        k: delayed.logger.name_to_value[k] for k in logged
    }


def test_sb3_save_and_load_keep_the_counter_and_the_intervals(tmp_path):
    model = _model(actor_update_interval=3, target_update_interval=4)
    model.train(gradient_steps=5, batch_size=BATCH)
    model.save(tmp_path / "sac.zip")
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    loaded = DelayedActorSAC.load(tmp_path / "sac.zip", device="cpu")
    loaded.load_replay_buffer(tmp_path / "buffer.pkl")
    loaded.set_logger(configure(None, []))
    assert (loaded._n_updates, loaded.actor_update_interval, loaded.target_update_interval) == (
        5, 3, 4,
    )  # fmt: skip
    # From the same random state, both continue the same way: gradient step 5 is no actor
    # step, 6 is (a counter restarted at 0 would step the actor on 5).
    for continuing in (model, loaded):
        _reseed()
        continuing.train(gradient_steps=7, batch_size=BATCH)
    assert _same_state(model, loaded)
    assert torch.equal(model.log_ent_coef, loaded.log_ent_coef)


@pytest.mark.parametrize("bad", [0, -2, 1.5, True])
def test_an_interval_below_one_is_refused(bad):
    with pytest.raises(KarelValueError, match="actor_update_interval"):
        _model(actor_update_interval=bad, fill=False)
    with pytest.raises(KarelValueError, match="target_update_interval"):
        _model(target_update_interval=bad, fill=False)
