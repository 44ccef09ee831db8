#!/usr/bin/env bash
# The test suite (slow end-to-end tests run in their tiny CI variants; add `-m slow` for the full ones).
set -euo pipefail
source "$(dirname "$0")/venv.sh"
python -m pytest "$@"
