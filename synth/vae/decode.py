"""Batched decoding of latents into programs under the grammar's exact masks (SPEC §1.3, §5).

A whole population decodes in lockstep: each step runs the decoder GRU once over all rows,
masks the logits with `karel_lang.masks.BatchMasker` (tokens that cannot extend a row's prefix
to a complete program of at most `max_len` tokens get -FLT_MAX), and picks one token per row,
greedily (argmax) or by sampling. The first input is `DEF` (there is no start token), so at most
`max_len - 1` steps follow it. Because the masks are length-aware, every row is a complete,
valid program by then: a decode never runs out of length with a half-written program. A row
that completes early only gets `<pad>`, and the loop ends as soon as every row is complete.

Sampling draws its uniforms from a numpy Generator (not torch's RNG), so a strategy that decodes
with `self.rng` stays exactly resumable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from karel_lang.ast import Program
from karel_lang.errors import KarelValueError
from karel_lang.masks import BatchMasker
from karel_lang.vocab import ID_DTYPE, decode_batch
from synth.vae.model import ProgramVAE, masked_logits

__all__ = ["Decoded", "decode_latents"]


@dataclass(frozen=True, slots=True, eq=False)
class Decoded:
    """The programs a batch of latents decodes to."""

    ids: np.ndarray
    """int64 (B, max_len + 1): token ids from `DEF`, padded with `<pad>`."""
    lengths: np.ndarray
    """int64 (B,): tokens per program, `DEF` included."""
    model: ProgramVAE

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def programs(self) -> list[Program]:
        """The decoded programs as ASTs (always valid: the masks guarantee it)."""
        return decode_batch(self.ids, self.model.vocab)


def decode_latents(
    model: ProgramVAE,
    latents: torch.Tensor | np.ndarray,
    *,
    sample: bool = False,
    rng: np.random.Generator | None = None,
    temperature: float = 1.0,
    max_len: int | None = None,
) -> Decoded:
    """Decode `latents` (B, latent) into B programs in one batched pass per token.

    Args:
        model: the VAE (its decoder; put in eval mode here).
        latents: the embeddings fed to the decoder as they are (no tanh is applied).
        sample: draw each token from the masked softmax instead of taking the argmax.
        rng: the Generator sampling draws from (required with `sample=True`).
        temperature: divides the logits before the softmax when sampling.
        max_len: longest program in tokens, `DEF` included (default: the model's).
    """
    config = model.config
    vocab = model.vocab
    limit = config.max_len if max_len is None else int(max_len)
    device = next(model.parameters()).device
    z = torch.as_tensor(latents, dtype=torch.float32).to(device)
    if z.ndim != 2 or z.shape[1] != config.latent:
        raise KarelValueError(
            f"latents must be (B, {config.latent}) for this model, got {tuple(z.shape)}"
        )
    if sample and rng is None:
        raise KarelValueError("sampled decoding needs a numpy Generator: pass rng=")
    if not temperature > 0.0:
        raise KarelValueError(f"temperature must be > 0, got {temperature!r}")
    rows = z.shape[0]
    ids = np.full((rows, limit + 1), vocab.pad_id, dtype=ID_DTYPE)
    def_id = vocab.id_of("DEF")
    ids[:, 0] = def_id
    masker = BatchMasker.for_decoding(vocab, rows, limit)
    model.eval()
    with torch.no_grad():
        context = model.decoder.context(z)
        state = context.unsqueeze(0).contiguous()
        tokens = torch.full((rows,), def_id, dtype=torch.int64, device=device)
        for position in range(1, limit):
            if masker.complete.all():
                break
            logits, state = model.decoder.step(tokens, state, context)
            mask = masker.mask()
            logits = masked_logits(logits, torch.from_numpy(mask).to(device))
            if sample:
                assert rng is not None
                chosen = _sample(logits.cpu(), mask, rng, temperature)
            else:
                chosen = logits.argmax(dim=-1).cpu().numpy()
            masker.step(chosen)
            ids[:, position] = chosen
            tokens = torch.from_numpy(chosen).to(device)
    if not masker.complete.all():  # the masks guarantee completion within max_len
        raise RuntimeError(f"decoding left rows incomplete after {limit} tokens (a mask bug)")
    lengths = (ids != vocab.pad_id).sum(axis=1).astype(np.int64)
    return Decoded(ids, lengths, model)


def _sample(
    logits: torch.Tensor, mask: np.ndarray, rng: np.random.Generator, temperature: float
) -> np.ndarray:
    """One token per row from softmax(logits / temperature) restricted to `mask`."""
    scaled = logits.double().numpy() / temperature
    scaled = np.where(mask, scaled, -np.inf)
    scaled -= scaled.max(axis=1, keepdims=True)
    weights = np.exp(scaled)
    cumulative = np.cumsum(weights, axis=1)
    draws = rng.random(logits.shape[0]) * cumulative[:, -1]
    chosen = (cumulative <= draws[:, None]).sum(axis=1)
    # Rounding can only push a draw onto a zero-weight token at the end: step back to the last
    # allowed token then.
    last_allowed = mask.shape[1] - 1 - np.argmax(mask[:, ::-1], axis=1)
    chosen = np.minimum(chosen, last_allowed)
    bad = ~mask[np.arange(mask.shape[0]), chosen]
    if bad.any():
        chosen[bad] = last_allowed[bad]
    return chosen.astype(np.int64)
