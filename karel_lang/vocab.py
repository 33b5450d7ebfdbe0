"""Token vocabularies (SPEC §1.2) and encoding programs to id sequences and back.

A vocabulary is read off the grammar, never typed in by hand: the terminals of
`grammars/karel.lark` in declaration order, with the COUNT terminal expanded into the repeat
counts the vocabulary can express (`R=2..R=5` for `hprl`, `R=0..R=19` for `leaps`), then `<pad>`
last. `<pad>` doubles as end-of-program, so an id sequence is a program followed by pads.
Index order matters: datasets and checkpoints store ids, so the order must stay exactly SPEC's.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from types import MappingProxyType

import numpy as np

from karel_lang.ast import Program
from karel_lang.errors import KarelSyntaxError, VocabularyError
from karel_lang.grammar import COUNT_TERMINAL, terminals
from karel_lang.lexer import word_codes
from karel_lang.parser import parse, parse_codes
from karel_lang.printer import to_tokens

__all__ = [
    "HPRL",
    "ID_DTYPE",
    "LEAPS",
    "PAD_TOKEN",
    "VOCABULARIES",
    "Vocabulary",
    "decode",
    "decode_batch",
    "encode",
    "encode_batch",
    "get_vocabulary",
]

PAD_TOKEN = "<pad>"
# Ids are int64 so that they index embedding tables (e.g. torch) without a conversion.
ID_DTYPE = np.int64


@dataclass(frozen=True, slots=True)
class Vocabulary:
    """A token vocabulary: its tokens in index order and the repeat counts it can express.

    Build one with `Vocabulary.from_grammar`; `HPRL` and `LEAPS` are the two of SPEC §1.2.
    """

    name: str
    """Short name used on the command line and in checkpoints (`hprl`, `leaps`)."""
    tokens: tuple[str, ...]
    """Token texts in index order; the last one is `<pad>`."""
    counts: tuple[int, ...]
    """The repeat counts `n` whose token `R=n` is in the vocabulary, ascending."""
    token_to_id: Mapping[str, int] = field(repr=False, compare=False)
    """Token text -> id (read-only)."""
    terminal_of: tuple[str | None, ...] = field(repr=False, compare=False)
    """For each id, the grammar terminal it stands for (COUNT for `R=n`; None for `<pad>`)."""

    @classmethod
    def from_grammar(cls, name: str, counts: Iterable[int]) -> Vocabulary:
        """The grammar's terminals in declaration order, COUNT expanded to `counts`, then pad."""
        counts = tuple(sorted(set(counts)))
        tokens: list[str] = []
        terminal_of: list[str | None] = []
        for term in terminals():
            if term.name == COUNT_TERMINAL:
                words = [f"R={n}" for n in counts]
            else:
                assert term.text is not None
                words = [term.text]
            tokens.extend(words)
            terminal_of.extend([term.name] * len(words))
        tokens.append(PAD_TOKEN)
        terminal_of.append(None)
        mapping = MappingProxyType({token: i for i, token in enumerate(tokens)})
        return cls(name, tuple(tokens), counts, mapping, tuple(terminal_of))

    @property
    def size(self) -> int:
        """Number of classes, `<pad>` included (35 for hprl, 51 for leaps)."""
        return len(self.tokens)

    def __len__(self) -> int:
        return len(self.tokens)

    @property
    def pad_id(self) -> int:
        """The id of `<pad>`, which also marks the end of a program (always the last id)."""
        return len(self.tokens) - 1

    def id_of(self, token: str) -> int:
        """The id of a token text; VocabularyError (with the reason) if it has none."""
        index = self.token_to_id.get(token)
        if index is not None:
            return index
        if token.startswith("R="):
            raise VocabularyError(
                f"{token} is not in the {self.name} vocabulary (it has {self.counts_text()}); "
                "use a repeat count it can express or another vocabulary"
            )
        close = difflib.get_close_matches(token, self.tokens, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise VocabularyError(f"{token!r} is not a token of the {self.name} vocabulary{hint}")

    def token_of(self, index: int) -> str:
        """The token text of an id; VocabularyError if the id is out of range."""
        if isinstance(index, (bool, np.bool_)) or not 0 <= index < len(self.tokens):
            raise VocabularyError(
                f"token id {index!r} is outside the {self.name} vocabulary (ids 0..{self.pad_id})"
            )
        return self.tokens[int(index)]

    def counts_text(self) -> str:
        """The repeat tokens as a range, e.g. `R=2..R=5`."""
        lo, hi = self.counts[0], self.counts[-1]
        if self.counts == tuple(range(lo, hi + 1)):
            return f"R={lo}..R={hi}"
        return ", ".join(f"R={n}" for n in self.counts)


HPRL = Vocabulary.from_grammar("hprl", range(2, 6))
"""HPRL's 35 classes: repeat counts 2..5."""
LEAPS = Vocabulary.from_grammar("leaps", range(20))
"""LEAPS's 51 classes: repeat counts 0..19."""

VOCABULARIES: Mapping[str, Vocabulary] = MappingProxyType({v.name: v for v in (HPRL, LEAPS)})


def get_vocabulary(name: str | Vocabulary) -> Vocabulary:
    """The vocabulary called `name` (a Vocabulary passes through); errors list the choices."""
    if isinstance(name, Vocabulary):
        return name
    vocab = VOCABULARIES.get(name)
    if vocab is not None:
        return vocab
    known = ", ".join(VOCABULARIES)
    close = difflib.get_close_matches(str(name), list(VOCABULARIES), n=1, cutoff=0.4)
    hint = f"did you mean {close[0]!r}? " if close else ""
    raise VocabularyError(f"unknown vocabulary {name!r}; {hint}(known: {known})")


def _program_ids(program: Program | str, vocab: Vocabulary) -> list[int]:
    if isinstance(program, str):
        program = parse(program)
    if not isinstance(program, Program):
        raise VocabularyError(
            f"encode() takes one Program (or its text), got {type(program).__name__}; "
            "encode the programs of a ComposedProgram one by one"
        )
    return [vocab.id_of(token) for token in to_tokens(program)]


def encode(
    program: Program | str, vocab: Vocabulary | str, length: int | None = None
) -> np.ndarray:
    """The ids of `program`'s tokens, padded with `<pad>` to `length` if given.

    Raises VocabularyError if a token (e.g. `R=7` in hprl) is not in the vocabulary or the
    program has more than `length` tokens.
    """
    vocab = get_vocabulary(vocab)
    ids = _program_ids(program, vocab)
    if length is not None:
        _check_fits(len(ids), length)
        ids = ids + [vocab.pad_id] * (length - len(ids))
    return np.asarray(ids, dtype=ID_DTYPE)


def _check_fits(size: int, length: int) -> None:
    if size > length:
        raise VocabularyError(
            f"the program has {size} tokens, more than length={length}; "
            "pass a larger length (or None to encode without padding)"
        )


def encode_batch(
    programs: Sequence[Program | str], vocab: Vocabulary | str, length: int | None = None
) -> np.ndarray:
    """Encode many programs into one `[len(programs), length]` array padded with `<pad>`.

    `length` defaults to the longest program's token count.
    """
    vocab = get_vocabulary(vocab)
    rows = [_program_ids(program, vocab) for program in programs]
    width = max((len(row) for row in rows), default=0) if length is None else length
    out = np.full((len(rows), width), vocab.pad_id, dtype=ID_DTYPE)
    for i, row in enumerate(rows):
        _check_fits(len(row), width)
        out[i, : len(row)] = row
    return out


def _ids_text(ids: Sequence[int] | np.ndarray, vocab: Vocabulary) -> str:
    words = []
    for index in np.asarray(ids).reshape(-1).tolist():
        token = vocab.token_of(index)
        if index == vocab.pad_id:
            break
        words.append(token)
    return " ".join(words)


@cache
def word_codes_of(vocab: Vocabulary) -> np.ndarray:
    """uint8 (size,): each id's word code (`karel_lang.lexer.word_codes`); `<pad>` has none
    and maps to 255, which no word has."""
    codes = word_codes().code_of
    table = np.full(vocab.size, 255, np.uint8)
    for index, token in enumerate(vocab.tokens[: vocab.pad_id]):
        table[index] = codes[token]
    table.flags.writeable = False
    return table


def program_codes(ids: np.ndarray, vocab: Vocabulary) -> np.ndarray | None:
    """The word codes of the ids before the first `<pad>` of a 1-D integer id array, or None
    when one of them is outside the vocabulary."""
    if ids.dtype.kind not in "iu":  # an empty float array, say: the text path handles it
        return None
    # The compiled front end imports numba: loaded here on first use, as the parser does.
    from karel_lang.fastpath import ids_to_codes

    codes, inside = ids_to_codes(ids, word_codes_of(vocab), vocab.pad_id)
    return codes if inside else None


def decode(ids: Sequence[int] | np.ndarray, vocab: Vocabulary | str) -> Program:
    """The program that `ids` spell, up to the first `<pad>`.

    Raises KarelSyntaxError if the tokens are not exactly one valid program, VocabularyError
    for an id outside the vocabulary. Valid ids go straight to the parser's table-driven path
    (no text); anything else is spelled out and parsed as text, which raises the error.
    """
    vocab = get_vocabulary(vocab)
    array = np.asarray(ids)
    if array.ndim != 1 or (array.size and not np.issubdtype(array.dtype, np.integer)):
        raise VocabularyError(
            f"decode() takes a 1-D sequence of integer ids, got an array of shape {array.shape} "
            f"and dtype {array.dtype}; use decode_batch for 2-D arrays"
        )
    codes = program_codes(array, vocab)
    if codes is not None:
        program = parse_codes(codes)
        if program is not None:
            return program  # type: ignore[return-value]
    text = _ids_text(array, vocab)
    try:
        return parse(text)
    except KarelSyntaxError as error:
        raise error.with_filename(f"<{vocab.name} ids>") from None


def decode_batch(ids: np.ndarray, vocab: Vocabulary | str) -> list[Program]:
    """Decode each row of a 2-D id array (each row stops at its first `<pad>`)."""
    vocab = get_vocabulary(vocab)
    array = np.asarray(ids)
    if array.ndim != 2:
        raise VocabularyError(
            f"decode_batch() takes a 2-D id array, got shape {array.shape}; use decode for one row"
        )
    return [decode(row, vocab) for row in array]
