#!/usr/bin/env bash
# Set up (if needed) and run the end-to-end demo: scripts/demo.sh [jam demo args...]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/setup.sh
exec bin/jam demo "$@"
