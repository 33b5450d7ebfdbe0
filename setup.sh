#!/usr/bin/env bash
# Set everything up in ./.venv (Python 3.11+), then run the main job on its built-in default.
# Usage: bash setup.sh            (setup + main job)
#        bash setup.sh --no-run   (setup only; what .ci/run uses)
set -euo pipefail
cd "$(dirname "$0")"
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
# torch is pinned (torch==2.13.0) in pyproject.toml: the CPU build, not the multi-GB CUDA one.
.venv/bin/python -m pip install --quiet -e '.[dev]'
if [ "${1:-}" != "--no-run" ]; then
  # The main job: hill climbing solves the lelis CleanHouse task; the program is printed and
  # its run on the first start state is written to runs/demo/best.gif.
  .venv/bin/karel search --task CleanHouse --suite lelis --method hc --seed 1 \
    --budget 100000 --out runs/demo --force --gif
fi
