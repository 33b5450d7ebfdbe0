"""What turns a batch of latent actions into sub-programs.

The meta environment only needs `decode(latents) -> list[Program | None]`, one entry per row,
None for a sub-program that does not parse or has 4 tokens or fewer (HPRL's invalid-program
rule). The VAE decoder never returns None: its grammar masks make every decode a valid program
of at least 5 tokens (the grammar has no empty body, so `DEF run m( m)` cannot be decoded).
Tests plug in stub decoders with known programs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np

from karel_lang.ast import Program
from karel_lang.vocab import decode as decode_ids

__all__ = ["MIN_VALID_TOKENS", "SubProgramDecoder", "VaeDecoder"]

MIN_VALID_TOKENS = 5
"""HPRL's code runs a sub-program only when it has more than 4 tokens (`DEF` included)."""


class SubProgramDecoder(Protocol):
    """Latents (B, latent) in [-1, 1] -> one sub-program per row (None: invalid)."""

    latent: int

    def decode(self, latents: np.ndarray) -> list[Program | None]: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class VaeDecoder:
    """The program VAE's batched, masked decoder (`synth.vae.decode.decode_latents`).

    Greedy by default (what HPRL's code does whatever its flags say); `sample=True` draws each
    token from the masked softmax with the decoder's own seeded generator. Decoded token rows
    are turned into ASTs once: a cache keyed by the token ids serves repeats.

    Args:
        model: a model directory (None: the shipped `hprl-64`).
        max_len: longest sub-program in tokens, `DEF` included (HPRL: 40).
        sample: sampled instead of greedy decoding.
        seed: the sampling generator's seed.
    """

    def __init__(
        self, model: str | Path | None = None, *, max_len: int = 40, sample: bool = False,
        seed: int = 0,
    ) -> None:  # fmt: skip
        import torch

        from synth.latent_search import _load_model

        torch.set_num_threads(1)
        self.model = _load_model(None if model is None else str(model))
        self.latent = int(self.model.config.latent)
        self.max_len = int(max_len)
        self.sample = bool(sample)
        self.rng = np.random.default_rng(seed)
        self._programs: dict[bytes, Program] = {}

    def decode(self, latents: np.ndarray) -> list[Program | None]:
        from synth.vae.decode import decode_latents

        decoded = decode_latents(
            self.model, np.asarray(latents, dtype=np.float32), sample=self.sample,
            rng=self.rng if self.sample else None, max_len=self.max_len,
        )  # fmt: skip
        vocab = self.model.vocab
        out: list[Program | None] = []
        for row, length in zip(decoded.ids, decoded.lengths, strict=True):
            key = row[:length].tobytes()
            program = self._programs.get(key)
            if program is None:
                program = decode_ids(row[:length], vocab)
                if len(self._programs) > 200_000:
                    self._programs.clear()
                self._programs[key] = program
            out.append(program if length >= MIN_VALID_TOKENS else None)
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]
