"""`synth.vae.reach`: which programs the shipped models' greedy decoders produce, and from what."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from karel_lang.errors import KarelValueError
from karel_lang.vocab import encode
from synth.vae.checkpoint import load_model
from synth.vae.decode import decode_latents
from synth.vae.reach import latent_reach, why_inexpressible
from synth.vae.shipped import model_directory

torch.set_num_threads(1)

# A TopOff solver that the shipped 64-d model reconstructs from its own embedding.
RECONSTRUCTED = (
    "DEF run m( WHILE c( frontIsClear c) w( IF c( markersPresent c) i( putMarker i) move w) m)"
)
# A right-hand wall follower (run twice it scores 0.99 on hprl CleanHouse): its embedding
# decodes to another program (one `move` fewer), but a latent fitted in a few steps gives it.
WALL_FOLLOWER = (
    "DEF run m( WHILE c( frontIsClear c) w( move WHILE c( not c( rightIsClear c) c) w( "
    "pickMarker move w) turnRight w) m)"
)


@pytest.fixture(scope="module")
def model():
    return load_model(model_directory("hprl-64"))


def _decodes_to(model, latent: np.ndarray, program: str) -> bool:
    ids = decode_latents(model, latent[None, :]).ids[0]
    return np.array_equal(ids[ids != model.vocab.pad_id], encode(program, model.vocab))


def test_a_reconstructed_program_is_reached_by_its_embedding(model) -> None:
    (reach,) = latent_reach(model, [RECONSTRUCTED], steps=50)
    assert reach.found_at == 0 and reach.reached
    assert np.array_equal(reach.decoded, encode(RECONSTRUCTED, model.vocab))
    ids = torch.as_tensor(encode(RECONSTRUCTED, model.vocab)[None, :], dtype=torch.long)
    with torch.no_grad():
        embedding = model.embed(ids, torch.tensor([ids.shape[1]])).numpy()[0]
    assert np.allclose(reach.latent, embedding, atol=1e-6)
    assert _decodes_to(model, reach.latent, RECONSTRUCTED)


def test_a_program_its_embedding_misses_is_reached_by_a_fitted_latent(model) -> None:
    without = latent_reach(model, [WALL_FOLLOWER], steps=0)
    assert without[0].found_at is None and without[0].latent is None
    assert not np.array_equal(without[0].decoded, encode(WALL_FOLLOWER, model.vocab))
    (fitted,) = latent_reach(model, [WALL_FOLLOWER], steps=200, check_every=5)
    assert fitted.found_at is not None and 0 < fitted.found_at <= 200
    assert fitted.found_at % 5 == 0
    # The fitted latent is in the squashed box the meta-policy's actions cover, and decodes to
    # the program; its likelihood is far better than the embedding's.
    assert np.all(np.abs(fitted.latent) < 1.0)
    assert _decodes_to(model, fitted.latent, WALL_FOLLOWER)
    assert fitted.loss < without[0].loss


def test_programs_fitted_together_each_keep_their_own_answer(model) -> None:
    both = latent_reach(model, [RECONSTRUCTED, WALL_FOLLOWER], steps=200, check_every=5)
    assert both[0].found_at == 0 and both[1].found_at is not None
    assert _decodes_to(model, both[1].latent, WALL_FOLLOWER)


def test_without_squashing_the_latent_is_the_encoder_mean_itself() -> None:
    leaps = load_model(model_directory("leaps-256"))
    assert not leaps.config.squash
    program = "DEF run m( move turnLeft move m)"
    (reach,) = latent_reach(leaps, [program], steps=20)
    assert reach.found_at == 0
    ids = torch.as_tensor(encode(program, leaps.vocab)[None, :], dtype=torch.long)
    with torch.no_grad():
        mu, _ = leaps.encoder(ids, torch.tensor([ids.shape[1]]))
    assert np.allclose(reach.latent, mu.numpy()[0], atol=1e-6)
    assert _decodes_to(leaps, reach.latent, program)


def test_inexpressible_programs_are_named_with_the_reason(model) -> None:
    assert why_inexpressible(model, RECONSTRUCTED) is None
    vocabulary = why_inexpressible(model, "DEF run m( REPEAT R=7 r( move r) m)")
    assert vocabulary is not None and vocabulary.kind == "vocabulary"
    assert "R=7" in vocabulary.message
    long_program = "DEF run m( " + "move " * 60 + "m)"
    length = why_inexpressible(model, long_program)
    assert length is not None and length.kind == "length"
    assert "more than the decoder's 40" in length.message
    with pytest.raises(KarelValueError):
        latent_reach(model, [long_program])
    with pytest.raises(KarelValueError, match="steps"):
        latent_reach(model, [RECONSTRUCTED], steps=-1)
    assert latent_reach(model, []) == []
