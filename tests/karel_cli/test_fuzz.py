"""Every subcommand, driven with random flags and random or damaged files: never a traceback,
never a hang, and never exit status 0 when an input it reads is broken.

The flags come from the parser itself (so a new option is fuzzed without editing this file);
values are drawn per option kind: numbers in and out of range, malformed numbers, choices
and bogus choices, input files that are good, damaged, binary, empty, folders or missing, and
output paths that are fresh, a folder, unwritable (`/dev/full`) or under a missing folder.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from karel_cli import build_parser, main

SECONDS_PER_CASE = 90

# Options whose value is a path the command writes (everything else that takes a path reads).
OUTPUT_DESTS = {"out", "output", "png", "gif", "json_path", "tensorboard"}
INPUT_DESTS = {"files", "file", "program", "world", "batch", "directory", "data", "model", "resume"}
NUMBER_TYPES = {"int", "float", "positive_int", "_positive", "_count", "_checked", "convert"}

GOOD_NUMBERS = ["1", "2", "3"]
ODD_NUMBERS = ["0", "-1", "-7", "0.5"]
HUGE = "1000000000000"
# Options that size the work itself: a huge value there is a long run the user asked for,
# not a hang, so they only get small and invalid values.
WORK_DESTS = {"n", "budget", "epochs", "samples", "batch", "population", "elites", "k",
              "max_iterations", "decay_iterations", "restart_after", "demos", "max_tries",
              "max_calls", "max_actions", "train_programs", "validation_programs", "programs",
              "chunk_size", "lag", "max_states", "min_states", "start_k", "end_k", "seeds",
              "batch_size", "eval_batch", "hidden", "latent", "compressed", "executor_hidden",
              "token_limit", "max_depth", "max_nesting", "max_sequence", "max_tokens"}  # fmt: skip
MALFORMED = ["x", "", "1e", "nan", "--", "٣"]


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    found: dict[str, argparse.ArgumentParser] = {}
    stack = [("", parser)]
    while stack:
        prefix, current = stack.pop()
        for action in current._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    stack.append((f"{prefix} {name}".strip(), sub))
                break
        else:
            if prefix:
                found[prefix] = current
    return found


SUBCOMMANDS = _subcommands()


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, list[str]]:
    """Input and output paths, good and broken, shared by every case (inputs are read-only:
    outputs never point at them)."""
    root = tmp_path_factory.mktemp("fuzz")
    good_program = root / "good.karel"
    good_program.write_text("DEF run m( WHILE c( frontIsClear c) w( move w) turnLeft m)\n")
    bad_program = root / "bad.karel"
    bad_program.write_text("DEF run m( WHILE c( w( move m)\n")
    binary = root / "binary.bin"
    binary.write_bytes(os.urandom(512))
    empty = root / "empty"
    empty.write_bytes(b"")
    world = root / "good.kworld"
    world.write_text("|*****|\n|*>1 *|\n|*****|\n")
    folder = root / "folder"
    folder.mkdir()
    damaged_run = root / "damaged-run"
    damaged_run.mkdir()
    (damaged_run / "checkpoint.json").write_bytes(b"\x00\x01{")
    (damaged_run / "group.json").write_text('{"spec": 3, "seeds": "x"}')
    damaged_model = root / "damaged-model"
    damaged_model.mkdir()
    (damaged_model / "model.pt").write_bytes(os.urandom(256))
    (damaged_model / "config.json").write_text("{")
    damaged_data = root / "damaged-data"
    damaged_data.mkdir()
    (damaged_data / "programs.txt").write_text("DEF run m( move m)\n")
    (damaged_data / "chunk_000000.hdf5").write_bytes(b"\x89HDF\r\n\x1a\n" + os.urandom(64))
    inputs = [str(p) for p in (good_program, bad_program, binary, empty, world, folder,
                               damaged_run, damaged_model, damaged_data)]  # fmt: skip
    inputs.append(str(root / "missing.karel"))
    outputs_root = root / "outputs"
    outputs_root.mkdir()
    # Every case runs in here: outputs with a default relative path (`experiment report`'s
    # `report/`, ...) must not land in the checkout the tests run from.
    working = root / "cwd"
    working.mkdir()
    return {
        "inputs": inputs, "outputs_root": [str(outputs_root)], "root": [str(root)],
        "cwd": [str(working)],
    }  # fmt: skip


def _value_for(action: argparse.Action, data, files: dict[str, list[str]]) -> str:
    dest = action.dest
    if dest == "json" and action.nargs != 0:
        dest = "json_path"
    if dest in OUTPUT_DESTS:
        kind = data.draw(st.sampled_from(["fresh", "folder", "full", "missing-parent"]))
        base = Path(files["outputs_root"][0])
        if kind == "fresh":
            return str(base / f"out-{data.draw(st.integers(0, 10**9))}")
        if kind == "folder":
            return str(base)
        if kind == "full":
            return "/dev/full"
        return str(base / "no" / "such" / "x.out")
    if dest in INPUT_DESTS:
        return data.draw(st.sampled_from(files["inputs"]))
    if action.choices:
        return data.draw(st.sampled_from([*map(str, action.choices), "bogus"]))
    type_name = getattr(action.type, "__name__", "")
    if type_name in NUMBER_TYPES or dest in ("seed", "seeds", "n"):
        huge = [] if dest in WORK_DESTS else [HUGE]
        return data.draw(st.sampled_from(GOOD_NUMBERS + ODD_NUMBERS + huge + MALFORMED))
    return data.draw(st.sampled_from(["Maze", "lelis", "hprl", "x", "", "1-3", "a=b", "∞"]))


def _argv(command: str, data, files: dict[str, list[str]]) -> tuple[list[str], list[str]]:
    """A command line for `command`, and the values given to its positional arguments."""
    parser = SUBCOMMANDS[command]
    argv = command.split()
    positionals: list[str] = []
    for action in parser._actions:
        if action.dest in ("help", "version") or isinstance(action, argparse._HelpAction):
            continue
        required = action.required or (not action.option_strings and action.nargs != "?")
        if not required and not data.draw(st.booleans()):
            continue
        if not action.option_strings:
            positionals.append(_value_for(action, data, files))
            argv.append(positionals[-1])
            continue
        flag = data.draw(st.sampled_from(action.option_strings))
        if action.nargs == 0:
            argv.append(flag)
        else:
            argv += [flag, _value_for(action, data, files)]
    return argv, positionals


class _Hang(Exception):
    pass


def _on_alarm(signum, frame):
    raise _Hang


@settings(
    max_examples=int(os.environ.get("KAREL_FUZZ_EXAMPLES", "120")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(command=st.sampled_from(sorted(SUBCOMMANDS)), data=st.data())
def test_no_traceback_no_hang(command: str, data, files, capsys, monkeypatch) -> None:
    argv, positionals = _argv(command, data, files)
    monkeypatch.chdir(files["cwd"][0])
    if "--workers" in argv:  # worker pools are tested elsewhere; one process keeps this fast
        argv[argv.index("--workers") + 1] = "1"
    previous = signal.signal(signal.SIGALRM, _on_alarm)
    signal.alarm(SECONDS_PER_CASE)
    try:
        status = main(argv)
    except SystemExit as stop:  # argparse: usage errors exit 2, --help exits 0
        status = stop.code
    except _Hang:
        pytest.fail(f"karel {' '.join(argv)} ran past {SECONDS_PER_CASE} s")
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
        for folder in (files["outputs_root"][0], files["cwd"][0]):
            shutil.rmtree(folder, ignore_errors=True)
            Path(folder).mkdir(exist_ok=True)
    captured = capsys.readouterr()
    if os.environ.get("KAREL_FUZZ_LOG"):
        with open(os.environ["KAREL_FUZZ_LOG"], "a") as log:
            log.write(f"{status} {argv}\n")
    assert "Traceback" not in captured.err + captured.out, argv
    assert isinstance(status, int), argv
    # Commands whose positional argument is a file they must read: a broken one is an error.
    reads = {"parse": ".karel", "fmt": ".karel", "tokens": ".karel", "run": ".karel",
             "world check": ".kworld", "world show": ".kworld"}  # fmt: skip
    if command in reads and positionals:
        good = [f for f in files["inputs"] if Path(f).name == f"good{reads[command]}"]
        if positionals[0] not in good:
            assert status != 0, f"karel {' '.join(argv)} accepted a broken input"
