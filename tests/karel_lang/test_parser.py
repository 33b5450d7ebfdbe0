"""Parser: a table of hand-written cases both ways, the paper's published programs, error details,
and a grammar-driven fuzz test (hypothesis.extra.lark)."""

from __future__ import annotations

from pathlib import Path

import lark
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.lark import from_lark

from karel_lang.ast import (
    Action,
    ActionKind,
    ComposedProgram,
    If,
    IfElse,
    Not,
    Perception,
    PerceptionKind,
    Program,
    Repeat,
    While,
)
from karel_lang.errors import KarelError, KarelSyntaxError, KarelValueError
from karel_lang.grammar import COUNT_TERMINAL, grammar_text, terminals
from karel_lang.parser import parse, parse_any, parse_composed, token_words
from karel_lang.printer import to_indented, to_line, to_tokens

PAPER = Path(__file__).parent / "data" / "paper"

MOVE = Action(ActionKind.MOVE)
LEFT = Action(ActionKind.TURN_LEFT)
RIGHT = Action(ActionKind.TURN_RIGHT)
PICK = Action(ActionKind.PICK_MARKER)
PUT = Action(ActionKind.PUT_MARKER)
FRONT = Perception(PerceptionKind.FRONT_IS_CLEAR)
LEFT_CLEAR = Perception(PerceptionKind.LEFT_IS_CLEAR)
RIGHT_CLEAR = Perception(PerceptionKind.RIGHT_IS_CLEAR)
MARKERS = Perception(PerceptionKind.MARKERS_PRESENT)
NO_MARKERS = Perception(PerceptionKind.NO_MARKERS_PRESENT)

# (canonical one-line text, AST): parse(text) == AST and to_line(AST) == text.
CASES = [
    ("DEF run m( move m)", Program((MOVE,))),
    (
        "DEF run m( move turnLeft turnRight pickMarker putMarker m)",
        Program((MOVE, LEFT, RIGHT, PICK, PUT)),
    ),
    (
        "DEF run m( WHILE c( frontIsClear c) w( move w) m)",
        Program((While(FRONT, (MOVE,)),)),
    ),
    (
        "DEF run m( WHILE c( not c( frontIsClear c) c) w( turnLeft w) m)",
        Program((While(Not(FRONT), (LEFT,)),)),
    ),
    ("DEF run m( REPEAT R=0 r( move r) m)", Program((Repeat(0, (MOVE,)),))),
    ("DEF run m( REPEAT R=19 r( move putMarker r) m)", Program((Repeat(19, (MOVE, PUT)),))),
    (
        "DEF run m( IF c( markersPresent c) i( pickMarker i) move m)",
        Program((If(MARKERS, (PICK,)), MOVE)),
    ),
    (
        "DEF run m( IFELSE c( leftIsClear c) i( turnLeft i) ELSE e( move e) m)",
        Program((IfElse(LEFT_CLEAR, (LEFT,), (MOVE,)),)),
    ),
    (
        "DEF run m( IF c( not c( noMarkersPresent c) c) i( IFELSE c( rightIsClear c) i( "
        "turnRight i) ELSE e( REPEAT R=3 r( move r) e) i) m)",
        Program((If(Not(NO_MARKERS), (IfElse(RIGHT_CLEAR, (RIGHT,), (Repeat(3, (MOVE,)),)),)),)),
    ),
    # HPRL's CleanHouse program from karel_env/generator_option_key2door.py's docstring.
    (
        "DEF run m( WHILE c( frontIsClear c) w( IF c( markersPresent c) i( pickMarker i) "
        "IFELSE c( leftIsClear c) i( turnLeft i) ELSE e( move e) w) m)",
        Program(
            (
                While(
                    FRONT,
                    (If(MARKERS, (PICK,)), IfElse(LEFT_CLEAR, (LEFT,), (MOVE,))),
                ),
            )
        ),
    ),
]


@pytest.mark.parametrize(("text", "ast"), CASES, ids=[str(i) for i in range(len(CASES))])
def test_table_text_to_ast_and_back(text: str, ast: Program) -> None:
    assert parse(text) == ast
    assert to_line(ast) == text
    assert to_tokens(ast) == text.split(" ")


@pytest.mark.parametrize(("text", "ast"), CASES, ids=[str(i) for i in range(len(CASES))])
def test_layout_is_free(text: str, ast: Program) -> None:
    words = text.split(" ")
    assert parse("\n".join(words)) == ast
    assert parse("\t" + "  \t ".join(words) + "\r\n\n") == ast
    assert parse("\r\n".join(words)) == ast
    assert parse(to_indented(ast)) == ast


def test_indented_layout_exact() -> None:
    ast = dict(CASES)[
        "DEF run m( IF c( not c( noMarkersPresent c) c) i( IFELSE c( rightIsClear c) i( "
        "turnRight i) ELSE e( REPEAT R=3 r( move r) e) i) m)"
    ]
    assert to_indented(ast) == (
        "DEF run m(\n"
        "    IF c( not c( noMarkersPresent c) c) i(\n"
        "        IFELSE c( rightIsClear c) i(\n"
        "            turnRight\n"
        "        i)\n"
        "        ELSE e(\n"
        "            REPEAT R=3 r(\n"
        "                move\n"
        "            r)\n"
        "        e)\n"
        "    i)\n"
        "m)\n"
    )


# --- Published programs (HPRL paper appendix, verbatim listings) --------------------------------

# file -> (line of the listing in paper/hprl_icml2023.tex, number of programs)
PAPER_PROGRAMS = {
    "stairclimber_hprl_ppo": (1483, 1),
    "topoff_leaps": (1505, 1),
    "fourcorner_leaps_ours": (1693, 1),
    "harvester_hprl_ppo": (1885, 1),
    "onestroke_leaps": (2032, 1),
    "snake_hprl_ppo": (926, 3),
    "doorkey_hprl_ppo": (1966, 5),
}


@pytest.mark.parametrize("name", sorted(PAPER_PROGRAMS))
def test_paper_programs_parse_and_print_back(name: str) -> None:
    text = (PAPER / f"{name}.karel").read_text()
    _, n_programs = PAPER_PROGRAMS[name]
    program = parse_any(text, filename=name)
    if n_programs == 1:
        assert isinstance(program, Program)
        assert parse(text) == program
    else:
        assert isinstance(program, ComposedProgram)
        assert len(program.programs) == n_programs
        with pytest.raises(KarelSyntaxError, match="parse_composed"):
            parse(text)
    assert parse_composed(text).programs == (
        program.programs if isinstance(program, ComposedProgram) else (program,)
    )
    # The listing's tokens are exactly the printed tokens, in order.
    assert to_tokens(program) == text.split()
    assert to_line(program) == " ".join(text.split())
    assert parse_any(to_indented(program)) == program


def test_paper_stairclimber_ast() -> None:
    text = (PAPER / "stairclimber_hprl_ppo.karel").read_text()
    assert parse(text) == Program((While(NO_MARKERS, (RIGHT, MOVE, RIGHT, MOVE)),))


def test_paper_fourcorner_ast() -> None:
    text = (PAPER / "fourcorner_leaps_ours.karel").read_text()
    loop = While(FRONT, (MOVE,))
    turn = IfElse(Not(RIGHT_CLEAR), (LEFT, PUT), (PUT,))
    assert parse(text) == Program((Repeat(5, (loop, turn)),))


def test_paper_composed_snake_ast() -> None:
    text = (PAPER / "snake_hprl_ppo.karel").read_text()
    loop = While(NO_MARKERS, (MOVE, MOVE, LEFT))
    first = Program((MOVE, loop, MOVE, LEFT))
    assert parse_composed(text) == ComposedProgram((first, Program((MOVE, loop)), first))


def test_paper_listing_with_a_missing_m_close() -> None:
    # The Seeder HPRL-PPO listing (tex line 2155) lacks the `m)` of its fourth program.
    text = (PAPER / "seeder_hprl_ppo_missing_m_close.karel").read_text()
    with pytest.raises(KarelSyntaxError) as caught:
        parse_composed(text, filename="seeder.karel")
    error = caught.value
    assert (error.line, error.column, error.token) == (35, 1, "DEF")
    assert "'m)'" in error.expected
    assert error.filename == "seeder.karel"
    assert str(error).startswith("seeder.karel:35:1: expected one of 'm)', ")
    assert error.context == "    DEF run m( \n    ^^^"


# --- Error details -------------------------------------------------------------------------------


def test_error_at_end_of_input() -> None:
    with pytest.raises(KarelSyntaxError) as caught:
        parse("DEF run m( move")
    error = caught.value
    assert (error.line, error.column, error.token) == (1, 16, None)
    assert error.expected[0] == "'m)'"
    assert set(error.expected) >= {"'move'", "'WHILE'", "'IFELSE'"}
    assert "found end of input" in error.message
    assert error.context == "    DEF run m( move\n                   ^"


def test_error_empty_body() -> None:
    with pytest.raises(KarelSyntaxError) as caught:
        parse("DEF run m(\n    WHILE c( frontIsClear c) w(\n    w)\nm)")
    error = caught.value
    assert (error.line, error.column, error.token) == (3, 5, "w)")
    assert "'m)'" not in error.expected and "'move'" in error.expected
    assert error.context == "        w)\n        ^^"


def test_error_unknown_word() -> None:
    with pytest.raises(KarelSyntaxError) as caught:
        parse("DEF run m( movee m)")
    error = caught.value
    assert (error.line, error.column, error.token) == (1, 12, "movee")
    assert error.message.startswith("unknown token 'movee'; expected one of 'move', ")
    assert error.context.splitlines()[1] == "               ^^^^^"


def test_error_double_not() -> None:
    with pytest.raises(KarelSyntaxError) as caught:
        parse("DEF run m( IF c( not c( not c( frontIsClear c) c) c) i( move i) m)")
    error = caught.value
    assert (error.line, error.column, error.token) == (1, 25, "not")
    assert error.expected == (
        "'frontIsClear'",
        "'leftIsClear'",
        "'rightIsClear'",
        "'markersPresent'",
        "'noMarkersPresent'",
    )


def test_error_count_out_of_range() -> None:
    with pytest.raises(KarelSyntaxError) as caught:
        parse("DEF run m( REPEAT R=20 r( move r) m)")
    assert caught.value.token == "R=20"
    assert caught.value.expected == ("R=<0..19>",)


def test_error_trailing_tokens_and_empty_input() -> None:
    with pytest.raises(KarelSyntaxError) as caught:
        parse("DEF run m( move m) m)")
    assert caught.value.expected == ("end of input",)
    with pytest.raises(KarelSyntaxError) as caught:
        parse("DEF run m( move m) DEF run m( move m)")
    assert caught.value.expected == ("end of input",)
    assert caught.value.column == 20
    for empty in ("", "  \n\t "):
        with pytest.raises(KarelSyntaxError) as caught:
            parse(empty)
        assert (caught.value.line, caught.value.column, caught.value.token) == (1, 1, None)
        assert caught.value.expected == ("'DEF'",)


def test_else_without_ifelse() -> None:
    with pytest.raises(KarelSyntaxError) as caught:
        parse("DEF run m( IF c( frontIsClear c) i( move i) ELSE e( move e) m)")
    assert caught.value.token == "ELSE"


def test_with_filename_and_location() -> None:
    with pytest.raises(KarelSyntaxError) as caught:
        parse("DEF run\nm( m)", filename="a.karel")
    error = caught.value
    assert error.location() == "a.karel:2:4"
    assert error.with_filename("b.karel").location() == "b.karel:2:4"
    assert isinstance(error, KarelError)


def test_not_a_string() -> None:
    with pytest.raises(KarelValueError, match="str"):
        parse(b"DEF run m( move m)")  # type: ignore[arg-type]


def test_parse_any_and_composed() -> None:
    one = "DEF run m( move m)"
    assert parse_any(one) == parse(one)
    assert parse_composed(one) == ComposedProgram((parse(one),))
    two = one + "\n" + "DEF run m( turnLeft m)"
    assert parse_any(two) == ComposedProgram((parse(one), Program((LEFT,))))
    assert token_words(two) == two.split()


# --- Grammar-driven fuzzing ----------------------------------------------------------------------


def _explicit_terminals() -> dict[str, st.SearchStrategy[str]]:
    """Every terminal's text with whitespace around it (the grammar has no %ignore)."""
    space = st.sampled_from([" ", "  ", "\n", "\t", " \n    "])
    out: dict[str, st.SearchStrategy[str]] = {}
    for term in terminals():
        if term.name == COUNT_TERMINAL:
            word = st.integers(0, 19).map(lambda n: f"R={n}")
        else:
            assert term.text is not None
            word = st.just(term.text)
        out[term.name] = st.tuples(space, word, space).map("".join)
    return out


def _fuzz_grammar(action_weight: int = 10) -> lark.Lark:
    """The real grammar, with `action` offered `action_weight` more times as a statement.

    from_lark picks a rule's alternatives uniformly, and the Karel grammar (4 of 5 statements
    nest a body) is then so recursive that most draws overflow hypothesis's buffer. The extra
    alternatives only shift the weights: the language is unchanged, and every string is still
    checked by the real (LALR) parser below. This object only generates text; Earley is used
    because the weighted grammar is ambiguous, which LALR tables cannot represent.
    """
    names = [f"fuzz_weight_{i}" for i in range(action_weight)]
    extra = "\n%extend stmt: " + " | ".join(names) + "\n"
    extra += "".join(f"{name}: action\n" for name in names)
    return lark.Lark(grammar_text() + extra, parser="earley", start=["program", "composed"])


_FUZZ_GRAMMAR = _fuzz_grammar()


@given(from_lark(_FUZZ_GRAMMAR, start="program", explicit=_explicit_terminals()))
def test_fuzz_every_generated_program_parses_and_round_trips(text: str) -> None:
    program = parse(text)
    assert to_tokens(program) == text.split()
    assert parse(to_line(program)) == program
    assert parse(to_indented(program)) == program


@given(
    st.lists(
        from_lark(_FUZZ_GRAMMAR, start="program", explicit=_explicit_terminals()),
        min_size=1,
        max_size=3,
    ).map("".join)
)
def test_fuzz_generated_programs_in_sequence_parse_as_composed(text: str) -> None:
    composed = parse_composed(text)
    assert to_tokens(composed) == text.split()
    assert parse_composed(to_indented(composed)) == composed


def test_comments_are_skipped_and_positions_kept() -> None:
    from karel_lang.interpreter import compile_program
    from karel_lang.interpreter.from_tokens import compile_text
    from karel_lang.parser import lark_parse, token_words

    text = "# a program\nDEF run m( # the body\n  move # one step\n  turnLeft m) # done\n"
    plain = parse("DEF run m( move turnLeft m)")
    assert parse(text) == plain == lark_parse(text)
    assert token_words(text) == ["DEF", "run", "m(", "move", "turnLeft", "m)"]
    assert compile_text(text).code.tolist() == compile_program(plain).code.tolist()
    with pytest.raises(KarelSyntaxError) as caught:
        parse("DEF run m( # open\n  move w) # x\n")
    error = caught.value
    assert (error.line, error.column, error.token) == (2, 8, "w)")
    assert "move w) # x" in error.context  # the text as written
    with pytest.raises(KarelSyntaxError) as caught:
        parse("DEF run m( move # never closed")
    assert (caught.value.line, caught.value.column, caught.value.token) == (1, 16, None)
