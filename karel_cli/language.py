"""`karel parse`, `karel fmt`: the language subcommands."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from karel_lang.errors import KarelError, KarelSyntaxError
from karel_lang.parser import parse_any
from karel_lang.printer import to_indented, to_line

__all__ = ["read_program_file", "register"]


def read_text_file(path: str) -> str:
    """The UTF-8 text of `path` (`-` for standard input), or a KarelError saying what is wrong."""
    if path == "-":
        return sys.stdin.read()
    try:
        data = Path(path).read_bytes()
    except OSError as error:
        raise KarelError(f"{path}: cannot read: {error.strerror}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise KarelError(f"{path}: not UTF-8 text (byte {error.start})") from None


def read_program_file(path: str):
    """Parse the program file at `path`; syntax errors carry the file name."""
    text = read_text_file(path)
    try:
        return parse_any(text, filename=path)
    except KarelSyntaxError as error:
        raise error.with_filename(path) from None


def _cmd_parse(args: argparse.Namespace) -> int:
    status = 0
    for path in args.files:
        try:
            program = read_program_file(path)
        except KarelSyntaxError as error:
            print(f"{error.location()}: {error.message}")
            if not args.quiet:
                print(error.context)
            status = 1
            continue
        except KarelError as error:
            print(str(error))
            status = 1
            continue
        if args.verbose:
            print(f"{path}: ok: {to_line(program)}")
    return status


def _cmd_fmt(args: argparse.Namespace) -> int:
    program = read_program_file(args.file)
    text = to_line(program) + "\n" if args.style == "line" else to_indented(program)
    sys.stdout.write(text)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "parse",
        help="check that program files parse",
        description="Parse each FILE; print FILE:LINE:COL: message for every invalid one. "
        "Exit status 1 if any file is invalid, 0 if all are valid.",
    )
    parser.add_argument("files", nargs="+", metavar="FILE", help="program files ('-' = stdin)")
    parser.add_argument("-q", "--quiet", action="store_true", help="omit the caret context")
    parser.add_argument(
        "-v", "--verbose", action="store_true", help="also print each valid program in line form"
    )
    parser.set_defaults(handler=_cmd_parse)

    parser = subparsers.add_parser(
        "fmt",
        help="pretty-print a program",
        description="Print the program in FILE in the canonical one-line form or indented.",
    )
    parser.add_argument("file", metavar="FILE", help="program file ('-' = stdin)")
    parser.add_argument(
        "--style",
        choices=("line", "indent"),
        default="indent",
        help="line: single-space token form the reference parsers accept; indent: the paper's "
        "layout (default)",
    )
    parser.set_defaults(handler=_cmd_fmt)
