"""Project-wide test settings: hypothesis profiles.

Choose one with the HYPOTHESIS_PROFILE environment variable (default `dev`):

- `dev`: few examples, for quick edit-test loops;
- `ci`: more examples, still well within the suite's time budget on 2 cores.

Both are derandomized (the examples depend only on the test, so a failure reproduces on every
machine), keep no example database (nothing to carry between runs) and have no deadline (timing
on shared machines is noise; benchmarks live in benchmarks/).
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile(
    "dev", max_examples=30, derandomize=True, database=None, deadline=None, print_blob=True
)
settings.register_profile(
    "ci", max_examples=150, derandomize=True, database=None, deadline=None, print_blob=True
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))
