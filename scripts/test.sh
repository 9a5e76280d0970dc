#!/usr/bin/env bash
# Sets up the environment, then runs the test suite. pytest's "no tests collected" (exit 5)
# is a failure here, not a pass.
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-env.sh || exit 1
# .venv/bin/pytest, not "python -m pytest": the tests must import the installed package
# Test files run in parallel, one per core (at most 4: each worker holds torch in memory);
# a file's tests stay in one worker, so its module fixtures are built once.
workers=$(nproc); [ "$workers" -gt 4 ] && workers=4
.venv/bin/pytest -q -n "$workers" --dist loadfile "$@"
rc=$?
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests: failing" >&2
  exit 1
fi
exit "$rc"
