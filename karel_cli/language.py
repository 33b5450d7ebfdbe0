"""`karel parse`, `karel fmt`: the language subcommands."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from karel_cli.status import EXIT_BAD_INPUT, EXIT_CHECK_FAILED, EXIT_OK
from karel_lang.errors import KarelError, KarelSyntaxError, KarelWorldError
from karel_lang.fileio import atomic_write_text
from karel_lang.lexer import blank_comments
from karel_lang.parser import parse_any
from karel_lang.printer import to_indented, to_line

__all__ = ["check_files", "read_program_file", "register"]

T = TypeVar("T")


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


def check_files(
    paths: list[str],
    read: Callable[[str], T],
    *,
    quiet: bool,
    describe: Callable[[str, T], str] | None = None,
) -> int:
    """Read every path with `read`; print `FILE:LINE:COL: message` (and the caret context
    unless `quiet`) for each bad one and `describe(path, value)` for each good one, if given.
    Exit status 2 when any file is bad (`karel parse`, `karel world check`)."""
    status = EXIT_OK
    for path in paths:
        try:
            value = read(path)
        except (KarelSyntaxError, KarelWorldError) as error:
            print(f"{error.location()}: {error.message}")
            if error.context and not quiet:
                print(error.context)
            status = EXIT_BAD_INPUT
            continue
        except KarelError as error:
            print(str(error))
            status = EXIT_BAD_INPUT
            continue
        if describe is not None:
            print(describe(path, value))
    return status


def _cmd_parse(args: argparse.Namespace) -> int:
    describe = (lambda path, program: f"{path}: ok: {to_line(program)}") if args.verbose else None
    return check_files(args.files, read_program_file, quiet=args.quiet, describe=describe)


def _cmd_fmt(args: argparse.Namespace) -> int:
    if (args.check or args.write) and "-" in args.files:
        raise KarelError("--check and --write work on files, not on standard input ('-')")
    if args.check and args.write:
        raise KarelError("give --check or --write, not both")
    unformatted = []
    for path in args.files:
        program = read_program_file(path)
        text = to_line(program) + "\n" if args.style == "line" else to_indented(program)
        if not (args.check or args.write):
            sys.stdout.write(text)
        elif (original := read_text_file(path)) != text:
            if blank_comments(original) != original:
                raise KarelError(
                    f"{path} has comments, which the printer does not keep (they are not part "
                    "of the program): --check and --write leave such files alone"
                )
            unformatted.append(path)
            if args.write:
                atomic_write_text(Path(path), text)
    for path in unformatted:
        print(f"{'reformatted' if args.write else 'would reformat'} {path}")
    if args.check and unformatted:
        return EXIT_CHECK_FAILED
    return EXIT_OK


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "parse",
        help="check that program files parse",
        description="Parse each FILE; print FILE:LINE:COL: message for every invalid one. "
        "Exit status 2 if any file is invalid, 0 if all are valid.",
    )
    parser.add_argument("files", nargs="+", metavar="FILE", help="program files ('-' = stdin)")
    parser.add_argument("-q", "--quiet", action="store_true", help="omit the caret context")
    parser.add_argument(
        "-v", "--verbose", action="store_true", help="also print each valid program in line form"
    )
    parser.set_defaults(handler=_cmd_parse)

    parser = subparsers.add_parser(
        "fmt",
        help="pretty-print programs, or check or rewrite their layout",
        description="Print the program in each FILE in the canonical one-line form or "
        "indented; with --check, list the files not in that form (exit status 1 if any); "
        "with --write, rewrite them in place (atomically). Comments (# to the end of the line) "
        "are not part of the program: the printed form has none, and --check/--write refuse "
        "files that have some.",
    )
    parser.add_argument("files", nargs="+", metavar="FILE", help="program files ('-' = stdin)")
    parser.add_argument(
        "--check", action="store_true", help="change nothing; exit 1 if a file would change"
    )
    parser.add_argument("--write", action="store_true", help="rewrite the files in place")
    parser.add_argument(
        "--style",
        choices=("line", "indent"),
        default="indent",
        help="line: single-space token form the reference parsers accept; indent: the paper's "
        "layout (default)",
    )
    parser.set_defaults(handler=_cmd_fmt)
