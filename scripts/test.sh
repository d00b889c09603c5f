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
.venv/bin/python -m pip install --quiet -e '.[dev,ros,view]'

# Any DDS process a test starts stays on loopback, in a domain of its own (see tests/conftest.py).
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST

# The ROS 2 interface packages (amrl_msgs, ackermann_msgs, tf2_msgs, f110nav_msgs) are built
# from interfaces/ the first time (cmake + g++, under a minute); later runs find them.
# The network tests read sockets with ss and ip (iproute2); the security test makes a keystore with
# openssl; the live view's browser tests drive Debian's headless Chromium (Playwright downloads no
# browser here). A fresh CI machine may lack them.
missing=()
command -v cmake >/dev/null || missing+=(cmake)
command -v c++ >/dev/null || missing+=(g++)
{ command -v ss >/dev/null && command -v ip >/dev/null; } || missing+=(iproute2)
command -v openssl >/dev/null || missing+=(openssl)
[ -x /usr/lib/chromium/chromium ] || command -v chromium >/dev/null || missing+=(chromium)
if [ "${#missing[@]}" -gt 0 ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
fi
.venv/bin/f110nav ros build-interfaces

.venv/bin/ruff check src tests benchmarks
.venv/bin/ruff format --check src tests benchmarks
.venv/bin/mypy
# Two workers: the DDS and browser tests on one, the rest at the lowest CPU priority on the
# other (tests/conftest.py); `-n 0` after it runs them in one process. Then the tests marked
# `alone` (the page's latency bound, measured on a machine doing nothing else), by themselves.
.venv/bin/python -m pytest -n 2 --dist loadgroup -m "not alone" "$@"
status=0
.venv/bin/python -m pytest -m alone "$@" || status=$?
[ "$status" -eq 0 ] || [ "$status" -eq 5 ]  # 5: the arguments selected none of them
