"""The Karel language and its runtime.

AST, parser, printer, vocabularies, masks, world and the shared interpreter.
"""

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
from karel_lang.errors import (
    KarelError,
    KarelSyntaxError,
    KarelValueError,
    KarelWorldError,
    VocabularyError,
)
from karel_lang.kworld import format_kworld, load_kworld, parse_kworld, save_kworld
from karel_lang.masks import BatchMasker, MaskState, first_token_mask, sequence_masks
from karel_lang.metrics import ProgramMetrics, measure
from karel_lang.parser import parse, parse_any, parse_composed
from karel_lang.printer import to_indented, to_line, to_tokens
from karel_lang.samplers import DatasetSampler, LelisSampler
from karel_lang.semantics import Semantics
from karel_lang.visitor import Transformer, Visitor, children, iter_nodes, replace
from karel_lang.vocab import HPRL, LEAPS, Vocabulary, decode, encode, encode_batch, get_vocabulary
from karel_lang.world import Direction, World, random_world

__all__ = [
    "HPRL",
    "LEAPS",
    "Action",
    "ActionKind",
    "BatchMasker",
    "ComposedProgram",
    "DatasetSampler",
    "Direction",
    "If",
    "IfElse",
    "KarelError",
    "KarelSyntaxError",
    "KarelValueError",
    "KarelWorldError",
    "LelisSampler",
    "MaskState",
    "Node",
    "Not",
    "Perception",
    "PerceptionKind",
    "Program",
    "ProgramMetrics",
    "Repeat",
    "Semantics",
    "Transformer",
    "Visitor",
    "Vocabulary",
    "VocabularyError",
    "While",
    "World",
    "children",
    "decode",
    "encode",
    "encode_batch",
    "first_token_mask",
    "format_kworld",
    "get_vocabulary",
    "iter_nodes",
    "load_kworld",
    "measure",
    "parse",
    "parse_any",
    "parse_composed",
    "parse_kworld",
    "random_world",
    "replace",
    "save_kworld",
    "sequence_masks",
    "to_indented",
    "to_line",
    "to_tokens",
]
