"""sb3-contrib's recurrent policy with the LSTM run over whole sequences: the same function,
about 9x faster per training minibatch of the DRL-abs `paper` preset (158 ms -> 18 ms).

sb3-contrib's `RecurrentActorCriticPolicy._process_sequence` resets the LSTM state where an
episode starts. When a batch holds an episode start anywhere, it steps the LSTM one time step
at a time in Python (a minibatch of the `paper` DRL-abs preset: 128 steps, each an LSTM call
on 2 or 3 sequences, for the actor and the critic, then autograd back through all of them).
Yet its rollout buffer cuts the minibatches into sequences at every episode start
(`sb3_contrib.common.recurrent.buffers.create_sequencers`), so in training an episode can start
only at a sequence's first step, and during data collection sequences are one step long.
Resetting the initial state of the sequences that start an episode and running the LSTM once
over the whole padded sequence computes the same outputs, states and gradients (the loop's
reset at a later step multiplies by 1.0, which changes nothing), up to float rounding: on the
tests' batches the outputs are bitwise equal and the gradients differ in the last bits (one
LSTM call sums the weights' gradients over the time steps in its own order). Where an
episode starts later in a sequence (never in sb3-contrib's own buffer), the policy falls back
to the library's loop.

Use it in place of `"MlpLstmPolicy"`: `RecurrentPPO(WholeSequenceLstmPolicy, env, ...)`. The
parameters are the library policy's (same names and shapes), so state dicts and checkpoints
of either load into the other (`tests/rl/test_drl_speed.py`); an archive saved with it names
this class, so `RecurrentPPO.load` needs `rl` importable.
"""

from __future__ import annotations

import torch
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from torch import nn

__all__ = ["WholeSequenceLstmPolicy", "process_sequence"]


def process_sequence(
    features: torch.Tensor,
    lstm_states: tuple[torch.Tensor, torch.Tensor],
    episode_starts: torch.Tensor,
    lstm: nn.LSTM,
) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
    """What `RecurrentActorCriticPolicy._process_sequence` computes (same arguments, same
    results): `features` of `n_seq` sequences laid end to end, (n_seq * length, input_size),
    their initial `lstm_states` (layers, n_seq, hidden) and `episode_starts` (n_seq * length);
    the LSTM's outputs, (n_seq * length, hidden), and its final states."""
    n_seq = lstm_states[0].shape[1]
    # (n_seq * length, input) -> (length, n_seq, input), as the library lays them out.
    sequence = features.reshape((n_seq, -1, lstm.input_size)).swapaxes(0, 1)
    starts = episode_starts.reshape((n_seq, -1)).swapaxes(0, 1)
    if bool((starts[1:] != 0.0).any()):
        # An episode starts inside a sequence: the library's step-by-step loop.
        # (sb3-contrib annotates its result as two tensors; it is the output and the states)
        return RecurrentActorCriticPolicy._process_sequence(  # type: ignore[return-value]
            features, lstm_states, episode_starts, lstm
        )
    if bool((starts[0] != 0.0).any()):
        keep = (1.0 - starts[0]).view(1, n_seq, 1)
        lstm_states = (keep * lstm_states[0], keep * lstm_states[1])
    output, states = lstm(sequence, lstm_states)
    return torch.flatten(output.transpose(0, 1), start_dim=0, end_dim=1), states


class WholeSequenceLstmPolicy(RecurrentActorCriticPolicy):
    """sb3-contrib's `MlpLstmPolicy` whose LSTM runs over whole sequences (`process_sequence`)."""

    _process_sequence = staticmethod(process_sequence)  # type: ignore[assignment]
