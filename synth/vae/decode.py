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

Speed (HPRL's meta-policy decodes one batch per macro step, so the per-token cost matters).
`_FastSteps` computes exactly the decoder's step, rearranged: the GRU input is the token's
embedding joined with the constant context, so its input projection splits into a per-token
table (embedding times the input weights, V rows) and a per-row term computed once per decode;
the output MLP's first layer splits the same way. A step is then one hidden-to-hidden matmul, one
hidden-to-MLP matmul and table lookups, written out as the GRU cell's equations, and it runs
only on the rows not yet complete (a complete row can only take `<pad>`). The results equal the
plain `Decoder.step` path up to float rounding; `tests/synth/test_vae_decode.py` checks that
both give the same programs.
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
    stepwise: bool = False,
) -> Decoded:
    """Decode `latents` (B, latent) into B programs in one batched pass per token.

    Args:
        model: the VAE (its decoder; put in eval mode here).
        latents: the embeddings fed to the decoder as they are (no tanh is applied).
        sample: draw each token from the masked softmax instead of taking the argmax.
        rng: the Generator sampling draws from (required with `sample=True`).
        temperature: divides the logits before the softmax when sampling.
        max_len: longest program in tokens, `DEF` included (default: the model's).
        stepwise: run `Decoder.step` on every row at every step (the plain path the fast one
            is tested against) instead of the rearranged step on the incomplete rows.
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
        steps: _Steps = _PlainSteps(model, z, def_id) if stepwise else _FastSteps(model, z, def_id)
        for position in range(1, limit):
            complete = masker.complete
            if complete.all():
                break
            active = None if stepwise else np.flatnonzero(~complete)
            logits = steps.logits(active)
            mask = masker.mask()
            if sample:
                assert rng is not None
                full = logits if active is None else _scatter(logits, active, rows, vocab.size)
                full = masked_logits(full, torch.from_numpy(mask).to(device))
                chosen = _sample(full.cpu(), mask, rng, temperature)
            elif active is None:
                mask_t = torch.from_numpy(mask).to(device)
                chosen = masked_logits(logits, mask_t).argmax(dim=-1).cpu().numpy()
            else:
                mask_t = torch.from_numpy(mask[active]).to(device)
                chosen = np.full(rows, vocab.pad_id, dtype=np.int64)
                chosen[active] = masked_logits(logits, mask_t).argmax(dim=-1).cpu().numpy()
            masker.step(chosen)
            ids[:, position] = chosen
            steps.advance(chosen, active)
    if not masker.complete.all():  # the masks guarantee completion within max_len
        raise RuntimeError(f"decoding left rows incomplete after {limit} tokens (a mask bug)")
    lengths = (ids != vocab.pad_id).sum(axis=1).astype(np.int64)
    return Decoded(ids, lengths, model)


def _scatter(logits: torch.Tensor, active: np.ndarray, rows: int, size: int) -> torch.Tensor:
    """(rows, size) logits: `logits` on the active rows, 0 elsewhere (masked to `<pad>` later)."""
    full = logits.new_zeros((rows, size))
    full[torch.from_numpy(active)] = logits
    return full


class _Steps:
    """One decoder's per-token work: logits of the current tokens, then advance the state."""

    def logits(self, active: np.ndarray | None) -> torch.Tensor:
        raise NotImplementedError

    def advance(self, chosen: np.ndarray, active: np.ndarray | None) -> None:
        raise NotImplementedError


class _PlainSteps(_Steps):
    """`Decoder.step` on every row: the path the rearranged one is checked against."""

    def __init__(self, model: ProgramVAE, z: torch.Tensor, def_id: int) -> None:
        self.decoder = model.decoder
        self.device = z.device
        self.context = self.decoder.context(z)
        self.state = self.context.unsqueeze(0).contiguous()
        self.tokens = torch.full((z.shape[0],), def_id, dtype=torch.int64, device=z.device)
        self.pending: torch.Tensor | None = None

    def logits(self, active: np.ndarray | None) -> torch.Tensor:
        logits, self.pending = self.decoder.step(self.tokens, self.state, self.context)
        return logits

    def advance(self, chosen: np.ndarray, active: np.ndarray | None) -> None:
        assert self.pending is not None
        self.state = self.pending
        self.tokens = torch.from_numpy(chosen).to(self.device)


class _FastSteps(_Steps):
    """The decoder step with its constant parts folded (see the module docstring).

    With x = [e(token), c] and W_ih = [A | B], the GRU's input gates are (e W A^T)[token] +
    (c B^T + b_ih): a (V, 3H) table plus a per-row (B, 3H) term. The output MLP's first layer
    over [h, e(token), c] splits into h W1h^T + (e W1e^T)[token] + (c W1c^T + b1). The hidden
    state is kept only for rows still decoding; `advance` drops the rows that just completed.
    """

    def __init__(self, model: ProgramVAE, z: torch.Tensor, def_id: int) -> None:
        decoder = model.decoder
        gru = decoder.gru
        first, _, second = decoder.output
        vocab = decoder.embedding.num_embeddings
        hidden = gru.hidden_size
        embedding = decoder.embedding.weight
        context = decoder.context(z)
        w_ih = gru.weight_ih_l0
        self.gate_table = embedding @ w_ih[:, :vocab].t()
        self.gate_context = torch.addmm(gru.bias_ih_l0, context, w_ih[:, vocab:].t())
        self.w_hh_t = gru.weight_hh_l0.t().contiguous()
        self.b_hh = gru.bias_hh_l0
        w1 = first.weight
        self.mlp_hidden_t = w1[:, :hidden].t().contiguous()
        self.mlp_table = embedding @ w1[:, hidden : hidden + vocab].t()
        self.mlp_context = torch.addmm(first.bias, context, w1[:, hidden + vocab :].t())
        self.w2_t = second.weight.t().contiguous()
        self.b2 = second.bias
        self.hidden = hidden
        # Per live row: its index among all rows, hidden state, current token.
        self.rows = np.arange(z.shape[0])
        self.state = context.contiguous()
        self.tokens = torch.full((z.shape[0],), def_id, dtype=torch.int64, device=z.device)
        self.device = z.device
        self.pending: torch.Tensor | None = None

    def logits(self, active: np.ndarray | None) -> torch.Tensor:
        assert active is not None
        if len(active) != len(self.rows):  # some rows completed at the last step: drop them
            keep = torch.from_numpy(np.searchsorted(self.rows, active)).to(self.device)
            self.state = self.state.index_select(0, keep)
            self.tokens = self.tokens.index_select(0, keep)
            self.rows = active
        keep_rows = torch.from_numpy(self.rows).to(self.device)
        h = self.state
        size = self.hidden
        gates_in = self.gate_table.index_select(0, self.tokens).add_(
            self.gate_context.index_select(0, keep_rows)
        )
        gates_h = torch.addmm(self.b_hh, h, self.w_hh_t)
        reset_update = torch.sigmoid(gates_in[:, : 2 * size] + gates_h[:, : 2 * size])
        reset, update = reset_update[:, :size], reset_update[:, size:]
        new = torch.tanh(gates_in[:, 2 * size :] + reset * gates_h[:, 2 * size :])
        h = new + update * (h - new)  # (1 - z) * n + z * h
        self.pending = h
        mlp = self.mlp_table.index_select(0, self.tokens).add_(
            self.mlp_context.index_select(0, keep_rows)
        )
        mlp = torch.tanh(torch.addmm(mlp, h, self.mlp_hidden_t))
        return torch.addmm(self.b2, mlp, self.w2_t)

    def advance(self, chosen: np.ndarray, active: np.ndarray | None) -> None:
        assert self.pending is not None and active is not None
        self.state = self.pending
        self.tokens = torch.from_numpy(chosen[self.rows]).to(self.device)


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
