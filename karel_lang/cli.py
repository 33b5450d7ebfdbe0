"""The one command-line entry point, `karel <subcommand>`.

Each subcommand lives in a module of `karel_lang.commands` (or of `synth`/`rl`) that exposes
`register(subparsers)`; this module only assembles them. `main(argv) -> int` is what tests call.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from karel_lang.errors import KarelError

__all__ = ["build_parser", "entry_point", "main"]

# Modules that add subcommands, in the order `karel --help` lists them.
COMMAND_MODULES = (
    "karel_lang.commands.language",
    "karel_lang.commands.world",
    "karel_lang.commands.run",
    "karel_lang.commands.sample",
    "karel_lang.commands.tokens",
    "karel_lang.commands.tasks",
    "synth.commands",
    "synth.commands_dataset",
    "synth.commands_vae",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="karel",
        description="Programmatic reinforcement learning in the Karel domain: parse, run and "
        "synthesise Karel programs.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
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
    except KeyboardInterrupt:
        print(f"karel {args.command}: interrupted", file=sys.stderr)
        return 130


def entry_point() -> None:
    sys.exit(main())
