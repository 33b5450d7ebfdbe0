"""An SB3 agent's training state, saved and restored exactly, for runs that resume.

SB3's own `save`/`load` keeps the parameters and hyper-parameters, which is what a finished
policy needs (`model.save("policy.zip")`, `PPO.load`), but not what a resumed run needs to
continue the same curve: the step counters, the last observations and episode starts the next
rollout begins from (and a recurrent policy's LSTM states), the episode statistics, torch's
generator and numpy's global generator (SB3's rollout buffer draws its minibatch order from
it). `training_state` gathers those, `restore_training_state` puts them back; callers add
their environments' `state_dict()` and save the whole with `save_blob` (atomically).
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["COUNTERS", "load_blob", "restore_training_state", "save_blob", "training_state"]

COUNTERS = ("num_timesteps", "_n_updates", "_episode_num")


def training_state(model: Any) -> dict[str, Any]:
    """What `restore_training_state` needs to continue training `model` exactly."""
    state = {
        "parameters": model.get_parameters(),
        "counters": {k: getattr(model, k) for k in COUNTERS},
        "last_obs": model._last_obs,
        "last_episode_starts": model._last_episode_starts,
        "ep_info_buffer": list(model.ep_info_buffer or []),
        "torch_rng": torch.get_rng_state(),
        "numpy_rng": np.random.get_state(),
    }
    lstm = getattr(model, "_last_lstm_states", None)
    if lstm is not None:  # sb3-contrib's RecurrentPPO
        state["last_lstm_states"] = lstm
    return state


def restore_training_state(model: Any, state: dict[str, Any]) -> None:
    """Put back what `training_state` saved (the model must be built the same way)."""
    model.set_parameters(state["parameters"], exact_match=True)
    for key, value in state["counters"].items():
        setattr(model, key, value)
    model._last_obs = state["last_obs"]
    model._last_episode_starts = state["last_episode_starts"]
    model.ep_info_buffer = deque(state["ep_info_buffer"], maxlen=model._stats_window_size)
    model.ep_success_buffer = deque(maxlen=model._stats_window_size)
    if "last_lstm_states" in state:
        model._last_lstm_states = state["last_lstm_states"]
    torch.set_rng_state(state["torch_rng"])
    if "numpy_rng" in state:  # absent in checkpoints written before it was kept
        np.random.set_state(state["numpy_rng"])


def save_blob(path: Path, blob: dict[str, Any]) -> None:
    """`torch.save` to a temporary file, then rename: a kill never leaves half a file."""
    temporary = path.with_suffix(".tmp")
    torch.save(blob, temporary)
    temporary.replace(path)


def save_numbered_blob(directory: Path, prefix: str, number: int, blob: dict[str, Any]) -> str:
    """Save checkpoint number `number` as DIRECTORY/PREFIX-NUMBER.pt (atomically) and delete
    number - 2, so the two newest stay: the one a resume reads and the one before it. The file
    name, for the run's checkpoint.json."""
    name = f"{prefix}-{number}.pt"
    save_blob(directory / name, blob)
    (directory / f"{prefix}-{number - 2}.pt").unlink(missing_ok=True)
    return name


def load_blob(path: Path) -> dict[str, Any]:
    return torch.load(path, weights_only=False)
