"""The worker pool's watch on its driver: an orphaned worker stops its job instead of running on."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from karel_lang.workers import pid_alive

WATCH = """
import signal, sys, threading, time
from karel_lang.workers import _watch_driver
got = []
signal.signal(signal.SIGTERM, lambda signum, frame: got.append(signum))
threading.Thread(target=_watch_driver, args=({pid}, 0.05, 2.0), daemon=True).start()
time.sleep(1.0)
print(got, flush=True)
time.sleep(30)  # the watch ends the process after its grace period
"""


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
