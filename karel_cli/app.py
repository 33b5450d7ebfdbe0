"""The one command-line entry point, `karel <subcommand>`.

Each command group is a module of this package that exposes `register(subparsers)`; this module
only assembles them. `main(argv) -> int` is what tests call.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from importlib import metadata

from karel_cli import (
    dataset,
    experiment,
    language,
    run,
    sample,
    search,
    tasks,
    tokens,
    vae,
    world,
)
from karel_cli.status import EXIT_BAD_INPUT
from karel_lang.errors import KarelError
from karel_lang.interrupts import Interrupted

__all__ = ["build_parser", "entry_point", "main"]

# Command groups, in the order `karel --help` lists them.
COMMAND_GROUPS = (language, world, run, sample, tokens, tasks, search, dataset, vae, experiment)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="karel",
        description="Programmatic reinforcement learning in the Karel domain: parse, run and "
        "synthesise Karel programs.",
    )
    parser.add_argument(
        "--version", action="version", version=f"%(prog)s {_version()}",
        help="print the version and exit",
    )  # fmt: skip
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for group in COMMAND_GROUPS:
        group.register(subparsers)
    for subparser in subparsers.choices.values():
        # Handlers (and main's error messages) reach their own subcommand's parser.
        subparser.set_defaults(parser=subparser)
    return parser


def _version() -> str:
    try:
        return metadata.version("karel-prl")
    except metadata.PackageNotFoundError:  # a source checkout that was never installed
        return "unknown (not installed)"


def main(argv: Sequence[str] | None = None) -> int:
    """Run `karel` with `argv` (default: the process arguments); returns the exit status."""
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # reported with the subcommand's usage, not the top-level one
        args.parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    try:
        return int(args.handler(args) or 0)
    except KarelError as error:
        print(f"karel {args.command}: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        # The reader went away (e.g. `karel eval ... | head`): stop quietly, as Unix tools do.
        sys.stderr.close()
        return 0
    except KeyboardInterrupt as error:
        print(f"karel {args.command}: interrupted", file=sys.stderr)
        return error.exit_status if isinstance(error, Interrupted) else 130


def entry_point() -> None:
    sys.exit(main())
