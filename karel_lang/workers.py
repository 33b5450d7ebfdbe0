"""A process pool for long jobs that stop cleanly when the driving process is interrupted.

Each job (a search seed, an experiment cell) checkpoints and stops on its first SIGINT or
SIGTERM, and stops at once on a second (`karel_lang.interrupts`). So a worker must receive
exactly one signal however the driver was stopped: by the terminal's Ctrl-C (which signals the
whole foreground process group), by `kill -INT PID` or `kill -TERM PID` of the driver alone, or
by `timeout`. The pool therefore

- starts each worker as a fresh interpreter (forkserver, else spawn), never a fork of the driver,
  whose torch and numba thread pools a forked child could wait on forever;
- moves each worker into its own process group, so the terminal's signal reaches the driver
  only;
- on an interrupt of the driver, sends each live worker one SIGTERM and marks the pool as
  stopping, so that a job already queued to a worker is refused instead of started;
- watches the driver from each worker: a worker whose driver is gone without stopping it (killed
  with SIGKILL, say) sends itself that one SIGTERM, so its job checkpoints and stops instead of
  running on as an orphan (its own process group shields it from the driver's group);
- never lets that signal kill a worker outright. A job's search loop handles it itself
  (`karel_lang.interrupts`); before the loop (a job setting up) the signal raises `Interrupted`;
  between jobs it is ignored: an idle worker waits for its next job holding the job queue's
  lock, and dying there would leave the lock taken and every other worker, and the driver's
  shutdown, waiting on it for ever (seen: `kill -INT` of `karel experiment run` hung with one
  worker blocked on that lock). The stopping pool refuses the next job, and the shutdown's
  sentinel ends the worker.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from contextlib import contextmanager
from types import FrameType
from typing import Any

from karel_lang.interrupts import Interrupted

__all__ = ["JobRefused", "WorkerPool", "pid_alive", "worker_pool"]

_stopping: Any = None  # in a worker: the pool's "stopping" event
_in_job = False  # in a worker: whether a job is running


class JobRefused(RuntimeError):
    """A queued job that a stopping pool did not start."""


def _start_worker(stopping: Any, driver: int) -> None:
    global _stopping
    os.setpgrp()
    _stopping = stopping
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _on_stop_signal)
    threading.Thread(target=_watch_driver, args=(driver,), name="driver-watch", daemon=True).start()


def pid_alive(pid: int) -> bool:
    """Whether process `pid` is running (a zombie, killed but not yet reaped, is not)."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False
    except (OSError, IndexError):  # no /proc here: ask the kernel whether the pid exists
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True


def _on_stop_signal(signum: int, frame: FrameType | None) -> None:
    """A worker's SIGINT/SIGTERM outside a job's search loop (see the module docstring)."""
    if _in_job:
        raise Interrupted(signum)  # a job setting up: nothing to save yet


def _watch_driver(driver: int, poll_seconds: float = 1.0, grace_seconds: float = 300.0) -> None:
    while pid_alive(driver):
        time.sleep(poll_seconds)
    if not _in_job:
        os._exit(128 + signal.SIGTERM)  # idle, and no driver will send it another job
    os.kill(os.getpid(), signal.SIGTERM)  # the job checkpoints after its current step
    time.sleep(grace_seconds)
    os._exit(128 + signal.SIGTERM)  # a job that never reached the end of its step


def _call(function: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    global _in_job
    if _stopping is not None and _stopping.is_set():
        raise JobRefused("not started: the run was interrupted")
    _in_job = True
    try:
        return function(*args)
    finally:
        _in_job = False


class WorkerPool:
    """The pool of `worker_pool()`: `submit` jobs (picklable top-level functions)."""

    def __init__(self, workers: int) -> None:
        methods = multiprocessing.get_all_start_methods()
        context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
        self._stopping = context.Event()
        self._pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=context,
            initializer=_start_worker, initargs=(self._stopping, os.getpid()),
        )  # fmt: skip

    def submit(self, function: Callable[..., Any], *args: Any) -> Future:
        return self._pool.submit(_call, function, args)

    def stop(self) -> None:
        """Ask each running job once to checkpoint and stop; refuse the queued ones."""
        self._stopping.set()
        # The executor keeps its processes in a private table: there is no public way to
        # signal them.
        for process in list(getattr(self._pool, "_processes", {}).values()):
            if process.is_alive():
                process.terminate()  # SIGTERM

    def shutdown(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def _raise_interrupted(signum: int, frame: FrameType | None) -> None:
    raise Interrupted(signum)


@contextmanager
def worker_pool(workers: int) -> Iterator[WorkerPool]:
    """A `WorkerPool` of `workers` processes for the block. Inside it SIGINT and SIGTERM of
    the driver raise `Interrupted`; leaving the block so stops the workers' jobs cleanly (each
    saves its checkpoint) before it propagates. SIGINT is handled even when the driver
    inherited it ignored (a command a script starts in the background): `kill -INT PID` then
    stops it as it stops `karel search`, whose loop handles both signals the same way."""
    pool = WorkerPool(workers)
    in_main_thread = threading.current_thread() is threading.main_thread()
    signals = (signal.SIGINT, signal.SIGTERM) if in_main_thread else ()
    previous = {signum: signal.signal(signum, _raise_interrupted) for signum in signals}
    try:
        yield pool
    except KeyboardInterrupt:
        pool.stop()
        raise
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        pool.shutdown()
