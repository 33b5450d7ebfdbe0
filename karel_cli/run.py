"""`karel run`: run a program on a world and show what happened.

    karel run PROG.karel --world W.kworld [--semantics lelis|hprl|leaps] [--trace]
              [--gif OUT.gif] [--png OUT.png] [--max-calls N ...]

Prints the final world (ASCII), the counters and the termination reason; `--trace` also prints
every action and the state after it. The semantics start from a preset and any setting can be
overridden by its own flag (one flag per `Semantics` field, with that field's help).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from karel_cli.language import read_program_file
from karel_cli.world import read_world_file
from karel_lang.interpreter import RunResult, reference, run
from karel_lang.render import DEFAULT_CELL, render_ascii, render_gif, render_png
from karel_lang.semantics import PRESETS, Semantics
from karel_lang.world import World

__all__ = ["register", "semantics_from_args"]

ACTION_NAMES = ("move", "turnLeft", "turnRight", "pickMarker", "putMarker")
_SETTINGS = tuple(f.name for f in dataclasses.fields(Semantics) if f.init)


def semantics_from_args(args: argparse.Namespace) -> Semantics:
    """The `--semantics` preset with every setting flag that was given applied on top."""
    preset = Semantics.preset(args.semantics)
    changes = {name: getattr(args, name) for name in _SETTINGS if getattr(args, name) is not None}
    return preset.replace(**changes) if changes else preset


def _print_trace(start: World, result: RunResult) -> None:
    trace = result.trace
    assert trace is not None
    print("start")
    sys.stdout.write(render_ascii(start))
    for step, world in enumerate(trace.worlds()):
        reward = float(trace.rewards[step])
        extra = f" reward={reward:g}" if reward else ""
        program = f" program={int(trace.programs[step])}" if result.programs > 1 else ""
        print(f"step {step + 1}: {ACTION_NAMES[int(trace.actions[step])]}{program}{extra}")
        sys.stdout.write(render_ascii(world))


def _cmd_run(args: argparse.Namespace) -> int:
    program = read_program_file(args.program)
    start = read_world_file(args.world)
    semantics = semantics_from_args(args)
    want_trace = bool(args.trace or args.gif)
    runner = reference.run if args.reference else run
    result = runner(program, start, semantics, trace=want_trace)
    if args.trace:
        _print_trace(start, result)
        print("final")
    sys.stdout.write(render_ascii(result.world))
    print(result.summary())
    print(f"semantics: {args.semantics}: {semantics.describe()}")
    if args.png:
        render_png(result.world, args.png, cell=args.cell)
        print(f"wrote {args.png}")
    if args.gif:
        assert result.trace is not None
        worlds = [start, *result.trace.worlds()]
        if len(worlds) > args.max_frames:
            print(
                f"note: the trace has {len(worlds)} states; the GIF shows the first "
                f"{args.max_frames} (raise --max-frames to see more)"
            )
            worlds = worlds[: args.max_frames]
        render_gif(worlds, args.gif, fps=args.fps, cell=args.cell)
        print(f"wrote {args.gif} ({len(worlds)} frames)")
    return 0


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "run",
        help="run a program on a world",
        description="Run the program in PROGRAM on the world in --world; print the final world, "
        "the counters (actions, calls, sub-programs) and why the run ended.",
    )
    parser.add_argument("program", metavar="PROGRAM", help="program file ('-' = stdin)")
    parser.add_argument("--world", required=True, metavar="W.kworld", help="start state")
    parser.add_argument(
        "--semantics",
        choices=tuple(PRESETS),
        default="lelis",
        help="execution rules preset (default: lelis); the flags below override single settings",
    )
    parser.add_argument(
        "--trace", action="store_true", help="print every action and the state after it"
    )
    parser.add_argument("--png", metavar="OUT.png", help="draw the final world")
    parser.add_argument("--gif", metavar="OUT.gif", help="animate the start and every step")
    parser.add_argument(
        "--max-frames", type=_positive, default=1000, help="most GIF frames (default: 1000)"
    )
    parser.add_argument("--fps", type=float, default=4.0, help="GIF frames per second")
    parser.add_argument(
        "--cell", type=_positive, default=DEFAULT_CELL, help="pixels per cell in images"
    )
    parser.add_argument(
        "--reference",
        action="store_true",
        help="use the slow reference interpreter instead of the compiled core",
    )
    group = parser.add_argument_group("semantics settings (each overrides the preset's value)")
    for field in dataclasses.fields(Semantics):
        if not field.init:
            continue
        flag = "--" + field.name.replace("_", "-")
        help_text = field.metadata["help"]
        choices = field.metadata.get("choices")
        if field.name == "loop_detector":
            group.add_argument(
                flag, action=argparse.BooleanOptionalAction, default=None, help=help_text
            )
        elif choices is not None:
            group.add_argument(flag, choices=[str(c) for c in choices], help=help_text)
        else:
            group.add_argument(flag, type=_positive, metavar="N", help=help_text)
    parser.set_defaults(handler=_cmd_run)
