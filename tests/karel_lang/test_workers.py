"""The worker pool: an orphaned worker stops its job instead of running on, and stopping the
pool ends every worker cleanly, an idle one included."""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import time

import pytest

from karel_lang.interrupts import Interrupted
from karel_lang.workers import pid_alive

WATCH = """
import signal, sys, threading, time
from karel_lang import workers
from karel_lang.workers import _watch_driver
workers._in_job = True  # a job is running
got = []
signal.signal(signal.SIGTERM, lambda signum, frame: got.append(signum))
threading.Thread(target=_watch_driver, args=({pid}, 0.05, 2.0), daemon=True).start()
time.sleep(1.0)
print(got, flush=True)
time.sleep(30)  # the watch ends the process after its grace period
"""


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_job_reaches_the_driver_intact(signum) -> None:
    """A job's Interrupted crosses the process boundary pickled; an exception that fails to
    unpickle breaks the driver's pool (which then kills its workers mid-lock)."""
    copy = pickle.loads(pickle.dumps(Interrupted(signum)))
    assert isinstance(copy, Interrupted) and copy.signum == signum
    assert copy.exit_status == 128 + signum


def test_a_process_is_alive_until_it_ends_and_a_zombie_is_not() -> None:
    assert pid_alive(os.getpid())
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    deadline = time.monotonic() + 30
    while pid_alive(child.pid) and time.monotonic() < deadline:  # exits, left unreaped: a zombie
        time.sleep(0.05)
    assert not pid_alive(child.pid)
    child.wait()
    assert not pid_alive(child.pid)


def test_a_worker_whose_driver_is_gone_signals_itself_once_then_exits() -> None:
    driver = subprocess.Popen([sys.executable, "-c", "pass"])
    driver.wait()  # the driver is gone
    worker = subprocess.run(
        [sys.executable, "-c", WATCH.format(pid=driver.pid)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert worker.stdout.strip() == f"[{int(signal.SIGTERM)}]", worker.stderr
    assert worker.returncode == 128 + signal.SIGTERM


def test_an_idle_worker_whose_driver_is_gone_exits_at_once() -> None:
    driver = subprocess.Popen([sys.executable, "-c", "pass"])
    driver.wait()
    idle = "from karel_lang.workers import _watch_driver\n_watch_driver({pid}, 0.05, 60.0)"
    worker = subprocess.run(
        [sys.executable, "-c", idle.format(pid=driver.pid)], capture_output=True, timeout=30
    )
    assert worker.returncode == 128 + signal.SIGTERM, worker.stderr


STOP_SCENARIO = """
import sys, time
from pathlib import Path
from karel_lang.interrupts import Interrupted, deferred_interrupts
from karel_lang.workers import worker_pool


def quick(started):
    # Returns only once the other job runs: so the two ran at once, on two started workers (a
    # worker still starting up, before its handlers are set, is not what this scenario tests).
    deadline = time.monotonic() + 120
    while not Path(started).exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    return "done"


def until_interrupted(started):
    with deferred_interrupts() as request:  # a job that stops at its next step once signalled
        Path(started).touch()
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            request.raise_if_requested()  # as a cell's search loop does once checkpointed
            time.sleep(0.02)
    return "ran out"


if __name__ == "__main__":
    started = Path(sys.argv[1])
    with worker_pool(2) as pool:
        first = pool.submit(quick, str(started))  # two jobs at once: two workers
        long = pool.submit(until_interrupted, str(started))
        assert first.result(timeout=120) == "done"
        deadline = time.monotonic() + 120
        while not started.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert started.exists(), "the long job never started"
        processes = list(pool._pool._processes.values())
        time.sleep(0.5)  # the other worker is back waiting for a job
        pool.stop()
        try:
            long.result(timeout=60)
        except Interrupted as stopped:  # the job's own exception, not a broken pool
            print("stopped", stopped.signum, len(processes), flush=True)
    print([process.exitcode for process in processes], flush=True)
"""


def test_stopping_the_pool_ends_a_busy_and_an_idle_worker_cleanly(tmp_path) -> None:
    """The stop signal reaches every worker; the idle one waits for a job holding the job
    queue's lock, and must not die there: the busy one, and the pool's shutdown, would then
    wait on that lock for ever (the scenario runs in its own process, so a hang fails)."""
    script = tmp_path / "scenario.py"
    script.write_text(STOP_SCENARIO, encoding="utf-8")
    try:
        run = subprocess.run(
            [sys.executable, str(script), str(tmp_path / "started")],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        pytest.fail("stopping the pool hung: a worker died holding the job queue's lock")
    assert run.returncode == 0, run.stderr
    assert run.stdout.splitlines() == [f"stopped {int(signal.SIGTERM)} 2", "[0, 0]"], run.stderr
