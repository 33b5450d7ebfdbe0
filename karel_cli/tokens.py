"""`karel tokens`: a program file as vocabulary ids (what datasets and checkpoints store)."""

from __future__ import annotations

import argparse
import sys

from karel_cli.language import read_program_file
from karel_lang.ast import ComposedProgram
from karel_lang.config import positive_int
from karel_lang.vocab import VOCABULARIES, encode

__all__ = ["register"]


def _cmd_tokens(args: argparse.Namespace) -> int:
    program = read_program_file(args.file)
    programs = program.programs if isinstance(program, ComposedProgram) else (program,)
    for part in programs:
        ids = encode(part, args.vocab, length=args.length)
        sys.stdout.write(" ".join(str(i) for i in ids.tolist()) + "\n")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "tokens",
        help="print a program's token ids",
        description="Print the token ids of the program in FILE, space-separated, in the "
        "index order of the chosen vocabulary (one line per program of a composed file). "
        "A repeat count the vocabulary cannot express is an error.",
    )
    parser.add_argument("file", metavar="FILE", help="program file ('-' = stdin)")
    parser.add_argument(
        "--vocab",
        choices=tuple(VOCABULARIES),
        default="hprl",
        help="hprl: 35 classes, R=2..5 (default); leaps: 51 classes, R=0..19",
    )
    parser.add_argument(
        "--length",
        type=positive_int,
        default=None,
        metavar="N",
        help="pad each line with <pad> ids to N tokens (error if a program is longer)",
    )
    parser.set_defaults(handler=_cmd_tokens)
