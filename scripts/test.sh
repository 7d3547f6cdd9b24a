#!/usr/bin/env bash
# Set up (if needed) and run the whole test suite: scripts/test.sh [pytest args...]
# e.g. scripts/test.sh -m "not slow"   or   scripts/test.sh -k bearings -x
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/setup.sh
. ./env.sh
rc=0
python -m pytest tests "$@" || rc=$?
if [ "$rc" -eq 5 ]; then
    echo "test.sh: pytest collected no tests - treating that as a failure" >&2
    exit 1
fi
exit "$rc"
