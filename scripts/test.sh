#!/usr/bin/env bash
# Sets up the environment, then runs the test suite. pytest's "no tests collected" (exit 5)
# is a failure here, not a pass.
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-env.sh || exit 1
# .venv/bin/pytest, not "python -m pytest": the tests must import the installed package
.venv/bin/pytest -q "$@"
rc=$?
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests: failing" >&2
  exit 1
fi
exit "$rc"
