#!/usr/bin/env bash
# The test command: sets up what it needs, then runs the whole suite.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
export STEREOFX_QUIET=1
exec python -m pytest "$@"
