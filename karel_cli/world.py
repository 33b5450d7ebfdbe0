"""`karel world show|check|random`: look at, validate and generate `.kworld` files."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from karel_cli.language import check_files, read_text_file
from karel_lang.config import non_negative_int
from karel_lang.kworld import format_kworld, parse_kworld, save_kworld
from karel_lang.render import DEFAULT_CELL, render_ascii, render_png
from karel_lang.world import World, random_world

__all__ = ["read_world_file", "register"]


def read_world_file(path: str) -> World:
    """Parse the `.kworld` file at `path` (`-` = standard input); errors carry the file name."""
    return parse_kworld(read_text_file(path), filename="<stdin>" if path == "-" else path)


def _cmd_show(args: argparse.Namespace) -> int:
    world = read_world_file(args.file)
    sys.stdout.write(render_ascii(world))
    if args.png:
        render_png(world, args.png, cell=args.cell)
        print(f"wrote {args.png}")
    return 0


def _cmd_check(args: argparse.Namespace) -> int:
    def describe(path: str, world: World) -> str:
        height, width = world.shape
        return f"{path}: ok: {height}×{width}, agent at ({world.row}, {world.col})"

    return check_files(
        args.files, read_world_file, quiet=args.quiet, describe=describe if args.verbose else None
    )


def _cmd_random(args: argparse.Namespace) -> int:
    world = random_world(
        np.random.default_rng(args.seed),
        args.height,
        args.width,
        wall_prob=args.wall_prob,
        marker_prob=args.marker_prob,
        max_markers=args.max_markers,
        border=not args.no_border,
    )
    if args.output:
        save_kworld(world, args.output)
        print(f"wrote {args.output}")
    else:
        sys.stdout.write(format_kworld(world, framed=True))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "world",
        help="show, check or generate .kworld world files",
        description="Work with .kworld files (format: karel_lang.kworld). 'show' prints a "
        "terminal view and can draw a PNG; 'check' validates files; 'random' samples a world.",
    )
    actions = parser.add_subparsers(dest="world_command", metavar="ACTION", required=True)

    show = actions.add_parser("show", help="print a world; optionally draw it as PNG")
    show.add_argument("file", metavar="FILE", help=".kworld file ('-' = stdin)")
    show.add_argument("--png", metavar="OUT.png", help="also draw the world to this PNG file")
    show.add_argument(
        "--cell", type=int, default=DEFAULT_CELL, help=f"pixels per cell (default {DEFAULT_CELL})"
    )
    show.set_defaults(handler=_cmd_show)

    check = actions.add_parser(
        "check",
        help="validate world files",
        description="Parse each FILE; print FILE:LINE:COL: message for every invalid one. "
        "Exit status 1 if any file is invalid, 0 if all are valid.",
    )
    check.add_argument("files", nargs="+", metavar="FILE", help=".kworld files ('-' = stdin)")
    check.add_argument("-q", "--quiet", action="store_true", help="omit the caret context")
    check.add_argument("-v", "--verbose", action="store_true", help="also report valid files")
    check.set_defaults(handler=_cmd_check)

    rand = actions.add_parser(
        "random",
        help="sample a random world",
        description="Sample a world the way HPRL's dataset generator samples demonstration "
        "states (SPEC §4): border walls, interior walls and single markers with the given "
        "probabilities, a random free agent cell and direction.",
    )
    rand.add_argument("--height", type=int, default=8, help="rows (default 8)")
    rand.add_argument("--width", type=int, default=8, help="columns (default 8)")
    rand.add_argument(
        "--seed", type=non_negative_int, default=0, help="numpy default_rng seed (default 0)"
    )
    rand.add_argument("--wall-prob", type=float, default=0.15, help="wall probability per cell")
    rand.add_argument("--marker-prob", type=float, default=0.15, help="marker probability")
    rand.add_argument(
        "--max-markers", type=int, default=1, help="marked cells get 1..N markers (default 1)"
    )
    rand.add_argument("--no-border", action="store_true", help="do not wall the border")
    rand.add_argument("-o", "--output", metavar="OUT.kworld", help="write here, not to stdout")
    rand.set_defaults(handler=_cmd_random)
