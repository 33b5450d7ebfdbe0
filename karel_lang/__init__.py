"""The Karel language and its runtime: AST, parser, printer, vocabularies, masks, world, interpreter."""

from karel_lang.ast import (
    Action,
    ActionKind,
    ComposedProgram,
    If,
    IfElse,
    Node,
    Not,
    Perception,
    PerceptionKind,
    Program,
    Repeat,
    While,
)
from karel_lang.errors import KarelError, KarelSyntaxError, KarelValueError, VocabularyError
from karel_lang.parser import parse, parse_any, parse_composed
from karel_lang.printer import to_indented, to_line, to_tokens
from karel_lang.visitor import Transformer, Visitor, children, iter_nodes, replace
from karel_lang.world import Direction, World

__all__ = [
    "Action",
    "ActionKind",
    "ComposedProgram",
    "Direction",
    "If",
    "IfElse",
    "KarelError",
    "KarelSyntaxError",
    "KarelValueError",
    "Node",
    "Not",
    "Perception",
    "PerceptionKind",
    "Program",
    "Repeat",
    "VocabularyError",
    "Visitor",
    "Transformer",
    "While",
    "World",
    "children",
    "iter_nodes",
    "parse",
    "parse_any",
    "parse_composed",
    "replace",
    "to_indented",
    "to_line",
    "to_tokens",
]
