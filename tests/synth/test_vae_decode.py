"""The fast decode (folded step, compiled masks) gives the plain path's programs token for token.

The plain path is `Decoder.step` and `BatchMasker` on every row at every step
(`decode_latents(..., stepwise=True)`); the fast one folds the weights, keeps (h + 1) / 2 as the
state and masks, chooses and steps in one kernel per token (`synth/vae/decode.py`). Planted bugs
in either part must make the comparison fail.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

import synth.vae.decode as decode_module
import synth.vae.mask_rows as mask_rows
from synth.latent_search import DEFAULT_MODEL_DIR, _load_model
from synth.vae.decode import decode_latents

pytestmark = pytest.mark.skipif(
    not (DEFAULT_MODEL_DIR / "model.pt").exists(), reason="the shipped VAE is not present"
)


def _latents(seed: int, rows: int, scale: float) -> np.ndarray:
    return np.tanh(np.random.default_rng(seed).normal(size=(rows, 64)) * scale).astype(np.float32)


@pytest.mark.parametrize("scale", [0.1, 0.3, 1.0, 3.0, 20.0])
def test_fast_greedy_decoding_equals_the_stepwise_path(scale):
    model = _load_model(None)
    torch.manual_seed(0)
    latents = _latents(1, 600, scale)
    fast = decode_latents(model, latents)
    plain = decode_latents(model, latents, stepwise=True)
    assert np.array_equal(fast.ids, plain.ids)
    assert np.array_equal(fast.lengths, plain.lengths)
    assert len(set(map(bytes, fast.ids))) > 20  # many different programs, not one


@pytest.mark.parametrize("rows", [1, 2, 7, 16, 64])
def test_every_batch_size_decodes_like_the_stepwise_path(rows):
    model = _load_model(None)
    for seed in range(4):
        latents = _latents(10 + seed, rows, 1.0)
        fast = decode_latents(model, latents)
        assert np.array_equal(fast.ids, decode_latents(model, latents, stepwise=True).ids)


def test_fast_sampled_decoding_draws_like_the_stepwise_path():
    model = _load_model(None)
    latents = _latents(2, 64, 1.0)
    fast = decode_latents(model, latents, sample=True, rng=np.random.default_rng(5))
    plain = decode_latents(model, latents, sample=True, rng=np.random.default_rng(5), stepwise=True)
    assert np.array_equal(fast.ids, plain.ids)


def test_short_length_budgets_still_complete():
    model = _load_model(None)
    latents = _latents(3, 32, 1.0)
    fast = decode_latents(model, latents, max_len=8)
    assert np.array_equal(fast.ids, decode_latents(model, latents, max_len=8, stepwise=True).ids)
    assert fast.lengths.max() <= 8


def test_the_folded_weights_follow_a_changed_model():
    """The folded weights are cached per decoder; changing a parameter rebuilds them."""
    model = _load_model(None)
    latents = _latents(4, 64, 1.0)
    before = decode_latents(model, latents).ids
    decoder = model.decoder
    original = decoder.output[2].bias.detach().clone()
    try:
        with torch.no_grad():
            decoder.output[2].bias.add_(torch.linspace(-3.0, 3.0, original.numel()))
        changed = decode_latents(model, latents)
        assert np.array_equal(changed.ids, decode_latents(model, latents, stepwise=True).ids)
        assert not np.array_equal(changed.ids, before)
    finally:
        with torch.no_grad():
            decoder.output[2].bias.copy_(original)
    assert np.array_equal(decode_latents(model, latents).ids, before)


def _caught(model, latents: np.ndarray, max_len: int | None = None) -> bool:
    """Whether the fast path (with a planted bug) fails or differs from the plain path."""
    try:
        fast = decode_latents(model, latents, max_len=max_len)
    except RuntimeError:
        return True
    plain = decode_latents(model, latents, max_len=max_len, stepwise=True)
    return not np.array_equal(fast.ids, plain.ids)


def test_a_folding_bug_is_caught(monkeypatch):
    """Planted: the hidden bias without its correction for the (h + 1) / 2 state."""
    model = _load_model(None)
    real = decode_module._folded

    def buggy(decoder):
        folded = real(decoder)
        size = folded.hidden
        plain_bias = torch.cat([folded.gate_bias, torch.zeros(size)])
        return dataclasses.replace(folded, hidden_bias=plain_bias)

    monkeypatch.setattr(decode_module, "_folded", buggy)
    assert _caught(model, _latents(5, 300, 1.0))


def test_a_subtle_weight_bug_is_caught(monkeypatch):
    """Planted: one token's row of the input-gate table off by 1e-3 (a wrong fold)."""
    model = _load_model(None)
    real = decode_module._folded

    def buggy(decoder):
        folded = real(decoder)
        table = folded.token_table.clone()
        table[model.vocab.id_of("move")] += 1e-3
        return dataclasses.replace(folded, token_table=table)

    monkeypatch.setattr(decode_module, "_folded", buggy)
    assert _caught(model, _latents(6, 600, 1.0))


def test_a_mask_off_by_one_is_caught(monkeypatch):
    """Planted: the compiled masks allow one token more than the length budget."""
    model = _load_model(None)
    real = mask_rows._step_rows

    def buggy(*args):
        budget = args[10]
        budget += 1
        try:
            return real(*args)
        finally:
            budget -= 1

    monkeypatch.setattr(mask_rows, "_step_rows", buggy)
    assert _caught(model, _latents(7, 300, 1.0), max_len=12)
