"""What turns a batch of latent actions into sub-programs.

The meta environment only needs `decode(latents) -> list[Program | SubProgram | None]`, one
entry per row, None for a sub-program that does not parse or has 4 tokens or fewer (HPRL's
invalid-program rule). The VAE decoder never returns None: its grammar masks make every decode
a valid program of at least 5 tokens (the grammar has no empty body, so `DEF run m( m)` cannot
be decoded). Tests plug in stub decoders with known programs.

The VAE decoder returns `SubProgram`s: token ids compiled straight into the interpreter's code
(`karel_lang.interpreter.from_tokens`), with the AST built only when something asks for it
(the episode's composed program, an info dict read by a person), since building ASTs would
cost more than running the sub-programs.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from karel_lang.ast import Program
from karel_lang.errors import KarelValueError
from karel_lang.interpreter import CompiledProgram, compile_program
from karel_lang.interpreter.from_tokens import compile_ids
from karel_lang.semantics import Counting
from karel_lang.vocab import Vocabulary, get_vocabulary
from karel_lang.vocab import decode as decode_ids

__all__ = ["MIN_VALID_TOKENS", "SubProgram", "SubProgramDecoder", "VaeDecoder", "as_program"]

MIN_VALID_TOKENS = 5
"""HPRL's code runs a sub-program only when it has more than 4 tokens (`DEF` included)."""


class SubProgram:
    """A decoded sub-program: its token ids (from `DEF`), compiled and parsed on demand."""

    __slots__ = ("_compiled", "_program", "ids", "vocab")

    def __init__(self, ids: np.ndarray, vocab: Vocabulary) -> None:
        self.ids = ids
        """int64 token ids, `DEF` first, no `<pad>`."""
        self.vocab = vocab
        self._program: Program | None = None
        self._compiled: dict[Counting, CompiledProgram] = {}

    @property
    def program(self) -> Program:
        """The AST (built once, on first use)."""
        if self._program is None:
            self._program = decode_ids(self.ids, self.vocab)
        return self._program

    def compiled(self, counting: Counting) -> CompiledProgram:
        """The interpreter's code for the budget rule `counting`, compiled from the ids."""
        code = self._compiled.get(counting)
        if code is None:
            code = compile_ids(self.ids, self.vocab, counting)
            if code is None:
                raise KarelValueError(f"token ids {self.ids.tolist()} are not one valid program")
            self._compiled[counting] = code
        return code

    def __repr__(self) -> str:
        return f"SubProgram({' '.join(self.vocab.tokens[i] for i in self.ids.tolist())})"

    def __reduce__(self) -> tuple[Any, ...]:
        # Checkpoints pickle the episodes' histories: store the vocabulary by name.
        return (_sub_program, (self.ids, self.vocab.name))


def _sub_program(ids: np.ndarray, vocab: str) -> SubProgram:
    return SubProgram(ids, get_vocabulary(vocab))


def as_program(sub: Program | SubProgram) -> Program:
    """The AST of a decoded sub-program."""
    return sub.program if isinstance(sub, SubProgram) else sub


def compiled_for(sub: Program | SubProgram, counting: Counting) -> CompiledProgram:
    """The interpreter's code of a decoded sub-program for the budget rule `counting`."""
    if isinstance(sub, SubProgram):
        return sub.compiled(counting)
    return compile_program(sub, counting)


class SubProgramDecoder(Protocol):
    """Latents (B, latent) in [-1, 1] -> one sub-program per row (None: invalid)."""

    latent: int

    def decode(self, latents: np.ndarray) -> Sequence[Program | SubProgram | None]: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class VaeDecoder:
    """The program VAE's batched, masked decoder (`synth.vae.decode.decode_latents`).

    Greedy by default (what HPRL's code does whatever its flags say); `sample=True` draws each
    token from the masked softmax with the decoder's own seeded generator. Each distinct
    token row becomes one `SubProgram` (a cache keyed by the ids serves repeats, with their
    compiled code and AST).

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
        self._programs: dict[bytes, SubProgram] = {}

    def decode(self, latents: np.ndarray) -> list[SubProgram | None]:
        from synth.vae.decode import decode_latents

        decoded = decode_latents(
            self.model, np.asarray(latents, dtype=np.float32), sample=self.sample,
            rng=self.rng if self.sample else None, max_len=self.max_len,
        )  # fmt: skip
        vocab = self.model.vocab
        out: list[SubProgram | None] = []
        cache = self._programs
        for row, length in zip(decoded.ids, decoded.lengths.tolist(), strict=True):
            if length < MIN_VALID_TOKENS:
                out.append(None)
                continue
            ids = row[:length]
            key = ids.tobytes()
            program = cache.get(key)
            if program is None:
                if len(cache) > 200_000:
                    cache.clear()
                program = cache[key] = SubProgram(ids.copy(), vocab)
            out.append(program)
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]
