#!/usr/bin/env bash
# The main job on the embedded default: no downloads of models or data, no GPU.
set -euo pipefail
source "$(dirname "$0")/venv.sh"
clothflat demo "$@"
