"""Length-aware grammar masks (SPEC §1.3) against an independent brute force.

The brute force does not use `karel_lang.masks`: it feeds tokens to lark's own interactive
parser of the grammar (a fresh LALR parser built here) and searches breadth-first over token
strings, merging strings that leave the parser in the same state stack, for a completion that
fits in the length budget.
"""

from __future__ import annotations

from functools import cache

import lark
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from lark.exceptions import UnexpectedInput
from lark.parsers.lalr_interactive_parser import InteractiveParser

from karel_lang.errors import KarelError, KarelValueError
from karel_lang.grammar import grammar_text, terminals
from karel_lang.masks import (
    BatchMasker,
    MaskState,
    first_token_mask,
    mask_table,
    reference_mask,
    sequence_masks,
)
from karel_lang.parser import parse
from karel_lang.printer import to_tokens
from karel_lang.vocab import HPRL, LEAPS, Vocabulary, encode_batch

VOCABS = (HPRL, LEAPS)

# ---------------------------------------------------------------------------------------------
# The brute force


@cache
def _oracle_parser() -> lark.Lark:
    return lark.Lark(grammar_text(), parser="lalr", strict=True, start="program")


@cache
def _terminal_names() -> dict[str, str]:
    """Token text -> terminal name; counts `R=n` map to COUNT."""
    out = {t.text: t.name for t in terminals() if t.text is not None}
    out.update({f"R={n}": "COUNT" for n in range(20)})
    return out


def _feed(parser: InteractiveParser, name: str) -> InteractiveParser | None:
    after = parser.copy()
    try:
        after.feed_token(lark.Token(name, "R=2" if name == "COUNT" else name))
    except UnexpectedInput:
        return None
    return after


def _complete(parser: InteractiveParser) -> bool:
    try:
        parser.copy().feed_eof()
    except UnexpectedInput:
        return False
    return True


def _key(parser: InteractiveParser) -> tuple[int, ...]:
    return tuple(parser.parser_state.state_stack)


def _parser_after(words: list[str]) -> InteractiveParser:
    parser = _oracle_parser().parse_interactive("", start="program")
    names = _terminal_names()
    for word in words:
        parser.feed_token(lark.Token(names[word], word))
    return parser


def brute_force_mask(words: list[str], max_len: int, vocab: Vocabulary) -> np.ndarray:
    """Token t allowed iff words + t completes to a program of <= max_len tokens (by search)."""
    mask = np.zeros(vocab.size, dtype=bool)
    if "<pad>" in words:
        mask[vocab.pad_id] = True
        return mask
    budget = max_len - len(words)
    parser = _parser_after(words)
    if budget >= 0 and _complete(parser):
        mask[vocab.pad_id] = True
    names = sorted({t.name for t in terminals()})
    # Breadth-first search over (parser state stack, first token) pairs; depth = tokens used.
    layer: dict[tuple[int, ...], tuple[InteractiveParser, set[str]]] = {}
    seen: dict[tuple[int, ...], set[str]] = {}
    for name in names:
        after = _feed(parser, name)
        if after is not None:
            key = _key(after)
            layer.setdefault(key, (after, set()))[1].add(name)
            seen.setdefault(key, set()).add(name)
    reached: set[str] = set()
    depth = 1
    while layer and depth <= budget:
        for node, labels in layer.values():
            if _complete(node):
                reached |= labels
        following: dict[tuple[int, ...], tuple[InteractiveParser, set[str]]] = {}
        if depth < budget:
            for node, labels in layer.values():
                open_labels = labels - reached
                if not open_labels:
                    continue
                for name in names:
                    after = _feed(node, name)
                    if after is None:
                        continue
                    key = _key(after)
                    new = open_labels - seen.get(key, set())
                    if new:
                        seen.setdefault(key, set()).update(new)
                        following.setdefault(key, (after, set()))[1].update(new)
        layer = following
        depth += 1
    for index, terminal in enumerate(vocab.terminal_of):
        if terminal in reached:
            mask[index] = True
    return mask


@st.composite
def viable_prefixes(draw: st.DrawFn, vocab: Vocabulary, max_tokens: int = 16) -> list[str]:
    """A prefix of some program, grown token by token from what lark's parser accepts."""
    parser = _oracle_parser().parse_interactive("", start="program")
    counts = [f"R={n}" for n in vocab.counts]
    words: list[str] = []
    size = draw(st.integers(0, max_tokens))
    by_name = {t.name: t.text for t in terminals()}
    for _ in range(size):
        accepted = sorted(name for name in parser.accepts() if name != "$END")
        if not accepted:
            break
        name = draw(st.sampled_from(accepted))
        word = draw(st.sampled_from(counts)) if name == "COUNT" else by_name[name]
        assert word is not None
        parser.feed_token(lark.Token(name, word))
        words.append(word)
    return words


def _words(text: str) -> list[str]:
    return text.split()


def _allowed(vocab: Vocabulary, mask: np.ndarray) -> list[str]:
    return [vocab.tokens[i] for i in np.flatnonzero(mask)]


# ---------------------------------------------------------------------------------------------
# Soundness and completeness


@settings(max_examples=40)  # each example runs a brute-force search: capped in every profile
@given(data=st.data(), vocab=st.sampled_from(VOCABS))
def test_mask_equals_brute_force(data: st.DataObject, vocab: Vocabulary) -> None:
    words = data.draw(viable_prefixes(vocab))
    state = MaskState(vocab, words)
    assert state.length == len(words)
    for slack in range(0, 7):
        max_len = len(words) + slack
        expected = brute_force_mask(words, max_len, vocab)
        got = state.mask(max_len)
        assert _allowed(vocab, got) == _allowed(vocab, expected), (words, max_len)


def test_brute_force_agrees_on_deep_prefixes() -> None:
    """A few hand-picked prefixes whose completions need many tokens."""
    prefixes = [
        "DEF run m( WHILE c( not c( frontIsClear c) c) w( IFELSE c(",
        "DEF run m( REPEAT R=3 r( IF c( markersPresent c) i( WHILE c( leftIsClear c) w( move",
        "DEF run m( IFELSE c( noMarkersPresent c) i( move i) ELSE e( REPEAT R=4 r(",
        "DEF run m( move turnLeft IF c( not c(",
    ]
    for text in prefixes:
        words = text.split()
        state = MaskState(HPRL, words)
        for slack in (state.rest - 1, state.rest, state.rest + 2):
            max_len = len(words) + slack
            expected = brute_force_mask(words, max_len, HPRL)
            assert _allowed(HPRL, state.mask(max_len)) == _allowed(HPRL, expected), text


def _names(vocab: Vocabulary, *groups: str) -> list[str]:
    families = {
        "actions": ["move", "turnRight", "turnLeft", "pickMarker", "putMarker"],
        "perceptions": [
            "frontIsClear",
            "leftIsClear",
            "rightIsClear",
            "markersPresent",
            "noMarkersPresent",
        ],
        "counts": [f"R={n}" for n in vocab.counts],
        "statements": [
            "move",
            "turnRight",
            "turnLeft",
            "pickMarker",
            "putMarker",
            "REPEAT",
            "IF",
            "IFELSE",
            "WHILE",
        ],
    }
    out: list[str] = []
    for group in groups:
        out.extend(families.get(group, [group]))
    return sorted(out, key=vocab.id_of)


@pytest.mark.parametrize(
    ("prefix", "max_len", "groups"),
    [
        # The shortest program is `DEF run m( move m)`: 5 tokens.
        ("", 4, []),
        ("", 5, ["DEF"]),
        ("DEF run m(", 5, ["actions"]),
        ("DEF run m(", 8, ["actions"]),
        # REPEAT R=n r( a r) is 5 tokens; IF/WHILE c( p c) x( a x) are 7; IFELSE is 11.
        ("DEF run m(", 9, ["actions", "REPEAT"]),
        ("DEF run m(", 11, ["actions", "REPEAT", "IF", "WHILE"]),
        ("DEF run m(", 14, ["actions", "REPEAT", "IF", "WHILE"]),
        ("DEF run m(", 15, ["actions", "REPEAT", "IF", "IFELSE", "WHILE"]),
        ("DEF run m( move", 6, ["m)", "actions"]),
        ("DEF run m( move", 5, ["m)"]),
        ("DEF run m( move", 4, []),
        # `not c( p c)` costs 3 more tokens than a plain perception.
        ("DEF run m( IF c(", 11, ["perceptions"]),
        ("DEF run m( IF c(", 14, ["perceptions", "not"]),
        ("DEF run m( IF c( not c(", 14, ["perceptions"]),
        ("DEF run m( REPEAT", 9, ["counts"]),
        ("DEF run m( REPEAT", 8, []),
        ("DEF run m( IFELSE c( frontIsClear c) i( move i)", 15, ["ELSE"]),
        # A complete program allows only the end, whatever the budget; then only pads.
        ("DEF run m( move m)", 5, ["<pad>"]),
        ("DEF run m( move m)", 40, ["<pad>"]),
        ("DEF run m( move m) <pad>", 40, ["<pad>"]),
        ("DEF run m( move m) <pad> <pad>", 5, ["<pad>"]),
    ],
)
def test_known_masks(prefix: str, max_len: int, groups: list[str]) -> None:
    for vocab in VOCABS:
        state = MaskState(vocab, prefix.split())
        assert _allowed(vocab, state.mask(max_len)) == _names(vocab, *groups)


def test_after_the_closing_m_only_pad() -> None:
    state = MaskState(LEAPS, _words("DEF run m( WHILE c( frontIsClear c) w( move w) m)"))
    assert state.is_complete and not state.is_ended
    for max_len in (12, 13, 45, 10**9):
        assert _allowed(LEAPS, state.mask(max_len)) == ["<pad>"]
    state.step("<pad>")
    assert state.is_ended and state.is_complete
    assert _allowed(LEAPS, state.mask(12)) == ["<pad>"]


def test_step_refuses_tokens_the_grammar_rejects() -> None:
    state = MaskState(HPRL, ["DEF", "run", "m("])
    with pytest.raises(KarelValueError, match=r"'m\)' \(id 3\) cannot follow 'DEF run m\('"):
        state.step("m)")
    with pytest.raises(KarelError, match="outside the hprl vocabulary"):
        state.step(99)
    with pytest.raises(KarelError, match="R=7 is not in the hprl vocabulary"):
        MaskState(HPRL, ["DEF", "run", "m(", "REPEAT", "R=7"])
    with pytest.raises(KarelValueError):
        MaskState(HPRL, ["DEF", "run", "m(", "move", "m)", "<pad>", "move"])
    copy = state.copy().step("move")
    assert state.ids == [0, 1, 2] and copy.ids == [0, 1, 2, 4]


# ---------------------------------------------------------------------------------------------
# Decoding under the mask


def _decode_random(vocab: Vocabulary, batch: int, max_len: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    masker = BatchMasker(vocab, batch, max_len)
    steps = []
    for _ in range(max_len + 1):
        mask = masker.mask()
        assert mask.any(axis=1).all(), "every row must allow some token"
        last = np.array(steps[-1]) if steps else None
        if last is not None:
            after_close = last == vocab.id_of("m)")
            assert (mask[after_close] == (np.arange(vocab.size) == vocab.pad_id)).all()
        choice = np.argmax(rng.random(mask.shape) * mask, axis=1)
        masker.step(choice)
        steps.append(choice.tolist())
    assert masker.ended.all()
    return np.array(steps).T


@given(
    seed=st.integers(0, 2**32 - 1),
    max_len=st.integers(5, 48),
    vocab=st.sampled_from(VOCABS),
)
def test_random_masked_decoding_always_parses(seed: int, max_len: int, vocab: Vocabulary) -> None:
    ids = _decode_random(vocab, 32, max_len, seed)
    for row in ids:
        words = [vocab.tokens[i] for i in row]
        end = words.index("<pad>")
        assert set(words[end:]) == {"<pad>"}
        assert end <= max_len
        program = parse(" ".join(words[:end]))
        assert len(to_tokens(program)) == end


@pytest.mark.parametrize("vocab", VOCABS, ids=lambda v: v.name)
def test_greedy_decoding_with_adversarial_logits_finishes(vocab: Vocabulary) -> None:
    """Logits that always prefer opening new blocks still end in a program within budget."""
    preference = ["IFELSE", "WHILE", "IF", "REPEAT", "not", "move", "c(", "w(", "i(", "e(", "r("]
    logits = np.zeros(vocab.size)
    for rank, token in enumerate(preference):
        logits[vocab.id_of(token)] = len(preference) - rank
    for max_len in range(5, 46):
        masker = BatchMasker.for_decoding(vocab, 1, max_len)
        ids = [vocab.id_of("DEF")]
        while not masker.ended[0]:
            token = int(np.argmax(np.where(masker.mask()[0], logits, -np.inf)))
            masker.step(np.array([token]))
            ids.append(token)
        words = [vocab.tokens[i] for i in ids[:-1]]
        assert len(words) <= max_len
        assert len(to_tokens(parse(" ".join(words)))) == len(words)
        if max_len >= 15:
            assert "IFELSE" in words


def test_batch_masker_refuses_disallowed_tokens() -> None:
    masker = BatchMasker.for_decoding(HPRL, 3, max_len=9)
    assert _allowed(HPRL, masker.mask()[0]) == ["run"]
    masker.step(np.array([1, 1, 1]))
    masker.step(np.array([2, 2, 2]))
    assert masker.remaining.tolist() == [6, 6, 6]
    with pytest.raises(KarelValueError, match=r"row 1: token 'WHILE' .* with 6 tokens left"):
        masker.step(np.array([4, HPRL.id_of("WHILE"), 4]))
    with pytest.raises(KarelValueError, match="outside the hprl vocabulary"):
        masker.step(np.array([4, 40, 4]))
    with pytest.raises(KarelValueError, match="one token per row"):
        masker.step(np.array([4, 4]))
    masker.step(np.array([4, HPRL.id_of("REPEAT"), 4]))
    assert masker.lengths.tolist() == [4, 4, 4]
    assert not masker.complete.any()
    with pytest.raises(KarelValueError, match="too short"):
        BatchMasker(HPRL, 2, max_len=4)


def test_first_token_mask_is_run() -> None:
    for vocab in VOCABS:
        assert _allowed(vocab, first_token_mask(vocab, 40)) == ["run"]
        assert not first_token_mask(vocab, 4).any()
        assert _allowed(vocab, first_token_mask(vocab, 40, prefix=())) == ["DEF"]


# ---------------------------------------------------------------------------------------------
# Teacher-forced masks


@given(
    seed=st.integers(0, 2**32 - 1),
    max_len=st.integers(5, 45),
    vocab=st.sampled_from(VOCABS),
)
def test_sequence_masks_agree_with_stepping(seed: int, max_len: int, vocab: Vocabulary) -> None:
    ids = _decode_random(vocab, 8, max_len, seed)
    masks = sequence_masks(ids, vocab, max_len)
    assert masks.shape == (*ids.shape, vocab.size) and masks.dtype == bool
    rows, steps = ids.shape
    assert masks[np.arange(rows)[:, None], np.arange(steps)[None, :], ids].all()
    for row in range(rows):
        state = MaskState(vocab)
        for t in range(steps):
            assert (masks[row, t] == state.mask(max_len)).all()
            state.step(int(ids[row, t]))
    assert (sequence_masks(ids[0], vocab, max_len) == masks[0]).all()


def test_sequence_masks_of_a_dataset_batch() -> None:
    texts = [
        "DEF run m( move m)",
        "DEF run m( REPEAT R=5 r( turnLeft putMarker r) m)",
        "DEF run m( IFELSE c( not c( frontIsClear c) c) i( turnRight i) ELSE e( move e) m)",
    ]
    ids = encode_batch(texts, HPRL, length=40)
    masks = sequence_masks(ids, HPRL, 40)
    assert masks.shape == (3, 40, 35)
    assert _allowed(HPRL, masks[0, 0]) == ["DEF"]
    statements = _names(HPRL, "actions", "REPEAT", "IF", "IFELSE", "WHILE")
    assert _allowed(HPRL, masks[0, 3]) == statements
    assert _allowed(HPRL, masks[0, 4]) == _names(HPRL, "m)", *statements)
    assert _allowed(HPRL, masks[0, 5]) == ["<pad>"]
    assert _allowed(HPRL, masks[0, 39]) == ["<pad>"]


def test_sequence_masks_reject_invalid_or_too_long_sequences() -> None:
    ids = encode_batch(["DEF run m( move move move m)"], HPRL, length=10)
    message = r"row 0, position 5: 'move' cannot follow 'DEF run m\( move move'"
    with pytest.raises(KarelValueError, match=message):
        sequence_masks(ids, HPRL, 6)
    bad = ids.copy()
    bad[0, 3] = HPRL.id_of("m)")
    with pytest.raises(KarelValueError, match="position 3"):
        sequence_masks(bad, HPRL, 40)
    after_pad = ids.copy()
    after_pad[0, 9] = HPRL.id_of("move")
    with pytest.raises(KarelValueError, match="position 9"):
        sequence_masks(after_pad, HPRL, 40)
    with pytest.raises(KarelValueError, match="outside the hprl vocabulary"):
        sequence_masks(ids + 30, HPRL, 40)
    with pytest.raises(KarelValueError, match="shape"):
        sequence_masks(ids[None], HPRL, 40)


def test_table_is_shared_and_bounded() -> None:
    """Keys depend on the top two item levels only, so deep nesting adds no new keys."""
    table = mask_table("hprl")
    assert table is mask_table(HPRL)
    state = MaskState(HPRL, _words("DEF run m("))
    for _ in range(6):
        state.step("WHILE").step("c(").step("frontIsClear").step("c)").step("w(")
    seen = len(table)
    for _ in range(20):
        state.step("WHILE").step("c(").step("frontIsClear").step("c)").step("w(")
    assert len(table) == seen
    assert table.expanded_count <= len(table)
    assert state.rest == 1 + 26 + 1  # move, twenty-six w), m)
    for _ in range(26):
        state.step("move").step("w)")
    assert _allowed(HPRL, state.mask(10**6)) == _names(HPRL, "m)", "statements")


@given(seed=st.integers(0, 2**32 - 1), vocab=st.sampled_from(VOCABS))
def test_tables_agree_with_the_reference_on_deep_prefixes(seed: int, vocab: Vocabulary) -> None:
    """Prefixes of long random programs (deep nesting), every budget from tight to loose."""
    rng = np.random.default_rng(seed)
    ids = _decode_random(vocab, 4, 60, seed)
    for row in ids:
        cut = int(rng.integers(1, int((row != vocab.pad_id).sum()) + 2))
        prefix = row[:cut].tolist()
        state = MaskState(vocab, prefix)
        for max_len in (len(prefix) + state.rest, len(prefix) + state.rest + 4, 60):
            assert (state.mask(max_len) == reference_mask(prefix, vocab, max_len)).all()


def test_take_copies_rows() -> None:
    masker = BatchMasker.for_decoding(HPRL, 2, max_len=12)
    for token in ("run", "m("):
        masker.step(np.full(2, HPRL.id_of(token)))
    masker.step(np.array([HPRL.id_of("WHILE"), HPRL.id_of("move")]))
    beams = masker.take([1, 1, 0])
    assert beams.batch_size == 3
    assert (beams.mask()[0] == masker.mask()[1]).all()
    assert (beams.mask()[2] == masker.mask()[0]).all()
    beams.step(np.array([HPRL.id_of("m)"), HPRL.id_of("move"), HPRL.id_of("c(")]))
    assert beams.complete.tolist() == [True, False, False]
    assert not masker.complete.any()  # the original is untouched
