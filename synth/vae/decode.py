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
The fast path computes the decoder's step rearranged, on the rows not yet complete only (a
complete row can only take `<pad>`):

- The GRU input is the token's embedding joined with the constant context, so its input
  projection splits into a per-token table (embedding times the input weights, V rows) and a
  per-row term computed once per decode; the output MLP's first layer splits the same way. A
  step is one table lookup for both.
- One matmul per step takes the new hidden state to both the MLP term of this step and the
  hidden gates of the next one.
- torch's tanh is several times slower than its sigmoid on CPU, and tanh(a) = 2 sigmoid(2a) - 1:
  the weights that make the two tanh arguments are doubled (exact in floating point), the state
  is kept as g = (h + 1) / 2, so the GRU's update is one lerp of sigmoids, and the weights that
  read h or the MLP output are rewritten for (x + 1) / 2 (`_Folded`).
- Masking, the choice (argmax) and the mask step are one compiled call per token
  (`synth.vae.mask_rows`), on `BatchMasker`'s state kept as arrays.

The folded weights are cached per decoder and rebuilt when a parameter changes. The results
equal the plain path (`Decoder.step` and `BatchMasker` on every row, `stepwise=True`) up to
float rounding; `tests/synth/test_vae_decode.py` checks that both give the same programs,
token for token, on thousands of random latents.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import torch
from torch.nn import functional as F

from karel_lang.ast import Program
from karel_lang.errors import KarelValueError
from karel_lang.masks import BatchMasker
from karel_lang.vocab import ID_DTYPE, decode_batch
from synth.vae.mask_rows import MaskRows
from synth.vae.model import Decoder, ProgramVAE, masked_logits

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
    if model.training:  # eval() walks every submodule: a cost per macro step otherwise
        model.eval()
    with torch.inference_mode():
        if stepwise:
            complete = _decode_stepwise(model, z, ids, limit, sample, rng, temperature)
        else:
            complete = _decode_fast(model, z, ids, limit, sample, rng, temperature)
    if not complete:  # the masks guarantee completion within max_len
        raise RuntimeError(f"decoding left rows incomplete after {limit} tokens (a mask bug)")
    lengths = (ids != vocab.pad_id).sum(axis=1).astype(np.int64)
    return Decoded(ids, lengths, model)


def _decode_stepwise(
    model: ProgramVAE,
    z: torch.Tensor,
    ids: np.ndarray,
    limit: int,
    sample: bool,
    rng: np.random.Generator | None,
    temperature: float,
) -> bool:
    """The plain path: `Decoder.step` and `BatchMasker` on every row at every step."""
    vocab = model.vocab
    rows = z.shape[0]
    device = z.device
    decoder = model.decoder
    masker = BatchMasker.for_decoding(vocab, rows, limit)
    context = decoder.context(z)
    state = context.unsqueeze(0).contiguous()
    tokens = torch.full((rows,), int(ids[0, 0]) if rows else 0, dtype=torch.int64, device=device)
    for position in range(1, limit):
        if masker.complete.all():
            break
        logits, state = decoder.step(tokens, state, context)
        mask = masker.mask()
        full = masked_logits(logits, torch.from_numpy(mask).to(device))
        if sample:
            assert rng is not None
            chosen = _sample(full.cpu(), mask, rng, temperature)
        else:
            chosen = full.argmax(dim=-1).cpu().numpy()
        masker.step(chosen)
        ids[:, position] = chosen
        tokens = torch.from_numpy(chosen).to(device)
    return bool(masker.complete.all())


def _decode_fast(
    model: ProgramVAE,
    z: torch.Tensor,
    ids: np.ndarray,
    limit: int,
    sample: bool,
    rng: np.random.Generator | None,
    temperature: float,
) -> bool:
    """The folded step on the incomplete rows, masks and choice in one kernel per token."""
    vocab = model.vocab
    rows = z.shape[0]
    device = z.device
    masks = MaskRows(vocab, rows, limit, prefix=(int(ids[0, 0]),) if rows else ())
    steps = _FastSteps(_folded(model.decoder), z, int(ids[0, 0]) if rows else 0)
    active = np.flatnonzero(~masks.complete)
    steps.keep(active, len(active) < rows)
    for position in range(1, limit):
        if not len(active):
            break
        logits = steps.logits()
        if sample:
            assert rng is not None
            mask = masks.masks()
            full = _scatter(logits, active, rows, vocab.size)
            full = masked_logits(full, torch.from_numpy(mask).to(device))
            chosen = _sample(full.cpu(), mask, rng, temperature)[active]
            chosen, live = masks.step(None, chosen, active, ids, position)
        else:
            values = logits.cpu().numpy() if device.type != "cpu" else logits.numpy()
            chosen, live = masks.step(values, None, active, ids, position)
        if live.all():
            steps.advance(chosen)
            continue
        kept = np.flatnonzero(live)
        active = active[kept]
        steps.keep(kept, True)
        steps.advance(chosen[kept])
    return bool(masks.complete.all())


def _scatter(logits: torch.Tensor, active: np.ndarray, rows: int, size: int) -> torch.Tensor:
    """(rows, size) logits: `logits` on the active rows, 0 elsewhere (masked to `<pad>` later)."""
    full = logits.new_zeros((rows, size))
    full[torch.from_numpy(active)] = logits
    return full


@dataclass(frozen=True, slots=True, eq=False)
class _Folded:
    """The decoder's weights rearranged for `_FastSteps` (see the module docstring)."""

    token_table: torch.Tensor
    """(V, 4H): per token, its part of [the GRU's input gates | the output MLP's first layer]."""
    context_weight: torch.Tensor
    """(4H, H) and (4H,): the context's part of both, with their biases."""
    context_bias: torch.Tensor
    gate_weight: torch.Tensor
    """(3H, H) and (3H,): W_hh and b_hh, for the first step's hidden gates from h0."""
    gate_bias: torch.Tensor
    hidden_weight: torch.Tensor
    """(4H, H) and (4H,): from g = (h + 1) / 2, the next step's hidden gates and this step's
    MLP term: [W_hh ; W1h] doubled, and [b_hh | 0] minus the rows of [W_hh ; W1h] summed."""
    hidden_bias: torch.Tensor
    out_weight: torch.Tensor
    """(V, H) and (V,): the output layer over m = (tanh + 1) / 2: W2 doubled, b2 - W2's rows
    summed."""
    out_bias: torch.Tensor
    expand: torch.nn.Module  # Linear, or Identity without a compression layer
    hidden: int


_FOLDED: weakref.WeakKeyDictionary[torch.nn.Module, tuple[tuple[int, ...], _Folded]] = (
    weakref.WeakKeyDictionary()
)


def _folded(decoder: Decoder) -> _Folded:
    """The folded weights of `decoder`, rebuilt when any parameter changed since (training
    steps bump a tensor's version counter)."""
    parameters = list(decoder.parameters())
    stamp = tuple(p._version for p in parameters) + tuple(p.data_ptr() for p in parameters)
    cached = _FOLDED.get(decoder)
    if cached is not None and cached[0] == stamp:
        return cached[1]
    gru = decoder.gru
    first, second = decoder.output[0], decoder.output[2]
    assert isinstance(first, torch.nn.Linear) and isinstance(second, torch.nn.Linear)
    vocab = decoder.embedding.num_embeddings
    hidden = gru.hidden_size
    embedding = decoder.embedding.weight
    # The tanh arguments are made doubled (doubling weights and biases is exact in floating
    # point), so that the step can take sigmoid(2a) = (tanh(a) + 1) / 2 (see the docstring).
    twice = torch.ones(3 * hidden, 1, dtype=embedding.dtype, device=embedding.device)
    twice[2 * hidden :] = 2.0
    w_ih = gru.get_parameter("weight_ih_l0") * twice
    w_hh = gru.get_parameter("weight_hh_l0") * twice
    b_ih = gru.get_parameter("bias_ih_l0") * twice[:, 0]
    b_hh = gru.get_parameter("bias_hh_l0") * twice[:, 0]
    w1 = first.weight * 2.0
    token_table = torch.cat(
        [embedding @ w_ih[:, :vocab].t(), embedding @ w1[:, hidden : hidden + vocab].t()], dim=1
    )
    # The matrices are kept as nn.Linear stores them, (out, in): MKL's products of a few rows
    # by a transposed weight are faster than by a (in, out) one here.
    context_weight = torch.cat([w_ih[:, vocab:], w1[:, hidden + vocab :]])
    context_bias = torch.cat([b_ih, first.bias * 2.0])
    # The step keeps g = (h + 1) / 2, so h W^T + b = g (2W)^T + (b - W 1).
    from_h = torch.cat([w_hh, w1[:, :hidden]])
    hidden_weight = 2.0 * from_h
    hidden_bias = torch.cat([b_hh, torch.zeros_like(first.bias)]) - from_h.sum(dim=1)
    out_weight = 2.0 * second.weight
    out_bias = second.bias - second.weight.sum(dim=1)
    folded = _Folded(
        token_table.contiguous(), context_weight.contiguous(), context_bias,
        w_hh.contiguous(), b_hh, hidden_weight.contiguous(), hidden_bias,
        out_weight.contiguous(), out_bias, decoder.expand, hidden,
    )  # fmt: skip
    _FOLDED[decoder] = (stamp, folded)
    return folded


class _FastSteps:
    """The decoder step with its constant parts folded, on the rows still decoding.

    Per row it keeps g = (h + 1) / 2 of the hidden state h, the next step's hidden gates,
    the context terms and the current token; `keep` drops the rows that completed.
    """

    def __init__(self, folded: _Folded, z: torch.Tensor, def_id: int) -> None:
        self.folded = folded
        context = folded.expand(z)
        self.context = F.linear(context, folded.context_weight, folded.context_bias)
        self.state = context.add(1.0).mul_(0.5)
        self.gates = F.linear(context, folded.gate_weight, folded.gate_bias)
        self.tokens = torch.full((z.shape[0],), def_id, dtype=torch.int64, device=z.device)

    def keep(self, rows: np.ndarray, changed: bool) -> None:
        """Keep only `rows` (positions among the current rows) from now on."""
        if not changed:
            return
        index = torch.from_numpy(rows).to(self.context.device)
        self.context = self.context.index_select(0, index)
        self.state = self.state.index_select(0, index)
        self.gates = self.gates.index_select(0, index)
        self.tokens = self.tokens.index_select(0, index)

    def logits(self) -> torch.Tensor:
        """The current rows' logits; the state moves on to the next step."""
        folded = self.folded
        size = folded.hidden
        x = folded.token_table.index_select(0, self.tokens).add_(self.context)
        gates = self.gates
        reset_update = torch.sigmoid(x[:, : 2 * size].add_(gates[:, : 2 * size]))
        reset, update = reset_update[:, :size], reset_update[:, size:]
        # (n + 1) / 2 for n = tanh(i_n + r * h_n): sigmoid of the doubled argument.
        new = torch.sigmoid(torch.addcmul(x[:, 2 * size : 3 * size], reset, gates[:, 2 * size :]))
        state = torch.lerp(new, self.state, update)  # h' = (1 - z) n + z h, as (h' + 1) / 2
        out = F.linear(state, folded.hidden_weight, folded.hidden_bias)
        mlp = torch.sigmoid(out[:, 3 * size :].add_(x[:, 3 * size :]))
        self.state = state
        self.gates = out[:, : 3 * size]
        return F.linear(mlp, folded.out_weight, folded.out_bias)

    def advance(self, chosen: np.ndarray) -> None:
        """The tokens just chosen for the current rows become their next inputs."""
        self.tokens = torch.from_numpy(chosen).to(self.context.device)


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
