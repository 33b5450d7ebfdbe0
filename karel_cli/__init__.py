"""The `karel` command line: the top layer, above `karel_lang`, `synth` and `rl`.

`karel_cli.app` assembles the subcommands; each other module of this package is one command
group and exposes `register(subparsers)`. Nothing below this package imports it.
"""

from karel_cli.app import build_parser, entry_point, main

__all__ = ["build_parser", "entry_point", "main"]
