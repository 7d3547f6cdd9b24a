#!/usr/bin/env bash
# Set up (if needed) and run the whole test suite: scripts/test.sh [pytest args...]
# e.g. scripts/test.sh -m "not slow"   or   scripts/test.sh tests/test_config.py -x   (-n 0: one process, no xdist)
# With no test path given, pytest takes pytest.ini's testpaths (tests/); a path or test id runs just that.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/setup.sh
. ./env.sh
rc=0
# two workers: the suite waits more than it computes (tests/conftest.py: which tests still run alone)
python -m pytest -n "${JAM_TEST_WORKERS:-2}" --dist loadgroup "$@" || rc=$?
if [ "$rc" -eq 5 ]; then
    echo "test.sh: pytest collected no tests - treating that as a failure" >&2
    exit 1
fi
exit "$rc"
