"""`karel sample`: random programs from the dataset (LEAPS/HPRL) or the lelis sampler."""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Callable

from karel_lang.ast import Program
from karel_lang.config import non_negative_int
from karel_lang.errors import KarelValueError
from karel_lang.printer import to_indented, to_line
from karel_lang.samplers import FRESH_MAX_DEPTH, FRESH_MAX_SEQ, DatasetSampler, LelisSampler

__all__ = ["register"]


def _cmd_sample(args: argparse.Namespace) -> int:
    draw: Callable[[], Program]
    if args.sampler == "dataset":
        draw = DatasetSampler(args.vocab or "hprl", seed=args.seed).program
    else:
        if args.vocab == "hprl":
            raise KarelValueError(
                "the lelis sampler draws repeat counts 0..19, which the hprl vocabulary cannot "
                "express (it has R=2..5); use --vocab leaps or --sampler dataset"
            )
        lelis = LelisSampler(seed=args.seed)
        draw = functools.partial(lelis.program, FRESH_MAX_DEPTH, FRESH_MAX_SEQ)

    out = sys.stdout
    for i in range(args.n):
        program = draw()
        if args.style == "line":
            out.write(to_line(program) + "\n")
        else:
            out.write(("\n" if i else "") + to_indented(program))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "sample",
        help="print random programs",
        description="Print N random programs, one per line (--style indent: indented, separated "
        "by blank lines). The same --seed always gives the same programs.",
    )
    parser.add_argument(
        "--sampler",
        choices=("dataset", "lelis"),
        default="dataset",
        help="dataset: the LEAPS/HPRL dataset sampler (default); lelis: the hill-climbing "
        "sampler's fresh programs (depth <= 4, sequences <= 6)",
    )
    parser.add_argument(
        "-n", type=non_negative_int, default=10, metavar="N", help="how many (default 10)"
    )
    parser.add_argument("--seed", type=non_negative_int, default=0, help="random seed (default 0)")
    parser.add_argument(
        "--vocab",
        choices=("hprl", "leaps"),
        default=None,
        help="dataset sampler: probabilities and repeat counts of this vocabulary (default hprl: "
        "R=2..5; leaps: R=0..19); lelis sampler: only leaps fits its counts",
    )
    parser.add_argument(
        "--style",
        choices=("line", "indent"),
        default="line",
        help="line: one program per line (default); indent: the paper's layout",
    )
    parser.set_defaults(handler=_cmd_sample)
