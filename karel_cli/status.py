"""The exit statuses every `karel` command uses.

- 0: done;
- 1: a check ran and found something to change (`karel fmt --check`: files not in canonical
  form) — the input itself is valid;
- 2: bad input or usage: a program or world file that does not parse or cannot be read, an
  option out of range, an output folder that is refused (the same for every command, so
  `karel parse`, `karel run` and `karel eval` agree on the same file);
- 128 + N: stopped by signal N after saving its work (130 for Ctrl-C, 143 for SIGTERM).
"""

from __future__ import annotations

__all__ = ["EXIT_BAD_INPUT", "EXIT_CHECK_FAILED", "EXIT_OK"]

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2
