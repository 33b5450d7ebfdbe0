"""Which programs a latent space can produce: the embedding's own decode, or a fitted latent.

A latent search (CEM, HPRL's meta-policy) can only return programs that some latent decodes to.
When a search misses a program that is known to solve its task, this tells the two causes apart:
the program is outside the greedy decoder's image (the embedding's fault), or it is inside and
the search did not find it (the search's fault).

`latent_reach(model, programs)` answers it for each program in two steps:

1. **Own embedding**: the program's tokens through the encoder, the deterministic embedding
   (tanh(mu) for HPRL's squashed model, mu for LEAPS's), decoded greedily under the grammar
   masks, the path of `karel eval-vae`'s program reconstruction.
2. **Fitted latent**: starting from that embedding, Adam on the latent alone (the model frozen)
   minimises the decoder's teacher-forced, grammar-masked cross-entropy of the program's
   tokens; every `check_every` steps the latents are decoded greedily, and a program counts as
   reached at the first check whose decode is exactly its tokens. For a squashed model the
   optimised variable u gives the latent tanh(u), so every fitted latent lies in the box the
   meta-policy's squashed actions cover.

Fitting is a witness, not a proof: a program never reached in `steps` Adam steps may still be
the decode of some latent. All programs of one call are fitted together, each row its own
loss term, so the rows do not interact (Adam's update is per element).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from karel_lang.ast import Program
from karel_lang.errors import KarelValueError, VocabularyError
from karel_lang.masks import sequence_masks
from karel_lang.vocab import encode, encode_batch
from synth.vae.decode import decode_latents
from synth.vae.model import ProgramVAE, masked_logits

__all__ = ["Inexpressible", "Reach", "latent_reach", "why_inexpressible"]


@dataclass(frozen=True, slots=True)
class Reach:
    """How one program is reached.

    found_at: None if never reached; 0 if its own embedding decodes to it; otherwise the number
        of Adam steps after which the fitted latent first decoded to it.
    latent: the latent that decodes to it (the embedding, or the fitted latent), or None.
    decoded: the ids the last latent tried decodes to (the program itself when reached).
    loss: the teacher-forced cross-entropy per token at the end (nats; at the embedding when
        found_at is 0).
    """

    found_at: int | None
    latent: np.ndarray | None
    decoded: np.ndarray
    loss: float

    @property
    def reached(self) -> bool:
        return self.found_at is not None


@dataclass(frozen=True, slots=True)
class Inexpressible:
    """Why no latent can decode to a program: `kind` is "vocabulary" (a token the model's
    vocabulary lacks) or "length" (more tokens than its decoder's max_len)."""

    kind: str
    message: str


def why_inexpressible(model: ProgramVAE, program: Program | str) -> Inexpressible | None:
    """Why no latent of `model` can decode to `program` at all, or None if it is a candidate
    for `latent_reach`."""
    try:
        ids = encode(program, model.vocab)
    except VocabularyError as error:
        return Inexpressible("vocabulary", str(error).split(";")[0])
    if len(ids) > model.config.max_len:
        return Inexpressible(
            "length", f"{len(ids)} tokens, more than the decoder's {model.config.max_len}"
        )
    return None


def latent_reach(
    model: ProgramVAE,
    programs: Sequence[Program | str],
    *,
    steps: int = 400,
    lr: float = 0.05,
    check_every: int = 10,
) -> list[Reach]:
    """For each program, whether the greedy decoder produces it from its embedding or from a
    latent fitted in at most `steps` Adam steps (module docstring). Every program must be
    expressible (`why_inexpressible` is None); one that is not raises KarelValueError."""
    if steps < 0 or check_every < 1:
        raise KarelValueError(
            f"steps must be >= 0 and check_every >= 1, got {steps} and {check_every}"
        )
    if not programs:
        return []
    config = model.config
    vocab = model.vocab
    ids = encode_batch(list(programs), vocab)
    # Raises, naming the row, for a program longer than the decoder's max_len.
    masks = torch.as_tensor(sequence_masks(ids, vocab, config.max_len))
    tokens = torch.as_tensor(ids, dtype=torch.long)
    lengths = torch.as_tensor((ids != vocab.pad_id).sum(axis=1), dtype=torch.long)
    model.eval()
    trainable = [p for p in model.parameters() if p.requires_grad]
    for parameter in trainable:  # frozen while fitting, as the caller had them afterwards
        parameter.requires_grad_(False)
    try:
        return _fit(model, ids, masks, tokens, lengths, steps, lr, check_every)
    finally:
        for parameter in trainable:
            parameter.requires_grad_(True)


def _fit(
    model: ProgramVAE,
    ids: np.ndarray,
    masks: torch.Tensor,
    tokens: torch.Tensor,
    lengths: torch.Tensor,
    steps: int,
    lr: float,
    check_every: int,
) -> list[Reach]:
    """The two steps of `latent_reach` on encoded programs, the model frozen."""
    config = model.config
    vocab = model.vocab
    targets = tokens[:, 1:]
    real = targets != vocab.pad_id
    width = ids.shape[1]

    def latent_of(u: torch.Tensor) -> torch.Tensor:
        return torch.tanh(u) if config.squash else u

    def token_losses(u: torch.Tensor) -> torch.Tensor:
        """(B,) mean masked cross-entropy per real token of each row."""
        logits = masked_logits(model.decoder(latent_of(u), tokens[:, :-1]), masks[:, 1:])
        per_token = torch.nn.functional.cross_entropy(
            logits.transpose(1, 2), targets, reduction="none"
        )
        return (per_token * real).sum(dim=1) / real.sum(dim=1)

    def decode(u: torch.Tensor) -> np.ndarray:
        """(B, max_len + 1) greedy decodes of the latents of `u`, padded."""
        return decode_latents(model, latent_of(u).detach()).ids

    def matches(decoded: np.ndarray) -> np.ndarray:
        """(B,) whether each row's decode is exactly its program (decodes are never narrower
        than `ids`: both fit in max_len + 1 columns)."""
        same_length = (decoded != vocab.pad_id).sum(axis=1) == lengths.numpy()
        return same_length & (decoded[:, :width] == ids).all(axis=1)

    with torch.no_grad():
        mu, _ = model.encoder(tokens, lengths)
    u = mu.clone()
    found_at: list[int | None] = [None] * len(ids)
    found_latent: list[np.ndarray | None] = [None] * len(ids)
    last_decoded: list[np.ndarray] = [np.empty(0, dtype=ids.dtype)] * len(ids)
    final_loss = np.zeros(len(ids))

    def check(step: int) -> None:
        """Decode the current latents; note each pending row's decode, loss and success."""
        with torch.no_grad():
            decoded = decode(u)
            losses = token_losses(u).numpy()
            latents = latent_of(u).numpy()
        hits = matches(decoded)
        for row in range(len(ids)):
            if found_at[row] is not None:
                continue
            last_decoded[row] = decoded[row][decoded[row] != vocab.pad_id]
            final_loss[row] = float(losses[row])
            if hits[row]:
                found_at[row] = step
                found_latent[row] = latents[row].copy()

    check(0)
    u.requires_grad_(True)
    optimiser = torch.optim.Adam([u], lr=lr)
    step = 0
    while step < steps and any(found is None for found in found_at):
        optimiser.zero_grad()
        token_losses(u).sum().backward()
        optimiser.step()
        step += 1
        if step % check_every == 0 or step == steps:
            check(step)
    return [
        Reach(found_at[row], found_latent[row], last_decoded[row], float(final_loss[row]))
        for row in range(len(ids))
    ]
