"""The rearranged decoder step gives the programs of the plain `Decoder.step` path."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from synth.latent_search import DEFAULT_MODEL_DIR, _load_model
from synth.vae.decode import decode_latents

pytestmark = pytest.mark.skipif(
    not (DEFAULT_MODEL_DIR / "model.pt").exists(), reason="the shipped VAE is not present"
)


@pytest.mark.parametrize("scale", [0.2, 1.0, 3.0])
def test_fast_greedy_decoding_equals_the_stepwise_path(scale):
    model = _load_model(None)
    torch.manual_seed(0)
    latents = np.tanh(np.random.default_rng(1).normal(size=(300, 64)) * scale)
    fast = decode_latents(model, latents.astype(np.float32))
    plain = decode_latents(model, latents.astype(np.float32), stepwise=True)
    assert np.array_equal(fast.ids, plain.ids)
    assert np.array_equal(fast.lengths, plain.lengths)
    assert len(set(map(bytes, fast.ids))) > 50  # many different programs, not one


def test_fast_sampled_decoding_draws_like_the_stepwise_path():
    model = _load_model(None)
    latents = np.tanh(np.random.default_rng(2).normal(size=(64, 64))).astype(np.float32)
    fast = decode_latents(model, latents, sample=True, rng=np.random.default_rng(5))
    plain = decode_latents(model, latents, sample=True, rng=np.random.default_rng(5), stepwise=True)
    assert np.array_equal(fast.ids, plain.ids)


def test_short_length_budgets_still_complete():
    model = _load_model(None)
    latents = np.tanh(np.random.default_rng(3).normal(size=(32, 64))).astype(np.float32)
    fast = decode_latents(model, latents, max_len=8)
    assert np.array_equal(fast.ids, decode_latents(model, latents, max_len=8, stepwise=True).ids)
    assert fast.lengths.max() <= 8
