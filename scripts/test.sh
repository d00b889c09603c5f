#!/usr/bin/env bash
# The whole test suite, from a fresh clone: creates .venv if needed, installs the package with its
# test extras, then runs ruff, mypy and pytest (all tests; none is skipped on a machine like CI's).
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e '.[dev]'

# Any DDS process a test starts stays on loopback, in a domain of its own (see tests/conftest.py).
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST

.venv/bin/ruff check src tests benchmarks
.venv/bin/ruff format --check src tests benchmarks
.venv/bin/mypy
.venv/bin/python -m pytest "$@"
