"""`karel search` never loses work: existing runs are refused, interrupts checkpoint, groups
resume, and --resume refuses flags it would ignore."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from dataclasses import dataclass

import pytest

from karel_cli import main
from karel_lang import Action, ActionKind, Program, parse
from karel_lang.config import option
from karel_lang.interrupts import Interrupted, deferred_interrupts
from synth.api import SearchProblem, Strategy
from synth.registry import scoped_registry
from synth.runner import BEST_FILE, CHECKPOINT_FILE, RESULT_FILE, RunSpec, run_search


def _search(out, *extra: str) -> list[str]:
    return ["search", "--task", "StairClimber", "--suite", "lelis", "--method", "random",
            "--budget", "200", "--out", str(out), "--no-progress", *extra]  # fmt: skip


def test_an_existing_run_is_refused_unless_forced(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    assert main(_search(out, "--seed", "1")) == 0
    first = (out / RESULT_FILE).read_text()
    capsys.readouterr()
    assert main(_search(out, "--seed", "2")) == 2
    err = capsys.readouterr().err
    assert "already holds a run" in err and "--resume" in err and "--force" in err
    assert (out / RESULT_FILE).read_text() == first  # untouched
    assert main(_search(out, "--seed", "2", "--force")) == 0
    assert json.loads((out / RESULT_FILE).read_text())["seed"] == 2


def test_resume_refuses_flags_it_would_ignore(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    spec = RunSpec("hc", SearchProblem("DoorKey", "lelis"), 1500, 4, {"k": 30})
    from rl.evaluate import Evaluator

    run_search(spec, Evaluator("DoorKey", "lelis"), out_dir=out, progress=False,
               stop_after_steps=2)  # fmt: skip
    assert main(["search", "--resume", str(out), "--budget", "99", "--k", "5"]) == 2
    err = capsys.readouterr().err
    assert "--budget" in err and "--k" in err and "checkpoint" in err
    assert (out / CHECKPOINT_FILE).exists()


def test_a_seed_group_resumes_without_recomputing_finished_seeds(tmp_path, capsys) -> None:
    out = tmp_path / "group"
    assert main(_search(out, "--seeds", "1-3", "--workers", "2", "--json")) == 0
    whole = json.loads(capsys.readouterr().out)
    kept = (out / "seed_1" / RESULT_FILE).stat().st_mtime_ns
    # As if the group had been stopped before seed 3 ran and before the summary was written.
    for path in (out / "seed_3").iterdir():
        path.unlink()
    (out / "summary.json").unlink()
    assert main(["search", "--resume", str(out), "--json"]) == 0
    resumed = json.loads(capsys.readouterr().out)
    assert (out / "seed_1" / RESULT_FILE).stat().st_mtime_ns == kept
    assert [r["seed"] for r in resumed["results"]] == [1, 2, 3]
    strip = [
        {k: v for k, v in r.items() if k not in ("wall_time", "spec")} for r in whole["results"]
    ]
    again = [
        {k: v for k, v in r.items() if k not in ("wall_time", "spec")} for r in resumed["results"]
    ]
    assert strip == again
    assert json.loads((out / "summary.json").read_text())["seeds"] == [1, 2, 3]


_MOVES = tuple(Action(ActionKind.MOVE) for _ in range(8))


class _SlowCounter(Strategy):
    """Evaluates ever longer move sequences, a few milliseconds per step."""

    name = "test-slow-counter"

    @dataclass(frozen=True)
    class Config:
        pause: float = option(0.005, "seconds per step")

    def start(self) -> None:
        self.length = 0

    def step(self) -> None:
        time.sleep(self.config.pause)
        self.length = self.length % 8 + 1
        self.evaluate(
            Program(
                _MOVES[: self.length] + (Action(ActionKind.TURN_LEFT),) * self.rng.integers(1, 50)
            )
        )

    def state_dict(self) -> dict:
        return {"length": self.length}

    def load_state_dict(self, state: dict) -> None:
        self.length = state["length"]


def _score(program: Program) -> float:
    return min(0.99, len(program.body) / 100)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_checkpoints_the_run_and_resume_ends_as_uninterrupted(tmp_path, signum) -> None:
    with scoped_registry() as registry:
        registry.register(_SlowCounter)
        spec = RunSpec("test-slow-counter", SearchProblem("toy", "none"), 400, 7, {})
        whole = run_search(spec, _score, progress=False)
        out = tmp_path / "run"
        timer = threading.Timer(0.4, os.kill, (os.getpid(), signum))
        timer.start()
        with pytest.raises(Interrupted) as stopped:
            run_search(spec, _score, out_dir=out, progress=False, checkpoint_seconds=1e9)
        timer.join()
        assert stopped.value.exit_status == 128 + signum
        checkpoint = json.loads((out / CHECKPOINT_FILE).read_text())
        assert checkpoint["evaluator"]["evaluations"] > 10  # the work up to the signal is kept
        assert parse((out / BEST_FILE).read_text())  # and the best program so far
        resumed = run_search(spec, _score, out_dir=out, resume=True, progress=False)
        assert resumed.history == whole.history and resumed.evaluations == whole.evaluations


def test_a_second_signal_stops_at_once() -> None:
    with pytest.raises(Interrupted), deferred_interrupts() as request:
        os.kill(os.getpid(), signal.SIGTERM)
        assert request.requested  # the first one is only recorded
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1)  # not reached: the second signal raises
        pytest.fail("the second signal did not raise")


@pytest.mark.parametrize(
    "damage",
    [
        lambda cp: b"\x00\xff\x13garbage",
        lambda cp: json.dumps([1, 2, 3]).encode(),
        lambda cp: json.dumps({**cp, "rng": 5}).encode(),
        lambda cp: json.dumps({**cp, "evaluator": {"evaluations": "many"}}).encode(),
        lambda cp: json.dumps({**cp, "spec": {"method": "hc"}}).encode(),
        lambda cp: json.dumps({**cp, "wall_time": None}).encode(),
    ],
)
def test_a_damaged_checkpoint_is_a_one_line_error(tmp_path, capsys, damage) -> None:
    from rl.evaluate import Evaluator

    out = tmp_path / "run"
    spec = RunSpec("hc", SearchProblem("DoorKey", "lelis"), 1500, 4, {"k": 30})
    run_search(spec, Evaluator("DoorKey", "lelis"), out_dir=out, progress=False,
               stop_after_steps=2)  # fmt: skip
    path = out / CHECKPOINT_FILE
    path.write_bytes(damage(json.loads(path.read_text())))
    assert main(["search", "--resume", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("karel search: error: ") and len(err.strip().splitlines()) == 1


def _sigint_as_in_a_terminal() -> None:
    """The command's SIGINT disposition, set in the child before it starts (`preexec_fn`).

    A shell without job control starts background commands with SIGINT ignored, and Python
    then installs no KeyboardInterrupt handler; the command gets SIGINT's default, as a
    terminal's foreground job has, however the tests were launched."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize(
    ("target", "signum"),
    [("driver", signal.SIGINT), ("driver", signal.SIGTERM), ("group", signal.SIGINT)],
)
def test_a_signal_checkpoints_a_seed_groups_running_seed(tmp_path, target, signum) -> None:
    """`kill -INT PID` / `kill -TERM PID` of `karel search --seeds`, or a terminal's Ctrl-C
    (SIGINT to the whole process group): the running seed gets one request, finishes its step
    and saves a checkpoint of the work done so far, queued seeds never start, exit 128 + N."""
    import subprocess
    import sys

    out = tmp_path / "group"
    command = [sys.executable, "-m", "karel_cli", "search", "--task", "DoorKey", "--suite",
               "lelis", "--method", "hc", "--budget", "1000000", "--seeds", "0-2",
               "--workers", "1", "--out", str(out), "--no-progress"]  # fmt: skip
    driver = subprocess.Popen(command, stderr=subprocess.PIPE, text=True, start_new_session=True,
                              preexec_fn=_sigint_as_in_a_terminal)  # fmt: skip
    checkpoint = out / "seed_0" / CHECKPOINT_FILE
    deadline = time.monotonic() + 180
    while not checkpoint.exists() and driver.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert checkpoint.exists(), "the first seed never started"
    started = json.loads(checkpoint.read_text())["evaluator"]["evaluations"]
    time.sleep(3)  # some work past the first checkpoint (the next periodic one is 30 s away)
    if target == "driver":
        os.kill(driver.pid, signum)
    else:
        os.killpg(driver.pid, signum)
    try:
        _, err = driver.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(driver.pid, signal.SIGKILL)
        pytest.fail("the driver did not stop within 60 s of the signal")
    assert driver.returncode == 128 + signum, err
    # A worker that got two signals would have stopped at once, keeping the first checkpoint.
    assert json.loads(checkpoint.read_text())["evaluator"]["evaluations"] > started
    assert not (out / "seed_0" / RESULT_FILE).exists()
    assert not (out / "seed_1" / CHECKPOINT_FILE).exists()
    assert not (out / "seed_2" / CHECKPOINT_FILE).exists()
