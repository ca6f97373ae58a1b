#!/usr/bin/env bash
# The main job: sets up what it needs, then runs `stereofx bench --quick` (arguments pass through).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
exec stereofx bench --quick "$@"
