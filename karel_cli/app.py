"""The one command-line entry point, `karel <subcommand>`.

Each command group is a module of this package that exposes `register(subparsers)`; this module
only assembles them. `main(argv) -> int` is what tests call.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from importlib import metadata

import shtab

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
    loudness = parser.add_mutually_exclusive_group()
    loudness.add_argument(
        "-v", "--verbose", action="store_true",
        help="also log debugging detail (before the command: karel -v search ...)",
    )  # fmt: skip
    loudness.add_argument(
        "-q", "--quiet", action="store_true",
        help="log only warnings and errors, and show no progress bars",
    )  # fmt: skip
    shtab.add_argument_to(
        parser, ["--print-completion"],
        help="print a shell completion script: karel --print-completion bash > "
        "~/.local/share/bash-completion/completions/karel (or zsh, tcsh)",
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
    _configure_logging(args)
    bars = os.environ.get("TQDM_DISABLE")
    if args.quiet:
        os.environ["TQDM_DISABLE"] = "1"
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
    finally:  # in-process callers (tests, notebooks) get their environment back
        if bars is None:
            os.environ.pop("TQDM_DISABLE", None)
        else:
            os.environ["TQDM_DISABLE"] = bars


def _configure_logging(args: argparse.Namespace) -> None:
    """Status lines go through `logging` to stderr: INFO by default, DEBUG with -v, WARNING
    with -q (which also turns every progress bar off, through tqdm's TQDM_DISABLE)."""
    level = logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(f"karel {args.command}: %(message)s"))
    root = logging.getLogger("karel_cli")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


def entry_point() -> None:
    sys.exit(main())
