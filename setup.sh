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
# torch is pinned in requirements-torch.txt once the VAE lands: the CPU build on this machine's disk.
.venv/bin/python -m pip install --quiet -e '.[dev]'
if [ "${1:-}" != "--no-run" ]; then
  .venv/bin/karel demo
fi
