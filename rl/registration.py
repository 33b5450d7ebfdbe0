"""Registers a gymnasium environment for every task of every suite, derived from the table.

Ids: `karel-<suite>/<Task>-v0`, e.g. `karel-hprl/Maze-v0` or `karel-lelis/DoorKey-v0`
(gymnasium allows one namespace per id, so the suite is part of it). Importing this module
registers them all; `gym.make("rl.registration:karel-hprl/Maze-v0")` imports it for you.
Keyword arguments of `gym.make` go to `rl.envs.KarelEnv` (`observation="perceptions"`,
`configs=[...]`, `params={...}`, `render_mode=...`).

Episodes are truncated after the suite's `max_episode_steps` (the task table): 500 actions
for `hprl` (HPRL's 5 sub-programs of 100 actions each), 10,000 for `lelis` (its call budget;
every action is a call).
"""

from __future__ import annotations

import gymnasium as gym

from rl.tasks import TASKS

__all__ = ["ENV_IDS", "register_envs"]

ENV_IDS: tuple[str, ...] = tuple(spec.gym_id for spec in TASKS)


def register_envs() -> tuple[str, ...]:
    """Register every task's environment (idempotent); returns the ids."""
    for spec in TASKS:
        if spec.gym_id in gym.registry:
            continue
        gym.register(
            id=spec.gym_id,
            entry_point="rl.envs:KarelEnv",
            kwargs={"task": spec.name, "suite": spec.suite},
            max_episode_steps=spec.suite_spec.max_episode_steps,
        )
    return ENV_IDS


register_envs()
