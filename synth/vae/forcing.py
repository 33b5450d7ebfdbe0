"""The teacher-forced training pass of the VAE, rearranged for speed (same values as `model.py`).

`ProgramVAE.forward` is the readable pass: `nn.GRU` over packed or padded sequences and the
output layers over every padded position. This module computes exactly the same quantities
from the same parameters (so checkpoints, decoding and everything else are unchanged), with
less work:

- **Only real positions.** Rows are sorted by length once (longest first), so at step t the
  rows still running are a prefix of the batch; the decoder and the executor run only their
  real steps (the reference decoder runs every row to the longest program of the batch), and
  their output layers see only the positions the loss reads. Results come back as flat
  "packed" arrays: position (row, t) for t < length, time-major, longest row first, the order
  of `torch.nn.utils.rnn.pack_padded_sequence`.
- **Constant parts folded.** An input that is a token's embedding joined with a per-row
  constant (the decoder's context, the executor's latent) goes through the first linear layer
  as a (V, 3H) table lookup plus a per-row term, computed once per batch; the encoder's
  Embedding followed by the GRU's input weights is one table.
- **One GRU function.** `packed_gru` runs a GRU over precomputed input gates with a
  hand-written backward pass (`_PackedGRU`): per step one matrix product and a few fused
  elementwise operations, and the weight gradients of all steps as one matrix product at the
  end, instead of autograd recording a dozen small operations per step.
- **The executor's CNN** reads the states in channels-last memory order, which oneDNN's
  convolutions run faster on CPU; the flattened features are reordered to (C, H, W) before the
  linear layer, so the weights mean what they mean in `Executor.state_encoder`.

Everything is differentiable by autograd (`_PackedGRU` supplies its own backward), on any
device. `tests/synth/test_vae_forcing.py` checks that the losses and every gradient equal the
reference pass's, and that the loss equals a per-program computation.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor, nn

from synth.vae.model import Decoder, Encoder, Executor, ProgramVAE, masked_logits

__all__ = [
    "Packing",
    "TeacherForced",
    "packed_gru",
    "packing",
    "teacher_forced",
]


class Packing(NamedTuple):
    """How B sequences of given lengths are laid out as one packed array (see the docstring)."""

    order: Tensor
    """int64 (B,): the rows, longest first (stable); packed row i at step t is order[i]."""
    inverse: Tensor
    """int64 (B,): where each original row went in `order`."""
    sizes: list[int]
    """Rows still running at each step (non-increasing)."""
    rows: Tensor
    """int64 (N,): the original row of each packed position."""
    steps: Tensor
    """int64 (N,): the step of each packed position."""
    last: Tensor
    """int64 (B,): the packed position of each sorted row's last step."""


def packing(lengths: Tensor | np.ndarray, device: torch.device | str = "cpu") -> Packing:
    """The packed layout of sequences of `lengths` (each at least 1), index tensors on
    `device`."""
    length = np.asarray(lengths.cpu() if isinstance(lengths, Tensor) else lengths, np.int64)
    if length.ndim != 1 or length.size == 0 or length.min() < 1:
        raise ValueError(f"packing needs a non-empty 1-d array of lengths >= 1, got {length}")
    order = np.argsort(-length, kind="stable")
    inverse = np.empty_like(order)
    inverse[order] = np.arange(order.size)
    ordered = length[order]
    width = int(ordered[0])
    # Time-major positions (t, i) with t < length of sorted row i: nonzero of the transposed
    # mask lists them step by step, rows in sorted order within a step.
    steps, sorted_rows = np.nonzero(np.arange(width)[:, None] < ordered[None, :])
    sizes = np.bincount(steps, minlength=width)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    last = starts[ordered - 1] + np.arange(order.size)

    def tensor(values: np.ndarray) -> Tensor:
        return torch.from_numpy(np.ascontiguousarray(values, dtype=np.int64)).to(device)

    return Packing(
        tensor(order), tensor(inverse), sizes.tolist(), tensor(order[sorted_rows]),
        tensor(steps), tensor(last),
    )  # fmt: skip


class _PackedGRU(torch.autograd.Function):
    """A one-layer GRU (PyTorch's equations and gate order r, z, n) over packed input gates.

    r = s(gi_r + W_hr h + b_hr), z = s(gi_z + W_hz h + b_hz),
    n = tanh(gi_n + r (W_hn h + b_hn)), h' = n + z (h - n),
    where gi = (W_ih x + b_ih) is given packed, plus an optional per-row term (the part of
    W_ih x that is constant along a row, added at each of the row's steps).
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any,
        gates_in: Tensor,
        row_gates: Tensor | None,
        h0: Tensor,
        w_hh: Tensor,
        b_hh: Tensor,
        sizes: list[int],
    ) -> Tensor:
        size = h0.shape[1]
        total = gates_in.shape[0]
        outputs = gates_in.new_empty(total, size)
        reset_update = gates_in.new_empty(total, 2 * size)
        new = gates_in.new_empty(total, size)
        gates_h = gates_in.new_empty(total, 3 * size)  # W_hh h + b_hh (the n part is kept)
        w_hh_t = w_hh.t()
        h = h0
        start = 0
        for rows in sizes:
            end = start + rows
            h = h[:rows]
            gh = torch.addmm(b_hh, h, w_hh_t, out=gates_h[start:end])
            step_in = gates_in[start:end]
            if row_gates is not None:
                step_in = step_in + row_gates[:rows]
            ru = torch.add(step_in[:, : 2 * size], gh[:, : 2 * size], out=reset_update[start:end])
            ru.sigmoid_()
            n = torch.addcmul(
                step_in[:, 2 * size :], ru[:, :size], gh[:, 2 * size :], out=new[start:end]
            )
            n.tanh_()
            h = torch.lerp(n, h, ru[:, size:], out=outputs[start:end])
            start = end
        ctx.save_for_backward(h0, w_hh, outputs, reset_update, new, gates_h)
        ctx.sizes = sizes
        ctx.has_row_gates = row_gates is not None
        return outputs

    @staticmethod
    def backward(ctx: Any, grad_outputs: Tensor) -> tuple[Tensor | None, ...]:  # type: ignore[override]
        h0, w_hh, outputs, reset_update, new, gates_h = ctx.saved_tensors
        sizes: list[int] = ctx.sizes
        size = h0.shape[1]
        total = outputs.shape[0]
        # d(gi) per position; d(W_hh h + b_hh) equals it but for the n part, d(gi_n) * r.
        grad_in = outputs.new_empty(total, 3 * size)
        grad_hn = outputs.new_empty(total, size)
        grad_h = h0.new_zeros(h0.shape)
        grad_rows = h0.new_zeros(h0.shape[0], 3 * size) if ctx.has_row_gates else None
        ends = np.cumsum(sizes).tolist()
        starts = [end - rows for end, rows in zip(ends, sizes, strict=True)]
        for step in range(len(sizes) - 1, -1, -1):
            rows, start, end = sizes[step], starts[step], ends[step]
            h = outputs[starts[step - 1] : starts[step - 1] + rows] if step else h0[:rows]
            dh = grad_outputs[start:end] + grad_h[:rows]
            r = reset_update[start:end, :size]
            z = reset_update[start:end, size:]
            n = new[start:end]
            # h' = n + z (h - n): d n = dh (1 - z), d z = dh (h - n), d h (direct) = dh z.
            dn = grad_in[start:end, 2 * size :]
            torch.mul(dh, 1 - z, out=dn)
            dn.mul_(1 - n * n)
            dr = grad_in[start:end, :size]
            torch.mul(dn, gates_h[start:end, 2 * size :], out=dr)
            dr.mul_(r * (1 - r))
            dz = grad_in[start:end, size : 2 * size]
            torch.mul(dh, h - n, out=dz)
            dz.mul_(z * (1 - z))
            dhn = torch.mul(dn, r, out=grad_hn[start:end])
            back = torch.addmm(dh * z, grad_in[start:end, : 2 * size], w_hh[: 2 * size])
            grad_h[:rows] = back.addmm_(dhn, w_hh[2 * size :])
            if grad_rows is not None:
                grad_rows[:rows] += grad_in[start:end]
        grad_w = grad_b = None
        if ctx.needs_input_grad[3] or ctx.needs_input_grad[4]:
            grad_gh = torch.cat([grad_in[:, : 2 * size], grad_hn], dim=1)
            previous = [h0[: sizes[0]]]
            for step in range(1, len(sizes)):
                previous.append(outputs[starts[step - 1] : starts[step - 1] + sizes[step]])
            grad_w = grad_gh.t() @ torch.cat(previous)
            grad_b = grad_gh.sum(0)
        return grad_in, grad_rows, grad_h, grad_w, grad_b, None


def packed_gru(
    gates_in: Tensor,
    h0: Tensor,
    weight_hh: Tensor,
    bias_hh: Tensor,
    sizes: list[int],
    row_gates: Tensor | None = None,
) -> Tensor:
    """The GRU's outputs (N, H) at every packed position.

    `gates_in` (N, 3H) are W_ih x + b_ih at the packed positions, `h0` (B, H) the initial
    states of the sorted rows, `sizes` the rows running at each step (`Packing.sizes`), and
    `row_gates` (B, 3H), if given, a term of the sorted rows added to their input gates at
    every step.
    """
    if gates_in.shape[0] != sum(sizes) or h0.shape[0] != sizes[0]:
        raise ValueError("gates_in must hold sum(sizes) rows and h0 sizes[0] rows")
    if row_gates is not None and row_gates.shape != (h0.shape[0], gates_in.shape[1]):
        raise ValueError("row_gates must be (B, 3H) for the B rows of h0")
    result: Tensor = _PackedGRU.apply(gates_in, row_gates, h0, weight_hh, bias_hh, sizes)
    return result


# -- the three parts ------------------------------------------------------------------------


class _Gru(NamedTuple):
    """One `nn.GRU` layer's parameters, typed."""

    w_ih: Tensor
    w_hh: Tensor
    b_ih: Tensor
    b_hh: Tensor
    hidden: int


def _gru(gru: nn.GRU) -> _Gru:
    if gru.num_layers != 1 or gru.bidirectional or not gru.bias:
        raise ValueError("the folded pass handles one-layer, one-way GRUs with biases")
    names = ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0")
    w_ih, w_hh, b_ih, b_hh = (getattr(gru, name) for name in names)
    assert all(isinstance(t, Tensor) for t in (w_ih, w_hh, b_ih, b_hh))
    return _Gru(w_ih, w_hh, b_ih, b_hh, gru.hidden_size)


def _linear(layer: nn.Module) -> tuple[Tensor, Tensor]:
    """(weight, bias) of a Linear layer."""
    assert isinstance(layer, nn.Linear) and layer.bias is not None
    return layer.weight, layer.bias


def encode(encoder: Encoder, tokens: Tensor, pack: Packing) -> tuple[Tensor, Tensor]:
    """(mu, log sigma) of `Encoder.forward`, rows in the batch's order."""
    gru = _gru(encoder.gru)
    table = torch.addmm(gru.b_ih, encoder.embedding.weight, gru.w_ih.t())
    ids = tokens[pack.rows, pack.steps]
    h0 = table.new_zeros(len(pack.order), gru.hidden)
    outputs = packed_gru(table[ids], h0, gru.w_hh, gru.b_hh, pack.sizes)
    final = outputs[pack.last][pack.inverse]
    compressed = encoder.compress(final)
    return encoder.mu(compressed), encoder.log_sigma(compressed)


def decoder_logits(decoder: Decoder, z: Tensor, tokens: Tensor, pack: Packing) -> Tensor:
    """`Decoder.forward`'s logits at the packed positions (N, V), unmasked.

    Row b runs `lengths[b]` steps (its tokens from `DEF`, each predicting the next, the last
    one predicting `<pad>`), the positions the reference's loss reads.
    """
    gru = _gru(decoder.gru)
    vocab = decoder.embedding.num_embeddings
    hidden = gru.hidden
    embedding = decoder.embedding.weight
    context = decoder.context(z)  # (B, hidden), batch order
    gate_table = embedding @ gru.w_ih[:, :vocab].t()
    gate_context = torch.addmm(gru.b_ih, context, gru.w_ih[:, vocab:].t())
    ids = tokens[pack.rows, pack.steps]
    h0 = context[pack.order]
    outputs = packed_gru(
        gate_table[ids], h0, gru.w_hh, gru.b_hh, pack.sizes, gate_context[pack.order]
    )
    first, activation, second = decoder.output
    w1, b1 = _linear(first)
    mlp_table = embedding @ w1[:, hidden : hidden + vocab].t()
    mlp_context = torch.addmm(b1, context, w1[:, hidden + vocab :].t())
    pre = torch.addmm(mlp_table[ids] + mlp_context[pack.rows], outputs, w1[:, :hidden].t())
    logits: Tensor = second(activation(pre))
    return logits


def _channels_last_features(executor: Executor, states: Tensor) -> Tensor:
    """`Executor.state_encoder(states)`, the convolutions in channels-last order."""
    conv1, relu1, conv2, relu2, _, linear, relu3 = executor.state_encoder
    x = states.contiguous(memory_format=torch.channels_last)
    x = relu2(conv2(relu1(conv1(x))))
    features = x.contiguous().flatten(1)  # (K, C * H * W) in the reference's order
    out: Tensor = relu3(linear(features))
    return out


def executor_logits(
    executor: Executor, z: Tensor, demos: dict[str, Tensor], pack: Packing
) -> Tensor:
    """`Executor.forward`'s logits at the packed steps of the demonstrations (K, 6).

    `pack` is the packing of `demos["steps"]`; `demos["state_slot"]` (demo * width + step)
    places each state; states already in packed order (as `DemoSet.batch` makes them) are read
    without a gather.
    """
    gru = _gru(executor.gru)
    latent = z.shape[1]
    hidden = gru.hidden
    features = _channels_last_features(executor, demos["states"])
    if demos.get("state_index") is not None:  # the CNN saw each distinct state once
        features = features[demos["state_index"]]
    width = demos["previous"].shape[1]
    slots = pack.rows * width + pack.steps
    if not torch.equal(demos["state_slot"], slots):  # states in another order than packed
        where = torch.empty(len(pack.order) * width, dtype=torch.int64, device=slots.device)
        where[demos["state_slot"]] = torch.arange(slots.shape[0], device=slots.device)
        features = features[where[slots]]
    demo_latent = z[demos["demo_program"]]  # (M, latent)
    w_ih = gru.w_ih
    gate_latent = torch.addmm(gru.b_ih, demo_latent, w_ih[:, :latent].t())
    action_table = executor.action_embedding.weight @ w_ih[:, latent + hidden :].t()
    previous = demos["previous"][pack.rows, pack.steps]
    gates_in = torch.addmm(action_table[previous], features, w_ih[:, latent : latent + hidden].t())
    h0 = executor.project(demo_latent)[pack.order]
    outputs = packed_gru(gates_in, h0, gru.w_hh, gru.b_hh, pack.sizes, gate_latent[pack.order])
    logits: Tensor = executor.output(outputs)
    return logits


# -- the whole pass ---------------------------------------------------------------------------


class TeacherForced(NamedTuple):
    """What `teacher_forced` returns: logits and targets at the real positions only."""

    token_logits: Tensor
    """(N, V) masked logits of every target token (N = sum of the program lengths)."""
    token_targets: Tensor
    """(N,) the target token ids."""
    action_logits: Tensor | None
    """(K, 6) executor logits of every demonstration step (K = all states), or None."""
    action_targets: Tensor | None
    """(K,) each step's action (stop at a demonstration's last state), or None."""
    mu: Tensor
    log_sigma: Tensor
    z: Tensor


def teacher_forced(
    model: ProgramVAE,
    tokens: Tensor,
    lengths: Tensor,
    token_masks: Tensor,
    token_targets: Tensor,
    demos: dict[str, Tensor] | None = None,
    action_targets: Tensor | None = None,
    generator: torch.Generator | None = None,
    *,
    noise: Tensor | None = None,
) -> TeacherForced:
    """`ProgramVAE.forward` (same arguments, plus the batch's targets) computed over the real
    positions only; eps is drawn exactly as there, so the same generator gives the same z
    (`noise`, when given, is eps itself: `ProgramVAE.sample_latent`)."""
    device = tokens.device
    pack = packing(lengths, device)
    mu, log_sigma = encode(model.encoder, tokens, pack)
    z = model.sample_latent(mu, log_sigma, generator, noise=noise)
    logits = decoder_logits(model.decoder, z, tokens, pack)
    logits = masked_logits(logits, token_masks[pack.rows, pack.steps])
    targets = token_targets[pack.rows, pack.steps]
    actions = action_goal = None
    if demos is not None:
        if action_targets is None:
            raise ValueError("the executor's targets are needed with its demonstrations")
        demo_pack = packing(demos["steps"], device)
        actions = executor_logits(model.executor, z, demos, demo_pack)
        action_goal = action_targets[demo_pack.rows, demo_pack.steps]
    return TeacherForced(logits, targets, actions, action_goal, mu, log_sigma, z)
