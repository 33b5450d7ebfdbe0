"""Stopping long work cleanly on Ctrl-C (SIGINT) and SIGTERM (how `timeout` and clusters stop).

Inside `deferred_interrupts()`, the first SIGINT or SIGTERM only records the request: the loop
finishes the unit of work it is in, saves what it has (a checkpoint taken between units is
consistent, so a resumed run continues exactly), and then calls `raise_if_requested()`, which
raises `Interrupted`. A second signal raises at once, for a loop that does not stop. Outside the
main thread (where Python cannot install handlers) the block changes nothing.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["InterruptRequest", "Interrupted", "deferred_interrupts"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """Work stopped by a signal, after saving what it had; `exit_status` is 128 + signal."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    def __reduce__(self) -> tuple[type[Interrupted], tuple[int]]:
        # A worker's job sends it to the driver pickled; by default the pickle would call
        # Interrupted("SIGTERM"), which fails, and the driver's pool would then break.
        return (Interrupted, (self.signum,))

    @property
    def exit_status(self) -> int:
        return 128 + self.signum


class InterruptRequest:
    """The signal received inside a `deferred_interrupts()` block, if any."""

    def __init__(self) -> None:
        self.signum: int | None = None

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def raise_if_requested(self) -> None:
        if self.signum is not None:
            raise Interrupted(self.signum)


@contextmanager
def deferred_interrupts() -> Iterator[InterruptRequest]:
    """Record the first SIGINT/SIGTERM of the block instead of raising (see module docstring)."""
    request = InterruptRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        if request.signum is not None:  # the second signal: stop now
            raise Interrupted(signum)
        request.signum = signum

    previous = {sig: signal.signal(sig, handler) for sig in _SIGNALS}
    try:
        yield request
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
