#!/usr/bin/env bash
# The test command: sets up what it needs, then runs the whole suite.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
export STEREOFX_QUIET=1
# the slowest tests are listed at the end, so the suite's time stays visible in CI logs
exec python -m pytest --durations=25 "$@"
