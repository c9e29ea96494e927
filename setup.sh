#!/usr/bin/env bash
# Create .venv and install the package with its dev and bench extras (idempotent).
# torch is installed first and pinned to 2.13.0: that is the CPU build that lies
# on this machine's disk; an unpinned torch pulls a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")"
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet "torch==2.13.0"
.venv/bin/python -m pip install --quiet -e ".[dev,bench]"
