"""The program-embedding VAE of HPRL (SPEC §5), with grammar-masked decoding and the executor.

Three parts, each a small `nn.Module`, joined in `ProgramVAE`:

- `Encoder`: token ids -> Embedding(V, V) -> one-layer GRU(256) over the program's tokens (no
  pads: a packed sequence) -> final hidden state -> compression Linear(256 -> 64) -> mu and
  log sigma, each Linear(64 -> latent). A sample is z = mu + sigma * eps with eps ~ N(0, 0.1²)
  (HPRL's `latent_std_sigma`: the 0.1 scales eps, not sigma), then z = tanh(z): embeddings live
  in the cube (-1, 1)^latent. The KL term is taken on (mu, sigma) against N(0, I), as HPRL does.
  LEAPS's model (`ModelConfig` preset `leaps`) has no compression layer (mu, log sigma read
  the GRU state; latent = hidden), eps ~ N(0, 1) and no tanh.
- `Decoder`: Linear(latent -> 256) (the compression decoder; z itself without compression)
  maps z to a vector that is both the GRU's initial hidden state and a constant context fed at
  every step; the step input is the previous token's embedding
  (Embedding(V, V)) concatenated with the context; the logits come from an MLP over
  [GRU output, token embedding, context] -> 256 -> tanh -> V. The first input is `DEF` (there is
  no start token), so the decoder emits the tokens after `DEF`. Logits are masked with the
  grammar's exact masks (`karel_lang.masks`) both under teacher forcing and when decoding.
- `Executor`, the neural program executor pi(a | z, s) of the latent behaviour loss: a CNN over
  the one-hot Karel state (Conv 3x3 32, ReLU, Conv 3x3 32, ReLU, Linear 64, ReLU), concatenated
  with z and the previous action's embedding (Embedding(6, 6); the first "previous action" is
  the stop class 5), into GRU(64) whose initial state is z (or Linear(latent -> 64)(z) when the
  latent size is not 64), then an MLP 64 -> 64 -> 64 -> 6 (tanh between). Classes 0..4 are the
  world actions, 5 is stop.

Under teacher forcing every input of both recurrent parts is known in advance, so training runs
each GRU once over whole (packed) sequences instead of stepping it in Python as the reference
does; decoding steps the same GRU one token at a time (`Decoder.step`).

Initialisation follows the reference: GRU weights orthogonal and biases zero, the decoder's
output MLP orthogonal with gain sqrt(2), the executor's layers orthogonal with the ReLU gain.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor, nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from karel_lang.vocab import Vocabulary
from synth.vae.config import ModelConfig

__all__ = [
    "EXECUTOR_CLASSES",
    "STOP_ACTION",
    "Decoder",
    "Encoder",
    "Executor",
    "ModelConfig",
    "ProgramVAE",
    "VaeOutput",
    "kl_divergence",
    "masked_logits",
]

STOP_ACTION = 5
"""Executor class that ends a demonstration (and the first "previous action" input)."""
EXECUTOR_CLASSES = 6
"""The five world actions (0 move, 1 turnLeft, 2 turnRight, 3 pickMarker, 4 putMarker) + stop."""

_MASKED = torch.finfo(torch.float32).min  # the reference's -FLT_MAX


def _init_gru(gru: nn.GRU) -> None:
    for name, parameter in gru.named_parameters():
        if "bias" in name:
            nn.init.zeros_(parameter)
        else:
            nn.init.orthogonal_(parameter)


def _init_linear(layer: nn.Linear | nn.Conv2d, gain: float) -> None:
    nn.init.orthogonal_(layer.weight, gain=gain)
    assert layer.bias is not None
    nn.init.zeros_(layer.bias)


def masked_logits(logits: Tensor, mask: Tensor) -> Tensor:
    """`logits` with every token outside `mask` set to -FLT_MAX (softmax gives it 0)."""
    return logits.masked_fill(~mask, _MASKED)


class Encoder(nn.Module):
    """Program tokens -> (mu, log sigma) of the latent distribution."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        vocab = config.vocabulary.size
        self.embedding = nn.Embedding(vocab, vocab)
        self.gru = nn.GRU(vocab, config.hidden, batch_first=True)
        # LEAPS (compressed = 0) reads mu and log sigma from the GRU's state itself.
        width = config.compressed or config.hidden
        self.compress = nn.Linear(config.hidden, width) if config.compressed else nn.Identity()
        self.mu = nn.Linear(width, config.latent)
        self.log_sigma = nn.Linear(width, config.latent)
        _init_gru(self.gru)

    def forward(self, tokens: Tensor, lengths: Tensor) -> tuple[Tensor, Tensor]:
        """`tokens` int64 (B, T) from `DEF`, `lengths` (B,) tokens per program (no pads)."""
        packed = pack_padded_sequence(
            self.embedding(tokens), lengths.cpu(), batch_first=True, enforce_sorted=False
        )
        _, final = self.gru(packed)
        compressed = self.compress(final[0])
        return self.mu(compressed), self.log_sigma(compressed)


class Decoder(nn.Module):
    """z -> token logits, one step per token after `DEF`."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        vocab = config.vocabulary.size
        # The compression decoder; without compression (LEAPS) z itself is the GRU's state.
        self.expand = (
            nn.Linear(config.latent, config.hidden) if config.compressed else nn.Identity()
        )
        self.embedding = nn.Embedding(vocab, vocab)
        self.gru = nn.GRU(vocab + config.hidden, config.hidden, batch_first=True)
        self.output = nn.Sequential(
            nn.Linear(2 * config.hidden + vocab, config.hidden),
            nn.Tanh(),
            nn.Linear(config.hidden, vocab),
        )
        _init_gru(self.gru)
        for layer in self.output:
            if isinstance(layer, nn.Linear):
                _init_linear(layer, math.sqrt(2.0))

    def context(self, z: Tensor) -> Tensor:
        """(B, hidden): the initial hidden state and per-step context of latents `z`."""
        return self.expand(z)

    def _logits(self, outputs: Tensor, embedded: Tensor, context: Tensor) -> Tensor:
        return self.output(torch.cat([outputs, embedded, context], dim=-1))

    def forward(self, z: Tensor, inputs: Tensor) -> Tensor:
        """Teacher-forced logits (B, T, V): `inputs` (B, T) are the previous tokens (from DEF).

        Positions past a row's end compute garbage that the loss ignores; the GRU is causal, so
        they never influence earlier positions.
        """
        context = self.context(z)
        embedded = self.embedding(inputs)
        steps = inputs.shape[1]
        expanded = context.unsqueeze(1).expand(-1, steps, -1)
        outputs, _ = self.gru(torch.cat([embedded, expanded], dim=-1), context.unsqueeze(0))
        return self._logits(outputs, embedded, expanded)

    def step(self, tokens: Tensor, state: Tensor, context: Tensor) -> tuple[Tensor, Tensor]:
        """One decoding step: previous tokens (B,), GRU state (1, B, hidden) -> logits, state."""
        embedded = self.embedding(tokens).unsqueeze(1)
        inputs = torch.cat([embedded, context.unsqueeze(1)], dim=-1)
        outputs, state = self.gru(inputs, state)
        return self._logits(outputs[:, 0], embedded[:, 0], context), state


class Executor(nn.Module):
    """pi(a | z, s): the next action (or stop) of the program embedded as z, in state s."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        hidden = config.executor_hidden
        relu = nn.init.calculate_gain("relu")
        conv_h, conv_w = config.height - 4, config.width - 4
        self.state_encoder = nn.Sequential(
            nn.Conv2d(config.channels, 32, 3),
            nn.ReLU(),
            nn.Conv2d(32, 32, 3),
            nn.ReLU(),
            nn.Flatten(),
            nn.Linear(32 * conv_h * conv_w, hidden),
            nn.ReLU(),
        )
        self.action_embedding = nn.Embedding(EXECUTOR_CLASSES, EXECUTOR_CLASSES)
        self.project = (
            nn.Linear(config.latent, hidden) if config.latent != hidden else nn.Identity()
        )
        self.gru = nn.GRU(config.latent + hidden + EXECUTOR_CLASSES, hidden, batch_first=True)
        self.output = nn.Sequential(
            nn.Linear(hidden, hidden),
            nn.Tanh(),
            nn.Linear(hidden, hidden),
            nn.Tanh(),
            nn.Linear(hidden, EXECUTOR_CLASSES),
        )
        _init_gru(self.gru)
        for layer in (*self.state_encoder, *self.output):
            if isinstance(layer, (nn.Linear, nn.Conv2d)):
                _init_linear(layer, relu)

    def forward(
        self,
        z: Tensor,
        demo_program: Tensor,
        states: Tensor,
        state_slot: Tensor,
        previous: Tensor,
        steps: Tensor,
        state_index: Tensor | None = None,
    ) -> Tensor:
        """Teacher-forced action logits for a batch of demonstrations.

        Args:
            z: (B, latent) program embeddings.
            demo_program: (M,) the program row of each demonstration.
            states: (K, C, H, W) every state of every demonstration, one-hot as float; or,
                with `state_index`, (U, C, H, W) the distinct ones.
            state_slot: (K,) where each state goes in the (M, T) grid: `demo * T + t`.
            previous: (M, T) the previous action at each step (stop at t = 0).
            steps: (M,) steps per demonstration (its states; the last one predicts stop).
            state_index: (K,) which of the distinct `states` each step shows (None: `states`
                holds every step's).

        Returns:
            (M, T, 6) logits; positions at or past `steps` are padding.
        """
        demos, width = previous.shape
        embedded = self.state_encoder(states)
        if state_index is not None:
            embedded = embedded[state_index]
        grid = embedded.new_zeros(demos * width, embedded.shape[1])
        grid = grid.index_copy(0, state_slot, embedded)
        latent = z[demo_program]
        inputs = torch.cat(
            [
                latent.unsqueeze(1).expand(-1, width, -1),
                grid.view(demos, width, -1),
                self.action_embedding(previous),
            ],
            dim=-1,
        )
        packed = pack_padded_sequence(inputs, steps.cpu(), batch_first=True, enforce_sorted=False)
        outputs, _ = self.gru(packed, self.project(latent).unsqueeze(0))
        outputs, _ = pad_packed_sequence(outputs, batch_first=True, total_length=width)
        return self.output(outputs)


class VaeOutput(NamedTuple):
    """What a training forward pass returns."""

    token_logits: Tensor
    """(B, T, V) masked teacher-forced logits of the tokens after `DEF`."""
    action_logits: Tensor | None
    """(M, T', 6) executor logits (None without demonstrations)."""
    mu: Tensor
    log_sigma: Tensor
    z: Tensor
    """(B, latent) the sampled, tanh-squashed embeddings fed to decoder and executor."""


class ProgramVAE(nn.Module):
    """Encoder, decoder and executor of SPEC §5 (see the module docstring)."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = Encoder(config)
        self.decoder = Decoder(config)
        self.executor = Executor(config)

    @property
    def vocab(self) -> Vocabulary:
        return self.config.vocabulary

    def sample_latent(
        self,
        mu: Tensor,
        log_sigma: Tensor,
        generator: torch.Generator | None = None,
        *,
        noise: Tensor | None = None,
    ) -> Tensor:
        """z = tanh(mu + sigma * eps), eps ~ N(0, latent_std²) (without tanh when the model
        does not squash, as LEAPS); eps is `noise` when given (a standard normal draw of mu's
        shape), else drawn from `generator`."""
        if noise is None:
            eps = torch.randn(mu.shape, generator=generator, dtype=mu.dtype, device=mu.device)
        else:
            eps = noise.to(dtype=mu.dtype, device=mu.device)
        z = mu + torch.exp(log_sigma) * (self.config.latent_std * eps)
        return torch.tanh(z) if self.config.squash else z

    def embed(self, tokens: Tensor, lengths: Tensor) -> Tensor:
        """The deterministic embedding tanh(mu) (mu without squashing) of programs, for
        reconstruction and search."""
        mu, _ = self.encoder(tokens, lengths)
        return torch.tanh(mu) if self.config.squash else mu

    def forward(
        self,
        tokens: Tensor,
        lengths: Tensor,
        token_masks: Tensor,
        demos: dict[str, Tensor] | None = None,
        generator: torch.Generator | None = None,
    ) -> VaeOutput:
        """Teacher-forced pass over a batch.

        Args:
            tokens: (B, T + 1) ids from `DEF`, padded with `<pad>` (T >= longest length).
            lengths: (B,) tokens per program, `DEF` included.
            token_masks: (B, T, V) bool, the grammar mask of each target position
                (the tokens allowed after `tokens[:, :t + 1]`).
            demos: the executor's inputs (`Executor.forward` keywords), or None to skip it.
            generator: the source of eps (for reproducible training).
        """
        mu, log_sigma = self.encoder(tokens, lengths)
        z = self.sample_latent(mu, log_sigma, generator)
        logits = self.decoder(z, tokens[:, :-1])
        logits = masked_logits(logits, token_masks)
        actions = None if demos is None else self.executor(z, **demos)
        return VaeOutput(logits, actions, mu, log_sigma, z)


def kl_divergence(mu: Tensor, log_sigma: Tensor) -> Tensor:
    """KL(N(mu, sigma²) || N(0, I)) per dimension, averaged over batch and dimensions (HPRL's
    `latent_loss`: 0.5 * mean(mu² + sigma² - log sigma² - 1)), from log sigma for stability."""
    return 0.5 * torch.mean(mu * mu + torch.exp(2.0 * log_sigma) - 2.0 * log_sigma - 1.0)
