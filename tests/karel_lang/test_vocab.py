"""Vocabularies (SPEC §1.2): index order, encode/decode, and the errors they raise."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from karel_lang.ast import Action, ActionKind, Program, Repeat
from karel_lang.errors import KarelError, KarelSyntaxError, VocabularyError
from karel_lang.masks import BatchMasker
from karel_lang.parser import parse
from karel_lang.printer import to_tokens
from karel_lang.vocab import (
    HPRL,
    LEAPS,
    VOCABULARIES,
    decode,
    decode_batch,
    encode,
    encode_batch,
    get_vocabulary,
)

# The literal index orders of SPEC §1.2 (the library derives them from the grammar instead).
# fmt: off
_BEFORE_COUNTS = [
    "DEF", "run", "m(", "m)", "move", "turnRight", "turnLeft", "pickMarker", "putMarker", "r(",
    "r)",
]
_AFTER_COUNTS = [
    "REPEAT", "c(", "c)", "i(", "i)", "e(", "e)", "IF", "IFELSE", "ELSE", "frontIsClear",
    "leftIsClear", "rightIsClear", "markersPresent", "noMarkersPresent", "not", "w(", "w)",
    "WHILE", "<pad>",
]
# fmt: on
SPEC_HPRL = [*_BEFORE_COUNTS, "R=2", "R=3", "R=4", "R=5", *_AFTER_COUNTS]
SPEC_LEAPS = [*_BEFORE_COUNTS, *(f"R={n}" for n in range(20)), *_AFTER_COUNTS]

SAMPLE = "DEF run m( WHILE c( not c( frontIsClear c) c) w( REPEAT R=3 r( move r) turnLeft w) m)"


def test_hprl_order_matches_spec() -> None:
    assert list(HPRL.tokens) == SPEC_HPRL
    assert HPRL.size == len(HPRL) == 35
    assert HPRL.pad_id == 34
    assert HPRL.counts == (2, 3, 4, 5)


def test_leaps_order_matches_spec() -> None:
    assert list(LEAPS.tokens) == SPEC_LEAPS
    assert LEAPS.size == 51
    assert LEAPS.pad_id == 50
    assert LEAPS.counts == tuple(range(20))


def test_token_to_id_is_inverse_and_read_only() -> None:
    for vocab in VOCABULARIES.values():
        assert all(vocab.token_to_id[tok] == i for i, tok in enumerate(vocab.tokens))
        assert vocab.id_of("DEF") == 0
        with pytest.raises(TypeError):
            vocab.token_to_id["DEF"] = 3  # type: ignore[index]


def test_terminal_of_maps_counts_to_the_count_terminal() -> None:
    assert HPRL.terminal_of[HPRL.id_of("R=4")] == "COUNT"
    assert HPRL.terminal_of[HPRL.id_of("move")] == "MOVE"
    assert HPRL.terminal_of[HPRL.pad_id] is None


def test_vocabularies_are_hashable_values() -> None:
    assert len({HPRL, LEAPS, get_vocabulary("hprl")}) == 2


def test_get_vocabulary_suggests_the_closest_name() -> None:
    assert get_vocabulary("leaps") is LEAPS
    assert get_vocabulary(HPRL) is HPRL
    with pytest.raises(VocabularyError, match=r"did you mean 'hprl'\?"):
        get_vocabulary("hrpl")
    with pytest.raises(KarelError, match="known: hprl, leaps"):
        get_vocabulary("zzzzzz")


def test_encode_known_answer_with_padding() -> None:
    ids = encode("DEF run m( REPEAT R=3 r( move r) m)", HPRL, length=10)
    assert ids.tolist() == [0, 1, 2, 15, 12, 9, 4, 10, 3, 34]
    assert ids.dtype == np.int64
    leaps = encode("DEF run m( REPEAT R=3 r( move r) m)", "leaps")
    assert leaps.tolist() == [0, 1, 2, 31, 14, 9, 4, 10, 3]


def test_encode_refuses_counts_the_vocabulary_lacks() -> None:
    program = Program((Repeat(7, (Action(ActionKind.MOVE),)),))
    with pytest.raises(
        VocabularyError, match=r"R=7 is not in the hprl vocabulary \(it has R=2..R=5\)"
    ):
        encode(program, HPRL)
    assert encode(program, LEAPS)[3:5].tolist() == [31, 18]


def test_encode_refuses_too_short_length() -> None:
    with pytest.raises(VocabularyError, match="has 5 tokens, more than length=4"):
        encode("DEF run m( move m)", HPRL, length=4)
    assert encode("DEF run m( move m)", HPRL, length=5).tolist() == [0, 1, 2, 4, 3]


def test_encode_rejects_a_composed_program() -> None:
    from karel_lang.parser import parse_composed

    composed = parse_composed("DEF run m( move m) DEF run m( turnLeft m)")
    with pytest.raises(VocabularyError, match="one by one"):
        encode(composed, HPRL)  # type: ignore[arg-type]


def test_decode_stops_at_the_first_pad() -> None:
    ids = [*encode(SAMPLE, HPRL).tolist(), HPRL.pad_id, 4, 4, 4]
    assert decode(ids, HPRL) == parse(SAMPLE)


def test_decode_invalid_sequences_raise_syntax_errors() -> None:
    with pytest.raises(KarelSyntaxError):
        decode([0, 1, 2, 3], HPRL)  # empty body
    with pytest.raises(KarelSyntaxError):
        decode([0, 1, 2, 4], HPRL)  # missing m)
    with pytest.raises(KarelSyntaxError):
        decode([HPRL.pad_id], HPRL)  # empty program
    with pytest.raises(VocabularyError, match="outside the hprl vocabulary"):
        decode([0, 1, 2, 35, 3], HPRL)
    with pytest.raises(VocabularyError, match="1-D"):
        decode(np.zeros((2, 3), dtype=np.int64), HPRL)


def test_batch_round_trip() -> None:
    texts = [SAMPLE, "DEF run m( move m)", "DEF run m( IF c( markersPresent c) i( pickMarker i) m)"]
    ids = encode_batch(texts, HPRL)
    assert ids.shape == (3, len(to_tokens(parse(SAMPLE))))
    assert (ids[1, 5:] == HPRL.pad_id).all()
    assert decode_batch(ids, HPRL) == [parse(t) for t in texts]
    assert encode_batch(texts, HPRL, length=40).shape == (3, 40)
    assert encode_batch([], HPRL).shape == (0, 0)
    with pytest.raises(VocabularyError):
        encode_batch(texts, HPRL, length=8)


@given(seed=st.integers(0, 2**32 - 1), max_len=st.integers(5, 45))
def test_round_trip_of_random_programs(seed: int, max_len: int) -> None:
    """encode(decode(ids)) == ids for programs drawn by masked random decoding."""
    rng = np.random.default_rng(seed)
    for vocab in (HPRL, LEAPS):
        masker = BatchMasker(vocab, 1, max_len)
        ids = []
        while not masker.ended[0]:
            token = int(rng.choice(np.flatnonzero(masker.mask()[0])))
            masker.step(np.array([token]))
            ids.append(token)
        program = decode(ids, vocab)
        assert encode(program, vocab, length=len(ids)).tolist() == ids
        assert decode(encode(program, vocab), vocab) == program


def test_cli_tokens(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from karel_cli import main

    path = tmp_path / "p.karel"
    path.write_text("DEF run m(\n    REPEAT R=3 r(\n        move\n    r)\nm)\n")
    assert main(["tokens", str(path)]) == 0
    assert capsys.readouterr().out == "0 1 2 15 12 9 4 10 3\n"
    assert main(["tokens", str(path), "--vocab", "leaps", "--length", "11"]) == 0
    assert capsys.readouterr().out == "0 1 2 31 14 9 4 10 3 50 50\n"
    composed = tmp_path / "c.karel"
    composed.write_text("DEF run m( move m) DEF run m( turnLeft m)")
    assert main(["tokens", str(composed)]) == 0
    assert capsys.readouterr().out == "0 1 2 4 3\n0 1 2 6 3\n"
    path.write_text("DEF run m( REPEAT R=7 r( move r) m)")
    assert main(["tokens", str(path)]) == 2
    assert "R=7 is not in the hprl vocabulary" in capsys.readouterr().err
