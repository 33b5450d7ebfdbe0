"""The one command-line entry point, `karel <subcommand>`.

Each command group is a module of this package that exposes `register(subparsers)`; this module
only assembles them. `main(argv) -> int` is what tests call.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from karel_cli import dataset, language, run, sample, search, tasks, tokens, vae, world
from karel_lang.errors import KarelError
from karel_lang.interrupts import Interrupted

__all__ = ["build_parser", "entry_point", "main"]

# Command groups, in the order `karel --help` lists them.
COMMAND_GROUPS = (language, world, run, sample, tokens, tasks, search, dataset, vae)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="karel",
        description="Programmatic reinforcement learning in the Karel domain: parse, run and "
        "synthesise Karel programs.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for group in COMMAND_GROUPS:
        group.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run `karel` with `argv` (default: the process arguments); returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except KarelError as error:
        print(f"karel {args.command}: error: {error}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader went away (e.g. `karel eval ... | head`): stop quietly, as Unix tools do.
        sys.stderr.close()
        return 0
    except KeyboardInterrupt as error:
        print(f"karel {args.command}: interrupted", file=sys.stderr)
        return error.exit_status if isinstance(error, Interrupted) else 130


def entry_point() -> None:
    sys.exit(main())
